"""The thermal model of the spring (paper eqs. 1-3 and 18-19).

    c_p m dT/dt = I^2 R - h A (T - T_amb)   <=>   dT/dt = a T + b u + c,  u = I^2 [A^2]

Two discretisations with sampling period Ts [s]:

- forward Euler (the paper's):  T+ = (1 + a Ts) T + b Ts u + c Ts
- exact zero-order hold:        T+ = e^{a Ts} T + (e^{a Ts} - 1)/a (b u + c)

Euler is exact only as a Ts -> 0; for a Ts < -1 its pole 1 + a Ts turns negative and the
simulated temperature oscillates, for a Ts < -2 it diverges. ZOH is exact for any Ts when u is
held between samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..metrics import rmse
from ..params import DiscreteStep, ThermalParams


@dataclass(frozen=True)
class ContinuousThermal:
    """dT/dt = a T + b u + c with a [1/s] < 0, b [degC/(s A^2)], c [degC/s]."""

    a: float
    b: float
    c: float

    def __post_init__(self):
        for name in ("a", "b", "c"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"ContinuousThermal.{name} must be finite, got {v!r}")
        if self.a >= 0:
            raise ValueError(f"ContinuousThermal.a must be < 0 (heat is lost to the air), got {self.a!r}")

    @classmethod
    def from_physics(cls, R, h, A, c_p, m, T_amb) -> ContinuousThermal:
        """From resistance R [ohm], convection h [W/(m^2 K)], area A [m^2], specific heat c_p
        [J/(kg K)], mass m [kg] and ambient T_amb [degC] (eq. 2)."""
        cm = c_p * m
        return cls(a=-h * A / cm, b=R / cm, c=h * A * T_amb / cm)

    @classmethod
    def from_discrete(cls, p: ThermalParams) -> ContinuousThermal:
        """Undo the paper's forward-Euler discretisation."""
        return cls(a=p.a, b=p.b, c=p.c)

    @property
    def T_amb(self) -> float:
        return -self.c / self.a

    def derivative(self, T, u):
        """dT/dt [degC/s]."""
        return self.a * T + self.b * u + self.c

    def steady_state(self, u):
        """Equilibrium temperature [degC] for a constant input u = I^2 [A^2] (dT/dt = 0)."""
        return -(self.b * u + self.c) / self.a

    def discretize(self, Ts: float, method: str = "euler") -> DiscreteThermal:
        """Discrete (a_c, b_c, c_c) for sampling period Ts [s]; method 'euler' or 'zoh'."""
        if not (np.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a finite number > 0, got {Ts!r}")
        if method == "euler":
            a_c, g = 1.0 + self.a * Ts, Ts
        elif method == "zoh":
            a_c = float(np.exp(self.a * Ts))
            g = (a_c - 1.0) / self.a
        else:
            raise ValueError(f"method must be 'euler' or 'zoh', got {method!r}")
        return DiscreteThermal(Ts=Ts, a_c=a_c, b_c=self.b * g, c_c=self.c * g)


@dataclass(frozen=True)
class DiscreteThermal(DiscreteStep):
    """A discrete thermal model that, unlike ThermalParams, allows any pole (an unstable Euler
    discretisation is something the course wants to show, not forbid)."""

    Ts: float
    a_c: float
    b_c: float
    c_c: float


def simulate(p, u, T0: float) -> np.ndarray:
    """Temperatures T[0..K] for inputs u[0..K-1] (u = I^2 [A^2]) from T0 [degC]; length K+1."""
    u = np.asarray(u, dtype=float)
    if u.ndim != 1:
        raise ValueError(f"u must be 1-D, got shape {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("input u contains NaN or inf")
    T = np.empty(u.size + 1)
    T[0] = T0
    for k in range(u.size):
        T[k + 1] = p.step(T[k], u[k])
    return T


def simulate_exact(model: ContinuousThermal, t, u_of_t, T0: float) -> np.ndarray:
    """The continuous model integrated to tolerance 1e-9 (scipy), at times t [s]."""
    from scipy.integrate import solve_ivp

    t = np.asarray(t, dtype=float)
    sol = solve_ivp(
        lambda tt, T: model.derivative(T, u_of_t(tt)), (t[0], t[-1]), [T0], t_eval=t,
        rtol=1e-9, atol=1e-9, max_step=float(np.min(np.diff(t))) if t.size > 1 else np.inf,
    )
    return sol.y[0]


@dataclass(frozen=True)
class ThermalFit:
    """Least-squares result: discrete parameters, residual RMS [degC] and sample count."""

    params: ThermalParams
    rmse: float
    n: int


def fit(T, u, Ts: float) -> ThermalFit:
    """Least-squares (a_c, b_c, c_c) from a record: T[k+1] ~ a_c T[k] + b_c u[k] + c_c.

    T: measured temperatures [degC] (K samples), u: inputs I^2 [A^2] (K samples, u[k] applied
    between T[k] and T[k+1]; the last one is unused). A record with constant u cannot separate
    b_c from c_c, and one that never leaves equilibrium cannot give a_c: both raise ValueError.
    """
    T = np.asarray(T, dtype=float)
    u = np.asarray(u, dtype=float)
    if T.ndim != 1 or u.shape != T.shape:
        raise ValueError(f"T and u must be 1-D of equal length, got {T.shape} and {u.shape}")
    if T.size < 4:
        raise ValueError(f"need at least 4 samples to fit 3 parameters, got {T.size}")
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(u))):
        raise ValueError("T or u contains NaN or inf")
    A = np.column_stack([T[:-1], u[:-1], np.ones(T.size - 1)])
    if np.linalg.matrix_rank(A) < 3:
        raise ValueError("the record does not excite the model: need varying input and temperature")
    coef, *_ = np.linalg.lstsq(A, T[1:], rcond=None)
    return ThermalFit(ThermalParams(Ts=Ts, a_c=coef[0], b_c=coef[1], c_c=coef[2]),
                      rmse(T[1:], A @ coef), int(T.size))


