"""Search coordinates, bounds and the objective of eq. 17.

Search coordinates. The optimisers do not move (a1, a2) and (b1, b2) directly but (a1, Tf) and
(b1, Tl), where Tf = -a2/a1 and Tl = -b2/b1 [degC] are the centres of the heating and cooling
transitions. In the paper's coordinates a change of the slope a1 at fixed a2 also moves the
transition by tens of degrees, and most of a box in (a1, a2) puts the transition outside the
data, where the cost is flat; a box in (a1, Tf) keeps every candidate's transition near the data.
The fitted parameters are always reported in the paper's coordinates (HysteresisParams).

Scaling degeneracy (docs/paper_notes.md section 2). Multiplying (a0, a3, b0, b3, c) by s and (rho,
tau) by 1/s multiplies every operator state by s and every weight by 1/s: the GPI output is
unchanged for any input. The SGPI output changes only through eps (smax(s a, s b, eps) = s smax(a,
b, eps/s)), i.e. by about 1 N/m at most for Table 1 and s in [0.5, 2] (1.16 at s = 0.5 on a full
loop). The 11 parameters therefore lie on a one-dimensional valley of (nearly) equal cost: a swarm
wanders along it and a Gauss-Newton step sees a (nearly) singular Jacobian. We remove the valley by
fixing rho and fitting the other ten. Which value is a choice of units for the
operator states, and it matters for the SGPI because eps is measured in those units: by default
rho = max|y| / n_ops (``normalised_rho``), which puts the states at O(1), so eps = 1e-3 smooths by
about 0.1 % of the output's scale whatever the data's unit (strain or N/m). Table 1's rho = 10
does the same for the paper's ~150 N/m; pass fixed={"rho": 10.0} to fit in its convention.
``scaled_params`` produces the equivalent parameter sets used to demonstrate the degeneracy.

A second, discrete symmetry, a0 tanh(a1 T + a2) = (-a0) tanh(-a1 T - a2), is removed by the
bounds (a0, a1, b0, b1 > 0: envelopes that rise with temperature).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import check_eps, check_n_ops
from ..models.hysteresis import as_theta, model_for
from ..params import HYSTERESIS_NAMES

MODELS = ("sgpi", "gpi")
SEARCH_NAMES = ("a0", "a1", "Tf", "a3", "b0", "b1", "Tl", "b3", "rho", "tau", "c")
PAPER_FIXED = {"rho": 10.0}  # Table 1's value; fixing rho removes the scaling valley
MIN_SAMPLES = 20  # ten free parameters need clearly more samples than that


def to_search(theta) -> np.ndarray:
    """Paper parameters (..., 11) -> search coordinates (..., 11): a2 -> Tf = -a2/a1, b2 -> Tl."""
    x = np.array(as_theta(theta), dtype=float)
    if np.any(x[..., [1, 5]] == 0):
        raise ValueError("a1 and b1 must be non-zero to define the transition centres Tf, Tl")
    x[..., 2], x[..., 6] = -x[..., 2] / x[..., 1], -x[..., 6] / x[..., 5]
    return x


def from_search(x) -> np.ndarray:
    """Search coordinates (..., 11) -> paper parameters (..., 11): a2 = -a1 Tf, b2 = -b1 Tl."""
    theta = np.array(x, dtype=float)
    theta[..., 2], theta[..., 6] = -theta[..., 1] * theta[..., 2], -theta[..., 5] * theta[..., 6]
    return theta


# --- bounds -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bounds:
    """Box bounds on the 11 search coordinates (SEARCH_NAMES: the paper's order with a2, b2
    replaced by the transition centres Tf, Tl [degC]).

    low, high: sequences of 11 finite numbers with low < high for every parameter. A parameter
    held fixed during a fit (see ``fit``) keeps its fixed value; its bounds are not used.
    """

    low: tuple
    high: tuple

    def __post_init__(self):
        for name in ("low", "high"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (len(HYSTERESIS_NAMES),):
                raise ValueError(f"Bounds.{name} must hold 11 numbers, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"Bounds.{name} must be finite")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        for n, lo, hi in zip(SEARCH_NAMES, self.low, self.high, strict=True):
            if not lo < hi:
                raise ValueError(f"Bounds for {n}: low must be < high, got low={lo!r}, high={hi!r}")

    @classmethod
    def from_dict(cls, d: dict) -> Bounds:
        """From {name: (low, high)} covering all 11 search coordinates."""
        missing = [n for n in SEARCH_NAMES if n not in d]
        unknown = [k for k in d if k not in SEARCH_NAMES]
        if missing or unknown:
            raise ValueError(f"Bounds.from_dict: missing {missing}, unknown {unknown}")
        return cls(tuple(d[n][0] for n in SEARCH_NAMES), tuple(d[n][1] for n in SEARCH_NAMES))

    def as_dict(self) -> dict:
        return {n: (lo, hi) for n, lo, hi in zip(SEARCH_NAMES, self.low, self.high, strict=True)}

    def contains(self, params) -> bool:
        """Whether a parameter set (paper coordinates) lies inside the box."""
        x = to_search(params)
        return bool(np.all((np.asarray(self.low) <= x) & (x <= np.asarray(self.high))))


def normalised_rho(y, n_ops: int = 11) -> float:
    """rho = max|y| / n_ops: the operator states of a fit then reach about 1 (module docstring)."""
    scale = float(np.max(np.abs(np.asarray(y, dtype=float))))
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError("the output y must be finite and not all zero to normalise rho")
    return scale / check_n_ops(n_ops)


def bounds_preset(T_range, y_range, n_ops: int = 11, rho: float | None = None) -> Bounds:
    """The default search box, scaled to the data (documented preset).

    T_range = (T_min, T_max) [degC] of the input, y_range = (y_min, y_max) of the output. With
    rho fixed, the operator states carry the output's scale: y ~ (rho n) w, so the envelope
    levels and the threshold step are bounded in units of s = max|y| / (rho n):

    - a0, b0 in (0.001 s, 4 s]; a3, b3 in [-4 s, 6 s]  (envelope amplitudes and offsets; a broad
      cooling transition that does not saturate in the data trades amplitude against offset, so
      the box is generous: on the rig's record b0 ends near 2.7 s)
    - c in [0, 0.5 s]                                  (10 thresholds reach up to 5 s)
    - tau in [0, 2 / s]                                (weights decay at most ~e^-10 over r_n)
    - a1, b1 in [0.5, 40] / (T_max - T_min)            (transition width from 2x to 1/40 of the span)
    - Tf, Tl in [T_min - span/4, T_max + span/4]       (transition centres, span = T_max - T_min)
    - rho in [0.1 rho, 10 rho] (used only when rho is freed)

    rho defaults to normalised_rho (s = 1). For the paper's record (20-110 degC, 80-153 N/m)
    and rho = 10 the box contains Table 1 with margin.
    """
    (T_lo, T_hi), (y_lo, y_hi) = map(lambda r: (float(r[0]), float(r[1])), (T_range, y_range))
    if not (math.isfinite(T_lo) and math.isfinite(T_hi) and T_hi > T_lo):
        raise ValueError(f"T_range must be finite with T_max > T_min, got {T_range!r}")
    if not (math.isfinite(y_lo) and math.isfinite(y_hi) and y_hi > y_lo):
        raise ValueError(f"y_range must be finite with y_max > y_min, got {y_range!r}")
    n_ops = check_n_ops(n_ops)
    rho = normalised_rho([y_lo, y_hi], n_ops) if rho is None else float(rho)
    if not (math.isfinite(rho) and rho > 0):
        raise ValueError(f"rho must be a finite number > 0, got {rho!r}")
    s = max(abs(y_lo), abs(y_hi)) / (rho * n_ops)
    span = T_hi - T_lo
    d = {"a0": (1e-3 * s, 4 * s), "a1": (0.5 / span, 40.0 / span), "Tf": (T_lo - span / 4, T_hi + span / 4),
         "a3": (-4 * s, 6 * s), "rho": (0.1 * rho, 10 * rho), "tau": (0.0, 2.0 / s), "c": (0.0, 0.5 * s)}
    for a, b in (("a0", "b0"), ("a1", "b1"), ("Tf", "Tl"), ("a3", "b3")):
        d[b] = d[a]
    return Bounds.from_dict(d)


# --- the objective (eq. 17) -------------------------------------------------------------------
# The cost squares the data: a record whose values exceed MAX_MAGNITUDE, or whose span is below
# MIN_SPAN, would leave double precision in the squares (overflow to inf, or underflow to 0, so a
# fit could report rmse = inf or rmse = 0). With these limits the squares stay within 1e+-200,
# far inside a double's 1e+-308 even for a candidate 1e8 times off. Such numbers are a unit
# mistake, not a measurement: the record is refused (not rescaled) and the message says so.
MAX_MAGNITUDE = 1e100
MIN_SPAN = 1e-100


def check_magnitude(name: str, v) -> None:
    """ValueError unless max|v| <= MAX_MAGNITUDE and the span of v is >= MIN_SPAN (see above).

    Parameters
    ----------
    name : str
        The data's name for the message (e.g. "y" or a column name).
    v : numpy.ndarray
        Finite values.
    """
    big, span = float(np.max(np.abs(v))), float(np.ptp(v))
    if big > MAX_MAGNITUDE:
        raise ValueError(f"{name} reaches {big:.3g}, beyond +-{MAX_MAGNITUDE:g}: the fit's squared errors "
                         "would overflow; rescale it (another unit)")
    if 0 < span < MIN_SPAN:
        raise ValueError(f"{name} varies by only {span:.3g}, below {MIN_SPAN:g}: the fit's squared errors "
                         "would underflow to 0; rescale it (another unit)")


def _record(T, y):
    T = np.asarray(T, dtype=float)
    y = np.asarray(y, dtype=float)
    if T.ndim != 1 or y.shape != T.shape:
        raise ValueError(f"T and y must be 1-D of equal length, got shapes {T.shape} and {y.shape}")
    if T.size < MIN_SAMPLES:
        raise ValueError(f"need at least {MIN_SAMPLES} samples to fit, got {T.size}")
    for name, v in (("T", T), ("y", y)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} contains NaN or inf (first at index {int(np.argmin(np.isfinite(v)))})")
    check_magnitude("the input T", T)
    check_magnitude("the output y", y)
    if np.ptp(T) <= 0:
        raise ValueError("the input T is constant: nothing to identify")
    if np.ptp(y) <= 0:
        raise ValueError("the output y is constant: nothing to identify")
    return T, y


def _check_fixed(fixed, y, n_ops) -> dict:
    fixed = dict({"rho": normalised_rho(y, n_ops)} if fixed is None else fixed)
    for k, v in fixed.items():
        if k not in SEARCH_NAMES:
            raise ValueError(f"fixed: unknown parameter {k!r} (expected one of {', '.join(SEARCH_NAMES)})")
        if not math.isfinite(float(v)):
            raise ValueError(f"fixed[{k!r}] must be finite, got {v!r}")
    return {k: float(v) for k, v in fixed.items()}


class Objective:
    """J(Z) = mean((y0 - y(Z))^2) (eq. 17) over the free search coordinates Z, batched over rows.

    T: input temperatures [degC], y: measured output (K samples, row order = time order);
    model 'sgpi' or 'gpi'; fixed: {name: value} of search coordinates held constant (default
    rho = normalised_rho(y)). Z holds the other coordinates in SEARCH_NAMES order (``free_names``).
    ``__call__(Z)`` takes Z of shape (d,) or (P, d) and returns a cost or P costs; it counts
    evaluations in ``n_evals`` (one per parameter set).
    """

    def __init__(self, T, y, model: str = "sgpi", n_ops: int = 11, eps: float = 1e-3, fixed=None):
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        self.T, self.y = _record(T, y)
        self.model, self.n_ops = model, check_n_ops(n_ops)
        self.eps = check_eps(eps) if model == "sgpi" else None
        self.fixed = _check_fixed(fixed, self.y, self.n_ops)
        self.free = [i for i, n in enumerate(SEARCH_NAMES) if n not in self.fixed]
        self.free_names = [SEARCH_NAMES[i] for i in self.free]
        self._base = np.zeros(len(SEARCH_NAMES))
        for k, v in self.fixed.items():
            self._base[SEARCH_NAMES.index(k)] = v
        self.n_evals = 0

    @property
    def dim(self) -> int:
        return len(self.free)

    def search(self, Z) -> np.ndarray:
        """Full search vectors (..., 11) from free ones (..., d)."""
        Z = np.asarray(Z, dtype=float)
        x = np.broadcast_to(self._base, Z.shape[:-1] + self._base.shape).copy()
        x[..., self.free] = Z
        return x

    def full(self, Z) -> np.ndarray:
        """Paper parameter vectors (..., 11) from free search coordinates (..., d)."""
        return from_search(self.search(Z))

    def free_of(self, params) -> np.ndarray:
        """The free search coordinates of a parameter set (e.g. to start a refinement there)."""
        return to_search(params)[..., self.free]

    def simulate(self, Z) -> np.ndarray:
        return model_for(self.full(Z), self.n_ops, self.eps).simulate(self.T)

    def __call__(self, Z):
        Z = np.asarray(Z, dtype=float)
        y = self.simulate(Z)
        self.n_evals += 1 if Z.ndim == 1 else Z.shape[0]
        return np.mean((y - self.y) ** 2, axis=-1)
