"""Identifiability studies: the scaling valley and the spread of fits over seeds (notebook 03), and
the best operator weights a record allows (notebook 06).

The first two ask how well a record pins the 11 hysteresis parameters down. ``scaling_valley`` walks
the one-dimensional valley of docs/paper_notes.md section 2 (``scaled_params``) and reports the cost
along it; ``seed_spread`` fits the same record from several seeds and measures how much each fitted
parameter varies, over all runs and over the runs that reached the best basin. ``best_weights``
asks what a model's operators can draw at all: with the envelopes and thresholds held, the output
y = sum p_i w_i is linear in the weights, so the best non-negative weights for any record (even one
no identification sees) are one least-squares problem, a bound on every density of those operators.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .._checks import check_eps, check_int, check_n_ops
from ..identify.fit import fit
from ..identify.objective import SEARCH_NAMES, Bounds, to_search
from ..identify.refine import scaled_params
from ..metrics import rmse
from ..models.hysteresis import GPI, SGPI, model_for
from ..params import HysteresisParams


def _mse(model, T, y) -> float:
    return float(np.mean((model.simulate(T) - y) ** 2))


def scaling_valley(params: HysteresisParams, T, y, scales, n_ops: int = 11, eps: float = 1e-3) -> dict:
    """Cost of eq. 17 along the scaling valley through ``params``, and across it.

    For each s in ``scales`` (> 0): 'gpi' and 'sgpi', the MSE [(N/m)^2] of scaled_params(params, s)
    (a0, a3, b0, b3, c times s; rho, tau divided by s), and 'a0_only', the SGPI's MSE with only a0
    multiplied by s: the valley is flat for the GPI, nearly flat for the SGPI (the eps / s effect)
    and steep across. T [degC] and y are the record.
    """
    s = np.asarray(scales, dtype=float)
    if s.ndim != 1 or s.size == 0 or not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError("scales must be a non-empty 1-D sequence of finite numbers > 0")
    eps = check_eps(eps)
    T, y = np.asarray(T, dtype=float), np.asarray(y, dtype=float)
    valley = [scaled_params(params, k) for k in s]
    return {"scales": s,
            "gpi": np.array([_mse(GPI(p, n_ops), T, y) for p in valley]),
            "sgpi": np.array([_mse(SGPI(p, n_ops, eps), T, y) for p in valley]),
            "a0_only": np.array([_mse(SGPI(dataclasses.replace(params, a0=params.a0 * k), n_ops, eps), T, y)
                                 for k in s])}


@dataclass
class SeedSpread:
    """Fits of one record from several seeds.

    seeds, costs (MSE after refinement) and params (S, 11 in HYSTERESIS_NAMES order); in_best:
    the runs within best_tol (relative) of the lowest cost, i.e. that found the best basin;
    spread_all / spread_best: std / |mean| of each parameter over all runs / the best-basin runs;
    at_upper_bound: search coordinates (SEARCH_NAMES) of the best run lying at the top of the box
    (within 1 % of its width), a sign that the record does not bound them.
    """

    seeds: list
    costs: np.ndarray
    params: np.ndarray
    in_best: np.ndarray
    spread_all: np.ndarray
    spread_best: np.ndarray
    at_upper_bound: list


def _spread(X) -> np.ndarray:
    return np.std(X, axis=0) / np.abs(np.mean(X, axis=0))


def seed_spread(T, y, seeds, *, options=None, fixed=None, bounds: Bounds | None = None,
                best_tol: float = 0.01, **fit_kwargs) -> SeedSpread:
    """Fit the SGPI to (T [degC], y) once per seed (sma_lab.identify.fit) and measure the spread.

    options, fixed, bounds and fit_kwargs go to ``fit``; bounds default to fit's (the preset of
    the data), and the box the fits used is the one at_upper_bound looks at.
    """
    seeds = list(seeds)
    if len(seeds) < 2:
        raise ValueError(f"seed_spread needs at least 2 seeds to measure a spread, got {len(seeds)}")
    if not (np.isfinite(best_tol) and best_tol >= 0):
        raise ValueError(f"best_tol must be a finite number >= 0, got {best_tol!r}")
    T, y = np.asarray(T, dtype=float), np.asarray(y, dtype=float)
    runs = [fit(T, y, "sgpi", fixed=fixed, bounds=bounds, options=options, seed=s, **fit_kwargs)
            for s in seeds]
    box = runs[0].bounds
    P = np.array([r.params.to_array() for r in runs])
    costs = np.array([r.cost for r in runs])
    in_best = costs <= (1 + best_tol) * costs.min()
    fixed_names = set(runs[0].fixed)
    best = to_search(P[int(np.argmin(costs))])
    at_top = [n for n, v, lo, hi in zip(SEARCH_NAMES, best, box.low, box.high, strict=True)
              if n not in fixed_names and v >= hi - 0.01 * (hi - lo)]
    return SeedSpread(seeds, costs, P, in_best, _spread(P), _spread(P[in_best]), at_top)


def best_weights(params: HysteresisParams, T, y, *, n_ops: int = 11, eps: float | None = 1e-3,
                 start: int = 0) -> dict:
    """The best non-negative operator weights for a record, the envelopes and thresholds of params held.

    The operators' states w_i(k) depend on the temperature history, the envelopes and the
    thresholds only, not on the weights, and the output is y = sum_i p_i w_i: the weights that fit
    the record best (least squares, p_i >= 0, scipy.optimize.nnls) bound what any density of these
    operators can do on it, the exponential one of eq. 12 included.

    Parameters
    ----------
    params : HysteresisParams
        The model whose envelopes (a0..a3, b0..b3) and threshold step c are kept; its own weights
        (rho, tau) are the comparison.
    T : array_like
        Temperatures (K,) [degC] driving the operators from the record's start.
    y : array_like
        The stiffness (K,) [N/m] to fit.
    n_ops : int
        Number of operators.
    eps : float or None
        The SGPI's smoothing [operator units]; None: the exact GPI.
    start : int
        First sample of the fit (0 <= start < K - 1): the operators run over the whole record, the
        weights are fitted to y[start:] (e.g. the holds after an identification run).

    Returns
    -------
    dict
        "weights": the best p (n_ops,) [N/m per operator unit]; "rmse": their RMSE over
        y[start:] [N/m]; "rmse_given": the RMSE of params' own weights over the same samples [N/m].
    """
    from scipy.optimize import nnls

    n_ops = check_n_ops(n_ops)
    T, y = np.asarray(T, dtype=float), np.asarray(y, dtype=float)
    if T.ndim != 1 or y.shape != T.shape or T.size < 2:
        raise ValueError(f"T and y must be 1-D of the same length >= 2, got shapes {T.shape} and {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ValueError("the stiffness y contains NaN or inf")
    start = check_int("start", start, lo=0, hi=T.size - 2)
    model = model_for(params, n_ops, None if eps is None else check_eps(eps))
    y_given, W = model.simulate(T, return_states=True)
    p, _ = nnls(W[start:], y[start:])
    return {"weights": p, "rmse": rmse(y[start:], W[start:] @ p),
            "rmse_given": rmse(y[start:], y_given[start:])}