def fit_output_error(T, u, Ts: float, sensor_lag_s: float = 0.0) -> ThermalFit:
    """(a_c, b_c, c_c) that make the *simulated* sensor reading match the record.

    One-step least squares (fit) explains each sample from the previous *measured* one; behind a
    sensor with a first-order lag that regression is biased (the lag reads as a slower spring). An
    output-error fit simulates the spring from the first sample, passes it through the sensor's
    known lag (time constant sensor_lag_s [s], from its datasheet; 0 for none) and minimises the
    simulated-minus-measured error. Starts from the least-squares answer. rmse is that output
    error [degC].
    """
    from scipy.optimize import least_squares

    if not (np.isfinite(sensor_lag_s) and sensor_lag_s >= 0):
        raise ValueError(f"sensor_lag_s must be a finite number >= 0, got {sensor_lag_s!r}")
    start = fit(T, u, Ts).params  # also validates T, u
    T = np.asarray(T, dtype=float)
    u = np.asarray(u, dtype=float)
    alpha = float(np.exp(-Ts / sensor_lag_s)) if sensor_lag_s > 0 else 0.0

    def reading(x):
        a_c, b_c, c_c = x
        Ts_, Tm = T[0], T[0]
        out = np.empty_like(T)
        out[0] = Tm
        for k in range(T.size - 1):
            Ts_ = a_c * Ts_ + b_c * u[k] + c_c
            Tm = alpha * Tm + (1 - alpha) * Ts_
            out[k + 1] = Tm
        return out

    sol = least_squares(lambda x: reading(x) - T, [start.a_c, start.b_c, start.c_c],
                        bounds=([1e-6, 1e-9, -np.inf], [1 - 1e-9, np.inf, np.inf]))
    return ThermalFit(ThermalParams(Ts=Ts, a_c=sol.x[0], b_c=sol.x[1], c_c=sol.x[2]),
                      rmse(T, reading(sol.x)), int(T.size))


def resample(p: ThermalParams, Ts: float) -> ThermalParams:
    """The same continuous model at another sampling period, reading p as an exact (ZOH)
    discretisation: a = ln(a_c)/Ts, then discretised again by ZOH at the new Ts [s]."""
    a = float(np.log(p.a_c)) / p.Ts
    g = (p.a_c - 1.0) / a  # ZOH input gain factor at the old Ts
    d = ContinuousThermal(a=a, b=p.b_c / g, c=p.c_c / g).discretize(Ts, "zoh")
    return ThermalParams(Ts=Ts, a_c=d.a_c, b_c=d.b_c, c_c=d.c_c)
