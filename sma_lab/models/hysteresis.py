"""Envelopes, smooth max/min, and the GPI / SGPI hysteresis models (paper eqs. 4-15).

Temperature T [degC] -> operator states w (dimensionless, one per play operator) -> stiffness
y = sum_i p_i w_i [N/m].

Everything is batched over a stack of parameter sets: ``theta`` may be one vector of 11 numbers
or an array of shape (P, 11) (e.g. the particles of a swarm); states then have shape (P, n) and
outputs (P, K). A simulation loops over time once, whatever P is.

The equations are written once, against a tiny "ops" namespace, so the same code builds the
numpy model and the CasADi model (sma_lab.models.statespace).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .._checks import check_eps, check_n_ops, check_number
from ..params import HYSTERESIS_NAMES, HysteresisParams
from . import _compiled

NP_OPS = SimpleNamespace(tanh=np.tanh, sqrt=np.sqrt, exp=np.exp, max=np.maximum, min=np.minimum)


def as_theta(params) -> np.ndarray:
    """Parameters as an array of shape (11,) or (P, 11), in the order of HYSTERESIS_NAMES."""
    if isinstance(params, HysteresisParams):
        return params.to_array()
    if hasattr(params, "hysteresis") and isinstance(params.hysteresis, HysteresisParams):
        return params.hysteresis.to_array()
    theta = np.asarray(params, dtype=float)
    if theta.ndim not in (1, 2) or theta.shape[-1] != len(HYSTERESIS_NAMES):
        raise ValueError(
            f"hysteresis parameters must have shape (11,) or (P, 11), got {theta.shape}"
        )
    if not np.all(np.isfinite(theta)):
        raise ValueError("hysteresis parameters contain NaN or inf")
    return theta


def _cols(theta):
    """Split theta (..., 11) into its 11 named columns, each keeping a trailing axis of 1."""
    return [theta[..., i : i + 1] for i in range(len(HYSTERESIS_NAMES))]


# --- the equations, once ----------------------------------------------------------------------
def envelopes(theta, T, ops=NP_OPS):
    """gamma_f(T), gamma_l(T): heating and cooling envelopes (eq. 8)."""
    a0, a1, a2, a3, b0, b1, b2, b3 = theta[:8]
    return a0 * ops.tanh(a1 * T + a2) + a3, b0 * ops.tanh(b1 * T + b2) + b3


def envelope_slopes(theta, T, ops=NP_OPS):
    """d gamma_f/dT and d gamma_l/dT [1/degC]."""
    return envelopes_and_slopes(theta, T, ops)[2:]


def envelopes_and_slopes(theta, T, ops=NP_OPS):
    """gamma_f, gamma_l and their slopes at T, each tanh evaluated once (the EKF needs all four)."""
    a0, a1, a2, a3, b0, b1, b2, b3 = theta[:8]
    th_f, th_l = ops.tanh(a1 * T + a2), ops.tanh(b1 * T + b2)
    return a0 * th_f + a3, b0 * th_l + b3, a0 * a1 * (1 - th_f ** 2), b0 * b1 * (1 - th_l ** 2)


def thresholds(c, n_ops: int):
    """r_i = c (i - 1), i = 1..n (r_1 = 0: the reading of docs/paper_notes.md section 2 that checks out)."""
    return c * np.arange(n_ops, dtype=float)


def weights(rho, tau, r, ops=NP_OPS):
    """Density p_i = rho exp(-tau r_i) [N/m per operator unit] (eq. 12)."""
    return rho * ops.exp(-tau * r)


def smax(a, b, eps, ops=NP_OPS):
    """Smooth maximum (eq. 14): (a + b + sqrt((a-b)^2 + eps^2)) / 2, within eps/2 of max(a, b)."""
    return 0.5 * (a + b + ops.sqrt((a - b) ** 2 + eps**2))


def smin(a, b, eps, ops=NP_OPS):
    """Smooth minimum (eq. 15): (a + b - sqrt((a-b)^2 + eps^2)) / 2, within eps/2 of min(a, b)."""
    return 0.5 * (a + b - ops.sqrt((a - b) ** 2 + eps**2))


def matched_eps(q_std: float) -> float:
    """The SGPI smoothing whose recursion follows the mean of an operator under process noise.

    An operator held at its clip by the temperature and shaken by noise of std q each sample is a
    random walk reflected at the clip: its mean leaves the clip as q sqrt(2k / pi) after k samples.
    The SGPI's smax(L, w) = (L + w + sqrt((w - L)^2 + eps^2)) / 2 moves the gap d = w - L by
    eps^2 / (4 d) a sample, d ~ eps sqrt(k / 2): the same growth for eps = 2 q / sqrt(pi).

    Parameters
    ----------
    q_std : float
        The operators' process noise std per sample [operator units], > 0.

    Returns
    -------
    float
        eps [operator units].
    """
    q = check_number("q_std", q_std)
    if q <= 0:
        raise ValueError(f"q_std must be > 0, got {q_std!r}")
    return 2.0 * q / math.sqrt(math.pi)


def play_step(gf, gl, r, w, eps=None, ops=NP_OPS):
    """One step of every play operator: max(gf - r, min(gl + r, w)), smoothed when eps is given."""
    if eps is None:
        return ops.max(gf - r, ops.min(gl + r, w))
    return smax(gf - r, smin(gl + r, w, eps, ops), eps, ops)


def play_step_derivatives(gf, gl, dgf, dgl, r, w, eps):
    """Analytic derivatives of the SGPI step: (d w_next/dT, lambda = d w_next/dw).

    lambda_i in (0, 1) is the paper's "stiffness retention rate".
    """
    return play_step_and_derivatives(gf, gl, dgf, dgl, r, w, eps)[1:]


def play_step_and_derivatives(gf, gl, dgf, dgl, r, w, eps):
    """(w_next, d w_next/dT, d w_next/dw) of the SGPI step from one set of intermediates: the
    same numbers as play_step and play_step_derivatives, at half the cost of calling both."""
    lo = gl + r
    s1 = np.sqrt((lo - w) ** 2 + eps**2)
    m = 0.5 * (lo + w - s1)  # smin(lo, w)
    hi = gf - r
    s2 = np.sqrt((hi - m) ** 2 + eps**2)
    w_next = 0.5 * (hi + m + s2)  # smax(hi, m)
    dmax_dhi = 0.5 * (1 + (hi - m) / s2)
    dmax_dm = 0.5 * (1 - (hi - m) / s2)
    dmin_dlo = 0.5 * (1 - (lo - w) / s1)
    dmin_dw = 0.5 * (1 + (lo - w) / s1)
    return w_next, dmax_dhi * dgf + dmax_dm * dmin_dlo * dgl, dmax_dm * dmin_dw


# --- the models -------------------------------------------------------------------------------
class GPI:
    """Generalized Prandtl-Ishlinskii model with exact max/min play operators (paper eqs. 8-12).

    Parameters
    ----------
    params : HysteresisParams, Preset or array_like
        The 11 parameters [a0..a3, b0..b3, rho, tau, c] (Table 1's units), as a HysteresisParams,
        a Preset, a vector of 11 numbers, or a stack (P, 11) of P parameter sets simulated at once.
    n_ops : int
        Number of play operators (>= 1; the paper's 11).

    Notes
    -----
    Verbs (the contract): initial_state(T0) -> w, step(T, w) -> w_next, output(w) -> y [N/m],
    simulate(T) -> y. y[k] is the output after applying T[k]; w_0 = initial_state(T[0]).
    """

    eps = None

    def __init__(self, params, n_ops: int = 11):
        self.theta = as_theta(params)
        self.n_ops = check_n_ops(n_ops)
        cols = _cols(self.theta)
        self._theta_cols = cols  # each (P, 1) or (1,)
        self.r = thresholds(cols[10], self.n_ops)  # (P, n) or (n,)
        self.p = weights(cols[8], cols[9], self.r)

    @property
    def batch(self) -> int | None:
        """Number of parameter sets, or None for a single one."""
        return None if self.theta.ndim == 1 else self.theta.shape[0]

    def envelopes(self, T):
        """The heating and cooling envelopes at T.

        Parameters
        ----------
        T : float or array_like
            Temperature [degC].

        Returns
        -------
        tuple of numpy.ndarray
            (gamma_f(T), gamma_l(T)) [operator units].
        """
        return envelopes(self._theta_cols, np.asarray(T, dtype=float))

    def _T(self, T):
        if isinstance(T, float):  # one temperature (numpy's float64 too): the per-sample case, kept cheap
            if not math.isfinite(T):
                raise ValueError("temperature input T contains NaN or inf")
            return T
        T = np.asarray(T, dtype=float)
        if not np.all(np.isfinite(T)):
            raise ValueError("temperature input T contains NaN or inf")
        if self.batch is not None and T.ndim == 1:
            T = T[:, None]  # one temperature per parameter set
        return T

    def step(self, T, w):
        """Operator states after applying temperature T to states w (eq. 11).

        Parameters
        ----------
        T : float or array_like
            Temperature [degC] (one per parameter set when batched).
        w : array_like
            Operator states (n,) or (P, n) [operator units].

        Returns
        -------
        numpy.ndarray
            The next operator states, shaped like w.
        """
        T = self._T(T)
        gf, gl = envelopes(self._theta_cols, T)
        return play_step(gf, gl, self.r, np.asarray(w, dtype=float), self.eps)

    def initial_state(self, T0):
        """w_i(0) = step(T0, 0): the virgin state at temperature T0 (eq. 13 with w(-1) = 0).

        Parameters
        ----------
        T0 : float or array_like
            Temperature [degC].

        Returns
        -------
        numpy.ndarray
            Operator states (n,) or (P, n).
        """
        shape = self.r.shape
        return self.step(T0, np.zeros(shape))

    def output(self, w):
        """Stiffness y = sum_i p_i w_i (eq. 12).

        Parameters
        ----------
        w : array_like
            Operator states (..., n).

        Returns
        -------
        numpy.ndarray or float
            y [N/m].
        """
        return np.sum(self.p * np.asarray(w, dtype=float), axis=-1)

    def simulate(self, T, w0=None, return_states: bool = False):
        """Outputs y[k] for a temperature sequence, y[k] after applying T[k].

        Parameters
        ----------
        T : array_like
            Temperatures (K,) [degC].
        w0 : array_like, optional
            Start states (default initial_state(T[0]), which then is also w_0).
        return_states : bool
            Also return the states.

        Returns
        -------
        numpy.ndarray or tuple
            y (K,) or (P, K) batched [N/m]; with return_states, (y, states) with states (K, n)
            or (P, K, n).
        """
        T = np.asarray(T, dtype=float)
        if T.ndim != 1 or T.size == 0:
            raise ValueError(f"T must be a non-empty 1-D sequence, got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("temperature input T contains NaN or inf")
        # envelopes precomputed once for the whole sequence: (K,) single, (P, K) batched
        gf, gl = envelopes(self._theta_cols, T if self.batch is None else T[None, :])
        w = self.initial_state(T[0]) if w0 is None else np.asarray(w0, dtype=float)
        K = T.size
        k0 = 0 if w0 is not None else 1  # without w0, w_0 = initial_state(T[0]) is the first sample's
        if _compiled.available():  # the same loop compiled (sma_lab.models._compiled): same numbers
            P = 1 if self.batch is None else self.batch
            states = np.empty((K, P, self.n_ops))
            states[0] = w
            gf2, gl2 = (g.reshape(K, 1) if self.batch is None else g.T for g in (gf, gl))
            w_all = np.broadcast_to(w, (P, self.n_ops)).copy()
            _compiled.play_loop(gf2, gl2, self.r.reshape(P, self.n_ops), w_all, self.eps, states, k0)
            if self.batch is None:
                states = states[:, 0]
            return self._outputs(states, return_states)
        states = np.empty((K,) + w.shape)
        for k in range(K):
            if k > 0 or w0 is not None:
                if self.batch is None:
                    w = play_step(gf[k], gl[k], self.r, w, self.eps)
                else:
                    w = play_step(gf[:, k : k + 1], gl[:, k : k + 1], self.r, w, self.eps)
            states[k] = w
        return self._outputs(states, return_states)

    def _outputs(self, states, return_states: bool):
        """simulate's outputs from its states (K, n) or (K, P, n)."""
        y = np.sum(self.p * states, axis=-1)  # (K,) or (K, P)
        if self.batch is not None:
            y = y.T
            states = np.moveaxis(states, 0, 1)
        return (y, states) if return_states else y


class SGPI(GPI):
    """Smoothed GPI: the play operators' max/min replaced by smax/smin (paper eqs. 13-15).

    Parameters
    ----------
    params : HysteresisParams, Preset or array_like
        As for GPI.
    n_ops : int
        Number of play operators (>= 1).
    eps : float
        Smoothing [operator units] (> 0; the paper's 1e-3).

    Notes
    -----
    The same verbs as GPI, plus step_derivatives(T, w).
    """

    def __init__(self, params, n_ops: int = 11, eps: float = 1e-3):
        super().__init__(params, n_ops)
        self.eps = check_eps(eps)

    def step_derivatives(self, T, w):
        """The derivatives of one SGPI step.

        Parameters
        ----------
        T : float or array_like
            Temperature [degC].
        w : array_like
            Operator states.

        Returns
        -------
        tuple of numpy.ndarray
            (d w_next/dT [1/degC], d w_next/dw), each shaped like w (the second is the diagonal
            of the Jacobian: the retention rates lambda_i in (0, 1)).
        """
        return self.step_and_derivatives(T, w)[1:]

    def step_and_derivatives(self, T, w):
        """step(T, w) and step_derivatives(T, w) in one pass (the EKF's prediction needs both).

        Parameters
        ----------
        T : float or array_like
            Temperature [degC].
        w : array_like
            Operator states.

        Returns
        -------
        tuple of numpy.ndarray
            (w_next, d w_next/dT [1/degC], d w_next/dw), each shaped like w.
        """
        T = self._T(T)
        gf, gl, dgf, dgl = envelopes_and_slopes(self._theta_cols, T)
        return play_step_and_derivatives(gf, gl, dgf, dgl, self.r, np.asarray(w, dtype=float), self.eps)


def model_for(params, n_ops: int = 11, eps: float | None = 1e-3):
    """GPI when eps is None, SGPI otherwise."""
    return GPI(params, n_ops) if eps is None else SGPI(params, n_ops, eps)


def triangle_loop(T_low: float = 20.0, T_high: float = 110.0, n_per_leg: int = 500) -> np.ndarray:
    """A full major loop T_low -> T_high -> T_low [degC], n_per_leg samples each way.

    The SGPI's peak depends on the number of samples (its bias accumulates per step, docs/paper_notes.md
    section 3), so the loop's resolution is part of its definition.
    """
    up = np.linspace(T_low, T_high, n_per_leg)
    return np.concatenate([up, up[::-1][1:]])


# --- inputs and the single operator ----------------------------------------------------------
def temperature_path(turning_points, step: float = 0.2) -> np.ndarray:
    """A piecewise-linear temperature path through turning points [degC].

    Each leg is sampled so that consecutive samples are at most ``step`` degC apart; the turning
    points themselves are samples. E.g. [20, 110, 50, 90, 60, 80, 20] gives nested minor loops.
    """
    pts = np.asarray(turning_points, dtype=float)
    if pts.ndim != 1 or pts.size < 2:
        raise ValueError(f"turning_points needs at least 2 temperatures, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("turning_points contains NaN or inf")
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"step must be a finite number > 0 [degC], got {step!r}")
    legs = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        n = max(1, int(np.ceil(abs(b - a) / step)))
        legs.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(legs)


def single_operator(v, r: float, eps: float | None = None, w0: float = 0.0) -> np.ndarray:
    """States of one play operator driven directly by v (both envelopes equal to v, Fig. 3/4).

    w(k) = max(v(k) - r, min(v(k) + r, w(k-1))), smoothed when eps is given; w(-1) = w0.
    """
    v = np.asarray(v, dtype=float)
    if v.ndim != 1 or not np.all(np.isfinite(v)):
        raise ValueError("v must be a 1-D sequence of finite numbers")
    r = check_number("r", r)
    if r < 0:
        raise ValueError(f"r (threshold) must be >= 0, got {r!r}")
    eps = None if eps is None else check_eps(eps)
    w, out = float(w0), np.empty(v.size)
    for k, vk in enumerate(v):
        w = play_step(vk, vk, r, w, eps)
        out[k] = w
    return out
