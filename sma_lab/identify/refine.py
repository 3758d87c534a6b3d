"""Exact derivatives of the simulated SGPI output and the gradient refinement of a fit."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .._checks import check_eps, check_n_ops
from ..models import _compiled
from ..models.hysteresis import SGPI, as_theta, envelopes, play_step_derivatives
from ..params import HysteresisParams
from .objective import Bounds, Objective, from_search


# --- exact derivatives of the SGPI output -----------------------------------------------------
def sgpi_sensitivity(params, T, n_ops: int = 11, eps: float = 1e-3):
    """SGPI output y (K,) and its exact Jacobian dy/dtheta (K, 11) for one parameter set.

    Forward sensitivities: with S_k = dw_k/dtheta (n x 11),
        S_k = A_k * d(gamma_f - r)/dtheta + B_k * d(gamma_l + r)/dtheta + lambda_k * S_{k-1},
    where A, B, lambda are the partial derivatives of one smoothed play step with respect to its
    upper input, lower input and previous state (hysteresis.play_step_derivatives), and
    dy_k/dtheta = p^T S_k + w_k^T dp/dtheta. Same start as SGPI.simulate (w_-1 = 0).

    The states come from one SGPI.simulate; A, B, lambda then follow for all k at once, and only
    the linear recursion for S is a loop over time.
    """
    theta = as_theta(params)
    if theta.ndim != 1:
        raise ValueError("sgpi_sensitivity takes one parameter set of shape (11,)")
    n_ops, eps = check_n_ops(n_ops), check_eps(eps)
    T = np.asarray(T, dtype=float)
    if T.ndim != 1 or T.size == 0 or not np.all(np.isfinite(T)):
        raise ValueError("T must be a non-empty finite 1-D sequence")
    a0, a1, a2, _, b0, b1, b2, _, rho, tau, c = theta
    idx = np.arange(n_ops, dtype=float)
    model = SGPI(theta, n_ops, eps)
    r, p = model.r, model.p
    y, w = model.simulate(T, return_states=True)  # w: (K, n)
    w_prev = np.vstack([np.zeros(n_ops), w[:-1]])
    gf, gl = (g[:, None] for g in envelopes(theta, T))
    # partials of one step w.r.t. its upper input (A), lower input (B) and previous state (lambda)
    A, lam = play_step_derivatives(gf, gl, 1.0, 0.0, r, w_prev, eps)
    B, _ = play_step_derivatives(gf, gl, 0.0, 1.0, r, w_prev, eps)
    tf, tl = np.tanh(a1 * T + a2), np.tanh(b1 * T + b2)
    sf, sl = a0 * (1 - tf**2), b0 * (1 - tl**2)
    one = np.ones_like(T)
    G = np.zeros((T.size, n_ops, 11))  # the step's direct dependence on theta
    G[:, :, 0:4] = A[:, :, None] * np.column_stack([tf, sf * T, sf, one])[:, None, :]  # gamma_f(a0..a3)
    G[:, :, 4:8] = B[:, :, None] * np.column_stack([tl, sl * T, sl, one])[:, None, :]  # gamma_l(b0..b3)
    G[:, :, 10] = (B - A) * idx  # r_i = c (i - 1) enters both inputs
    if _compiled.available():  # the same recursion compiled (sma_lab.models._compiled)
        pS = p @ _compiled.sensitivity_loop(lam, G)
    else:
        S = np.zeros((n_ops, 11))
        pS = np.empty((T.size, 11))
        for k in range(T.size):
            S = lam[k][:, None] * S + G[k]
            pS[k] = p @ S
    dp = np.zeros((n_ops, 11))
    dp[:, 8], dp[:, 9], dp[:, 10] = p / rho, -r * p, -tau * idx * p
    return y, pS + w @ dp


def scaled_params(params, s: float) -> HysteresisParams:
    """The parameters moved along the scaling valley: (a0, a3, b0, b3, c) * s, (rho, tau) / s.

    The GPI output is exactly unchanged; the SGPI output equals the SGPI with eps / s."""
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"scale s must be a finite number > 0, got {s!r}")
    x = as_theta(params).copy()
    x[[0, 3, 4, 7, 10]] *= s
    x[[8, 9]] /= s
    return HysteresisParams.from_array(x)


@dataclass
class RefineResult:
    """x: refined free parameters, cost: MSE there; nfev: residual evaluations; wall_s [s]; message:
    the solver's stopping message."""

    x: np.ndarray
    cost: float
    nfev: int
    wall_s: float
    message: str


def refine(objective: Objective, z0, jac: str = "exact", max_nfev: int = 100, bounds: Bounds | None = None):
    """Gauss-Newton-type refinement (scipy least_squares, 'trf') of an SGPI fit from z0.

    jac='exact' uses sgpi_sensitivity; jac='2-point' uses scipy's finite differences (for
    comparison: one Jacobian then costs d extra simulations). Bounds, when given, are kept.
    """
    from scipy.optimize import least_squares

    if objective.model != "sgpi":
        raise ValueError("refine needs the smooth SGPI model (the GPI's max/min have kinks)")
    if jac not in ("exact", "2-point"):
        raise ValueError(f"jac must be 'exact' or '2-point', got {jac!r}")
    t0 = time.perf_counter()

    def exact_jacobian(z):
        x = objective.search(z)
        _, J = sgpi_sensitivity(from_search(x), objective.T, objective.n_ops, objective.eps)
        # chain rule to the search coordinates: a2 = -a1 Tf, b2 = -b1 Tl
        J[:, 1] -= J[:, 2] * x[2]
        J[:, 5] -= J[:, 6] * x[6]
        J[:, 2] *= -x[1]
        J[:, 6] *= -x[5]
        return J[:, objective.free]

    def residuals(z):  # trial points that get rejected need no Jacobian
        return objective.simulate(z) - objective.y

    fun, jacobian = residuals, (exact_jacobian if jac == "exact" else "2-point")
    z0 = np.asarray(z0, dtype=float)
    lb, ub = -np.inf, np.inf
    if bounds is not None:
        lb, ub = np.asarray(bounds.low)[objective.free], np.asarray(bounds.high)[objective.free]
        margin = 1e-9 * (ub - lb)
        z0 = np.clip(z0, lb + margin, ub - margin)  # trf starts strictly inside the box
    res = least_squares(fun, z0, jac=jacobian, bounds=(lb, ub), method="trf", x_scale="jac",
                        max_nfev=max_nfev)
    cost = float(np.mean(res.fun**2))
    return RefineResult(res.x, cost, int(res.nfev), time.perf_counter() - t0, str(res.message))
