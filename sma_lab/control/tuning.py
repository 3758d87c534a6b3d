"""Tuning a PID on a plant: a relay experiment, Ziegler-Nichols, the linearised loop, a fine-tune.

Tuning starts from an experiment on the plant, as the paper's Ziegler-Nichols "frequency
response" method does: a relay in the loop makes the output oscillate at the critical frequency
(Astrom-Hagglund); amplitude a and period Pu give the ultimate gain Ku = 4 d / (pi sqrt(a^2 - h^2))
for relay amplitude d and hysteresis h. ``ziegler_nichols`` turns (Ku, Pu) into gains;
``loop_margins`` checks the linearised loop with python-control. The relay acts on u = I^2
within the plant's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import paper
from .._checks import check_number
from .pid import PIDGains, StiffnessPID

# --- Ziegler-Nichols from a relay experiment ---------------------------------------------------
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
    d and h, the oscillation's periods measured, and the record (t [s], y, u) for plotting."""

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

    Parameters
    ----------
    plant : sma_lab.plants.base.Plant
        The plant (reset, step(u) -> Reading, Ts, limits).
    y_set : float
        The level the output oscillates around [N/m].
    u_bias, d : float
        The relay's output u = u_bias +- d [A^2], inside the plant's input range.
    h : float
        Relay hysteresis [N/m], a few noise standard deviations so noise cannot chatter it.
    duration, settle : float
        Length of the run and of its discarded start [s].

    Returns
    -------
    RelayResult
        Ku [A^2 per N/m], Pu [s], the amplitude and the record.
    """
    u_bias = check_number("u_bias", u_bias)
    d, h = check_number("d", d, positive=True), check_number("h", h, nonneg=True)
    lim = plant.limits
    if not (lim.u_min <= u_bias - d and u_bias + d <= lim.u_max):
        raise ValueError(f"relay output u_bias +- d must lie in the plant's input range "
                         f"[{lim.u_min:g}, {lim.u_max:g}] A^2, got {u_bias:g} +- {d:g}")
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
        r = plant.step(u[k])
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

    A = df/dx (sma_lab.models.statespace.StateSpaceModel.jacobian), B = [b_c, 0..], C = [0, p_1..p_n].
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
    """Unit reference step response (t [s], y) of the linearised closed loop (python-control).

    The loop is pid_tf in series with the plant, so its derivative acts on the error: exact for a
    PI (Td = 0, what tune_pid tunes); with Td > 0 it has the derivative kick on the step that the
    controller, whose derivative acts on -y, does not.
    """
    import control

    L = control.series(control.tf2ss(pid_tf(gains, model.thermal.Ts)), linearize(model, x_op))
    T = control.feedback(L, 1)
    t = np.arange(0.0, duration, model.thermal.Ts)
    resp = control.step_response(T, t)
    return np.asarray(resp.time), np.asarray(resp.outputs).ravel()


# --- the fine-tune on the plant ----------------------------------------------------------------
@dataclass(frozen=True)
class PIDTuning:
    """How the PID was tuned: the relay result, the ZN start and the fine-tuned gains.

    The fine-tune scales the ZN gains (Kp by kp_scale, Ti by ti_scale, Td by td_scale), chosen
    on a small grid by the lowest score (mean step RMSE + OVERSHOOT_COST x mean overshoot %) of
    the scenario on the same plant, the bench work a practitioner does after ZN. ZN's
    quarter-decay rule is aggressive for a plant whose gain falls on cooling (hysteresis), so
    the grid reaches down to a fifth of ZN's Kp.
    """

    Ku: float
    Pu: float
    zn: PIDGains
    gains: PIDGains
    kp_scale: float
    ti_scale: float
    td_scale: float
    grid: tuple = ()


KP_GRID = (0.2, 0.35, 0.5, 0.75, 1.0)
# fine-tune score = mean step RMSE [N/m] + OVERSHOOT_COST x mean overshoot [%]: the paper tunes
# for "an optimal balance between transient response speed and overshoot suppression"; here
# 10 % overshoot weighs as much as 0.5 N/m of RMSE.
OVERSHOOT_COST = 0.05
TI_GRID = (0.5, 1.0, 2.0)


RELAY_Y_SET = paper.TABLE5_LEVELS[2]  # [N/m] the relay's level for the paper's model: 110, Table 5's middle
RELAY_U_BIAS, RELAY_D = 0.45, 0.3  # the relay's output, as fractions of the supply's range u_max
RELAY_H_NOISE = 4.0  # relay hysteresis, in standard deviations of the stiffness measurement


def tune_pid(plant_factory, scenario=None, y_set: float = RELAY_Y_SET, u_bias: float | None = None,
             d: float | None = None, h: float | None = None, kp_grid=KP_GRID, ti_grid=TI_GRID,
             td_scale: float = 0.0) -> PIDTuning:
    """Relay experiment on a fresh plant, ZN classic gains, then the grid fine-tune (PIDTuning).

    Parameters
    ----------
    plant_factory : callable
        plant_factory() -> a fresh plant (sma_lab.plants.base.Plant).
    scenario : sma_lab.loop.Scenario, optional
        The staircase the fine-tune scores (default the Table 5 staircase at the plant's Ts).
    y_set : float
        The relay's level [N/m] (sma_lab.pipeline scales it into a plant's identified range).
    u_bias, d : float, optional
        The relay's output u_bias +- d [A^2] (default RELAY_U_BIAS and RELAY_D times the plant's u_max).
    h : float, optional
        Relay hysteresis [N/m] (default RELAY_H_NOISE times the plant's stiffness noise std,
        from its SensorSpec).
    kp_grid, ti_grid : sequence of float
        The fine-tune's factors on ZN's Kp and Ti.
    td_scale : float
        Factor on ZN's Td (0: PI, since the noisy stiffness measurement makes derivative action
        add noise rather than damping).

    Returns
    -------
    PIDTuning
        The relay's Ku [A^2 per N/m] and Pu [s], ZN's gains and the chosen ones.
    """
    from ..loop import Scenario, run

    plant = plant_factory()
    u_max, y_std = plant.limits.u_max, plant.sensors.y_std
    u_bias = RELAY_U_BIAS * u_max if u_bias is None else u_bias
    d = RELAY_D * u_max if d is None else d
    h = RELAY_H_NOISE * y_std if h is None else h
    relay = relay_experiment(plant, y_set, u_bias, d, h)
    zn = ziegler_nichols(relay.Ku, relay.Pu, "classic")
    scenario = Scenario(Ts=relay.t[1] - relay.t[0]) if scenario is None else scenario
    best, grid = None, []
    for kp in kp_grid:
        for ti in ti_grid:
            g = zn.scaled(kp, ti, td_scale)
            trial = plant_factory()
            rec = run(StiffnessPID(g, scenario.Ts, trial.limits), trial, scenario)
            avg = rec.metrics()["average"]
            score = avg["rmse"] + OVERSHOOT_COST * avg["overshoot_pct"]
            grid.append((kp, ti, score))
            if best is None or score < best[0]:
                best = (score, kp, ti, g)
    _, kp, ti, g = best
    return PIDTuning(relay.Ku, relay.Pu, zn, g, kp, ti, td_scale, tuple(grid))
