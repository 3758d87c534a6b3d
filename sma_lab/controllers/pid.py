"""Discrete PID with anti-windup and a filtered derivative; Ziegler-Nichols from a relay test.

The controller (ideal form, sampled with period Ts [s]):

    u = bias + Kp [ e + (1/Ti) int e dt + Td d/dt(-y) filtered by 1/(1 + s Td/N) ]

- the derivative acts on the measurement, not on the error, so a reference step gives no kick;
  it is filtered (first order, time constant Td/N) and discretised by backward Euler, which is
  stable for every Td, N and Ts;
- anti-windup by clamping (conditional integration): while the output is saturated the
  integrator does not integrate errors that would push it further into saturation.

Tuning starts from an experiment on the plant, as the paper's Ziegler-Nichols "frequency
response" method does: a relay in the loop makes the output oscillate at the critical frequency
(Astrom-Hagglund); amplitude a and period Pu give the ultimate gain Ku = 4 d / (pi sqrt(a^2 - h^2))
for relay amplitude d and hysteresis h. ``ziegler_nichols`` turns (Ku, Pu) into gains;
``loop_margins`` checks the linearised loop with python-control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import check_number


@dataclass(frozen=True)
class PIDGains:
    """Kp [output unit per error unit], Ti [s] (math.inf: no integral action), Td [s] (0: none),
    N: derivative filter ratio (the filter's time constant is Td/N; typical 5-20)."""

    Kp: float
    Ti: float = math.inf
    Td: float = 0.0
    N: float = 10.0

    def __post_init__(self):
        object.__setattr__(self, "Kp", check_number("PIDGains.Kp", self.Kp))
        ti = float(self.Ti)
        if math.isnan(ti) or ti <= 0:
            raise ValueError(f"PIDGains.Ti must be > 0 (inf for no integral action), got {self.Ti!r}")
        object.__setattr__(self, "Ti", ti)
        object.__setattr__(self, "Td", check_number("PIDGains.Td", self.Td, nonneg=True))
        object.__setattr__(self, "N", check_number("PIDGains.N", self.N, positive=True))

    def scaled(self, kp: float = 1.0, ti: float = 1.0, td: float = 1.0) -> PIDGains:
        """Gains with Kp, Ti and Td multiplied by the given factors (a fine-tune)."""
        return PIDGains(self.Kp * kp, self.Ti * ti, self.Td * td, self.N)

    @property
    def Ki(self) -> float:
        """Integral gain Kp/Ti [per s]."""
        return self.Kp / self.Ti

    @property
    def Kd(self) -> float:
        """Derivative gain Kp Td [s]."""
        return self.Kp * self.Td


class PID:
    """Discrete PID: update(r, y) -> output, clamped to [out_min, out_max].

    PID(gains, Ts, out_min=-inf, out_max=inf, bias=0): bias is the output at zero error and
    zero integral (an operating-point input). reset() clears the integrator and filter.
    """

    def __init__(self, gains: PIDGains, Ts: float, out_min: float = -math.inf, out_max: float = math.inf,
                 bias: float = 0.0):
        if not isinstance(gains, PIDGains):
            raise ValueError("gains must be a PIDGains")
        self.gains = gains
        self.Ts = check_number("Ts", Ts, positive=True)
        lo, hi = float(out_min), float(out_max)
        if math.isnan(lo) or math.isnan(hi) or lo >= hi:
            raise ValueError(f"need out_min < out_max, got out_min={out_min!r}, out_max={out_max!r}")
        self.out_min, self.out_max = lo, hi
        self.bias = check_number("bias", bias)
        self.reset()

    def reset(self):
        self.integral = 0.0
        self.deriv = 0.0
        self._y_prev = None
        self.saturated = False

    def update(self, r: float, y: float) -> float:
        """The output for reference r and measurement y (one sample)."""
        g, Ts = self.gains, self.Ts
        e = float(r) - float(y)
        if not math.isfinite(e):
            raise ValueError(f"PID.update needs finite r and y, got r={r!r}, y={y!r}")
        if g.Td > 0 and self._y_prev is not None:
            # backward-Euler filtered derivative of -y: D = a D - b (y - y_prev)
            a = g.Td / (g.Td + g.N * Ts)
            self.deriv = a * self.deriv - g.Kp * g.N * a * (float(y) - self._y_prev)
        self._y_prev = float(y)
        # integrator including this sample's error (I_k = I_{k-1} + Kp Ts/Ti e_k)
        integral = self.integral + (g.Kp * Ts / g.Ti * e if math.isfinite(g.Ti) else 0.0)
        v = self.bias + g.Kp * e + integral + self.deriv
        # clamping anti-windup: keep the integrator's old value when the output is saturated
        # and this error would push it further into saturation
        if (v > self.out_max and e > 0) or (v < self.out_min and e < 0):
            v = self.bias + g.Kp * e + self.integral + self.deriv
        else:
            self.integral = integral
        u = min(max(v, self.out_min), self.out_max)
        self.saturated = u != v
        return u


# --- Ziegler-Nichols from a relay experiment ------------------------------------------------------
ZN_RULES = {
    # rule: (Kp/Ku, Ti/Pu, Td/Pu)
    "classic": (0.6, 0.5, 0.125),  # Ziegler & Nichols 1942, quarter-amplitude decay
    "some_overshoot": (1 / 3, 0.5, 1 / 3),
    "no_overshoot": (0.2, 0.5, 1 / 3),
    "pi": (0.45, 1 / 1.2, 0.0),
}


def ziegler_nichols(Ku: float, Pu: float, rule: str = "classic", N: float = 10.0) -> PIDGains:
    """PID gains from the ultimate gain Ku and period Pu [s] (ZN_RULES)."""
    Ku = check_number("Ku", Ku, positive=True)
    Pu = check_number("Pu", Pu, positive=True)
    if rule not in ZN_RULES:
        raise ValueError(f"rule must be one of {sorted(ZN_RULES)}, got {rule!r}")
    kp, ti, td = ZN_RULES[rule]
    return PIDGains(Kp=kp * Ku, Ti=ti * Pu, Td=td * Pu, N=N)


@dataclass(frozen=True)
class RelayResult:
    """A relay experiment: ultimate gain Ku, period Pu [s], oscillation amplitude a, the relay's
    d and h, and the record (t [s], y, u) for plotting."""

    Ku: float
    Pu: float
    amplitude: float
    d: float
    h: float
    periods: int
    t: np.ndarray
    y: np.ndarray
    u: np.ndarray


def relay_experiment(plant, y_set: float, u_bias: float, d: float, h: float = 1.0,
                     duration: float = 120.0, settle: float = 40.0) -> RelayResult:
    """Put a relay with hysteresis in the loop and measure the limit cycle.

    plant: anything with reset() and step(current_A) -> reading with ``y_meas`` and ``t``
    (sma_lab.rig.Rig or sma_lab.closed_loop.PaperPlant); the relay's output is u = I^2 [A^2]
    (u_bias +- d, must stay in [0, 1]), applied as I = sqrt(u). y_set [N/m]: the level the
    output oscillates around; h [N/m]: relay hysteresis, a few noise standard deviations so
    noise cannot chatter it. The first ``settle`` seconds are discarded.
    """
    u_bias = check_number("u_bias", u_bias)
    d, h = check_number("d", d, positive=True), check_number("h", h, nonneg=True)
    if not (0 <= u_bias - d and u_bias + d <= 1):
        raise ValueError(f"relay output u_bias +- d must lie in [0, 1], got {u_bias} +- {d}")
    plant.reset()
    r = plant.step(0.0)
    Ts = getattr(plant, "Ts", 0.1)
    n = int(round(duration / Ts))
    t, y, u = np.empty(n), np.empty(n), np.empty(n)
    high = True
    for k in range(n):
        e = y_set - r.y_meas
        if high and e < -h:
            high = False
        elif not high and e > h:
            high = True
        u[k] = u_bias + d if high else u_bias - d
        t[k], y[k] = r.t, r.y_meas
        r = plant.step(math.sqrt(u[k]))
    keep = t >= t[0] + settle
    tk, yk, uk = t[keep], y[keep], u[keep]
    rises = np.nonzero(uk[1:] > uk[:-1])[0] + 1  # relay switches up: one per period
    if rises.size < 3:
        raise ValueError("relay_experiment: no sustained oscillation (fewer than 3 periods); "
                         "adjust u_bias, d or y_set, or run longer")
    Pu = float(np.mean(np.diff(tk[rises])))
    seg = yk[rises[0]:rises[-1]]
    a = 0.5 * float(seg.max() - seg.min())
    if a <= h:
        raise ValueError(f"relay_experiment: amplitude {a:.3g} does not exceed the hysteresis h={h}")
    Ku = 4 * d / (math.pi * math.sqrt(a**2 - h**2))
    return RelayResult(Ku, Pu, a, d, h, int(rises.size - 1), t, y, u)


# --- the linearised loop (python-control) ---------------------------------------------------------
def pid_tf(gains: PIDGains, Ts: float):
    """The discrete PID above as a python-control transfer function from e to u.

    The derivative acts on -y in the controller; for the loop's margins (r = 0) that equals
    acting on e, so one transfer function serves both.
    """
    import control

    Kp, Ti, Td, N = gains.Kp, gains.Ti, gains.Td, gains.N
    z = control.tf([1, 0], [1], Ts)
    C = Kp + 0 * z
    if math.isfinite(Ti):
        C = C + Kp * Ts / Ti * z / (z - 1)  # the integrator above: I_k = I_{k-1} + Kp Ts/Ti e_k
    if Td > 0:
        a = Td / (Td + N * Ts)
        C = C + Kp * N * a * (z - 1) / (z - a)
    return control.minreal(C, verbose=False)


def linearize(model, x_op):
    """The SGPI model linearised at state x_op as a discrete python-control state space u -> y.

    A = df/dx (sma_lab.model.StateSpaceModel.jacobian), B = [b_c, 0..], C = [0, p_1..p_n].
    Hysteresis makes this a one-sided picture: at a point on the heating branch it describes
    small increases of u; when the input falls the operators freeze and the true gain is lower.
    """
    import control

    A = model.jacobian(x_op)
    return control.ss(A, model.B.reshape(-1, 1), model.H[1:2], [[0.0]], model.thermal.Ts)


def heating_point(model, y_target: float, rate: float = 0.05):
    """A state on the heating branch with output y_target: heat slowly from rest (T rises by
    ``rate`` degC per sample) until y reaches y_target. Raises ValueError if it never does."""
    x = model.initial_state()
    for _ in range(100000):
        if model.output(x) >= y_target:
            return x
        T_next = x[0] + rate
        x = model.step(x, (T_next - model.thermal.a_c * x[0] - model.thermal.c_c) / model.thermal.b_c)
        if x[0] > 400:
            break
    raise ValueError(f"y_target={y_target} is not reachable on the model's heating branch")


def loop_margins(model, x_op, gains: PIDGains) -> dict:
    """Gain margin (factor), phase margin [deg] and crossover frequencies [rad/s] of the loop
    PID x linearised plant at x_op, and whether the closed loop is stable (python-control)."""
    import control

    L = control.series(control.tf2ss(pid_tf(gains, model.thermal.Ts)), linearize(model, x_op))
    gm, pm, wcg, wcp = control.margin(L)
    T = control.feedback(L, 1)
    poles = control.poles(T)
    return {"gain_margin": float(gm), "phase_margin_deg": float(pm), "w_gain_crossover": float(wcp),
            "w_phase_crossover": float(wcg), "closed_loop_stable": bool(np.all(np.abs(poles) < 1)),
            "max_pole_radius": float(np.max(np.abs(poles)))}


def linear_step(model, x_op, gains: PIDGains, duration: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Unit reference step response (t [s], y) of the linearised closed loop (python-control)."""
    import control

    L = control.series(control.tf2ss(pid_tf(gains, model.thermal.Ts)), linearize(model, x_op))
    T = control.feedback(L, 1)
    t = np.arange(0.0, duration, model.thermal.Ts)
    resp = control.step_response(T, t)
    return np.asarray(resp.time), np.asarray(resp.outputs).ravel()


class StiffnessPID:
    """The PID of the comparison: stiffness error -> u = I^2 in [u_min, u_max], measurements only.

    Call with (T_meas, y_meas, y_ref) -> (u, info); the temperature is not used.
    """

    name = "PID"

    def __init__(self, gains: PIDGains, Ts: float, u_min: float = 0.0, u_max: float = 1.0,
                 bias: float = 0.0):
        self.pid = PID(gains, Ts, u_min, u_max, bias)

    @property
    def gains(self) -> PIDGains:
        return self.pid.gains

    def reset(self):
        self.pid.reset()

    def __call__(self, T_meas: float, y_meas: float, y_ref: float):
        u = self.pid.update(y_ref, y_meas)
        return u, {"saturated": self.pid.saturated}
