"""One closed loop for every controller: plant, sensors, estimator, controller, scenario -> record.

Per sample k (t_k = k Ts):

    reading_k = plant's sensors at t_k  (T_meas [degC], y_meas [N/m])
    u_k, info = controller(T_meas, y_meas, y_ref(t_k))      u = I^2 [A^2] in [0, 1]
    plant.step(sqrt(u_k))  -> reading_{k+1}                 the supply takes a current

Controllers see only the readings: EKF-MPC carries its own EKF (sma_lab.estimation.SGPIEKF),
PID and feedforward use the measurements directly. The record also keeps the plant's hidden
truth (temperature and stiffness), used for metrics and plots only.

Two plants with the same interface (reset() -> Reading, step(current_A) -> Reading, Ts):

- ``PaperPlant`` ("paper mode"): the paper's SGPI state-space model with process noise Q_c and
  measurement noise R_c (Section 4). The MPC's model equals the plant: no mismatch.
- ``sma_lab.rig.Rig`` ("rig mode"): the physics-based bench. The controllers' model is then the
  SGPI (and thermal model) identified from the rig's own identification run, so the mismatch
  is real.

Scenario (Table 5): y_ref steps 80 -> 90 -> 110 -> 150 -> 120 -> 90 N/m, each level held for
``step_s`` seconds, 40 s by default: the slowest settling time in Table 5 is 25.8 s, and 40 s
leaves every step time to settle plus at least 14 s for the steady error. 80 N/m sits just
below the spring's cold stiffness (80.6 N/m) and u >= 0 cannot cool, so the first level is
only the start; the five steps after it are judged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from . import estimation
from .controllers.feedforward import FeedforwardController
from .controllers.mpc import MPC, RTIMPC, MPCSettings
from .controllers.pid import PIDGains, StiffnessPID, relay_experiment, ziegler_nichols
from .metrics import DEFAULT_BAND, DEFAULT_SMOOTH_S, steps_summary
from .model import StateSpaceModel
from .params import PAPER, Preset
from .rig import Reading

TABLE5_LEVELS = (80.0, 90.0, 110.0, 150.0, 120.0, 90.0)
CONTROLLERS = ("EKF-MPC", "PID", "Feedforward")


# --- scenario ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """Piecewise-constant stiffness reference: levels [N/m], each held step_s [s], sampled at Ts [s]."""

    levels: tuple = TABLE5_LEVELS
    step_s: float = 40.0
    Ts: float = 0.1

    def __post_init__(self):
        lv = tuple(float(v) for v in self.levels)
        if len(lv) < 2 or not all(math.isfinite(v) for v in lv):
            raise ValueError(f"Scenario.levels needs at least 2 finite levels, got {self.levels!r}")
        if any(a == b for a, b in zip(lv[:-1], lv[1:], strict=True)):
            raise ValueError("Scenario.levels: consecutive levels must differ (each change is a step)")
        object.__setattr__(self, "levels", lv)
        for name in ("step_s", "Ts"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Scenario.{name} must be a finite number > 0, got {v!r}")
        if self.step_s < 10 * self.Ts:
            raise ValueError(f"Scenario.step_s must hold at least 10 samples, got {self.step_s} s")

    @property
    def samples_per_level(self) -> int:
        return int(round(self.step_s / self.Ts))

    @property
    def n_samples(self) -> int:
        return self.samples_per_level * len(self.levels)

    def reference(self) -> tuple[np.ndarray, np.ndarray]:
        """(t [s], y_ref [N/m]) for every sample."""
        y_ref = np.repeat(np.asarray(self.levels), self.samples_per_level)
        return np.arange(y_ref.size) * self.Ts, y_ref


# --- paper-mode plant -------------------------------------------------------------------------
class PaperPlant:
    """The paper's SGPI state-space model as a plant with noisy sensors ("paper mode").

    PaperPlant(preset=PAPER, noise=NoiseSpec.paper(), seed=0, I_max=1.0):
    x(k+1) = f(x) + B I^2 + omega, omega ~ N(0, noise.Q); readings T_meas, y_meas = H x + nu,
    nu ~ N(0, noise.R). Same interface as sma_lab.rig.Rig (reset, step, Ts, true_state);
    length_m is NaN (the model has no length). Same seed, same numbers.
    """

    def __init__(self, preset: Preset = PAPER, noise: estimation.NoiseSpec | None = None, seed=0,
                 I_max: float = 1.0):
        self.model = StateSpaceModel(preset)
        self.noise = estimation.NoiseSpec.paper() if noise is None else noise
        if not isinstance(self.noise, estimation.NoiseSpec) or self.noise.nx != self.model.nx:
            raise ValueError(f"noise must be a NoiseSpec for {self.model.nx} states")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
        if not (math.isfinite(I_max) and I_max > 0):
            raise ValueError(f"I_max must be a finite number > 0 [A], got {I_max!r}")
        self.seed, self.I_max = int(seed), float(I_max)
        self.Ts = preset.thermal.Ts
        # the same noise factorisation as sma_lab.estimation.simulate_truth
        self._Lq = estimation.covariance_factor(self.noise.Q)
        self._Lr = estimation.covariance_factor(self.noise.R)
        self.reset()

    def reset(self) -> Reading:
        self._rng = np.random.default_rng(self.seed)
        self._k = 0
        self.x = self.model.initial_state()
        return self._measure(0.0)

    def step(self, current_A: float) -> Reading:
        I = float(current_A)
        if not math.isfinite(I):
            raise ValueError(f"current_A must be finite, got {current_A!r}")
        I = min(max(I, 0.0), self.I_max)
        omega = self._Lq @ self._rng.standard_normal(self.model.nx)
        self.x = self.model.step(self.x, I * I) + omega
        self._k += 1
        return self._measure(I)

    def _measure(self, I: float) -> Reading:
        z = self.model.H @ self.x + self._Lr @ self._rng.standard_normal(2)
        return Reading(t=self._k * self.Ts, current_A=I, T_meas=float(z[0]), length_m=float("nan"),
                       y_meas=float(z[1]))

    def true_state(self):
        """(T [degC], y [N/m]) of the hidden state (plots and metrics only)."""
        return float(self.x[0]), self.model.output(self.x)


def _truth(plant) -> tuple[float, float]:
    """The plant's hidden (temperature, stiffness), whichever plant it is."""
    st = plant.true_state()
    if isinstance(st, tuple):
        return st
    return float(st.T), float(st.k)  # sma_lab.rig.TrueState


# --- EKF + MPC as one measurement-driven controller --------------------------------------------
class EKFMPC:
    """The paper's EKF-MPC: an SGPIEKF estimates the 12 states from (T_meas, y_meas), the MPC
    (IPOPT, or the RTI variant with solver="rti") plans from the estimate.

    EKFMPC(model, noise, settings=MPCSettings(), solver="ipopt", P0=None): model is the
    controller's model (the plant's in paper mode, the identified one on the rig); noise the
    EKF's Q_a, R_a. Call with (T_meas, y_meas, y_ref) -> (u, info).
    """

    def __init__(self, model: StateSpaceModel, noise: estimation.NoiseSpec,
                 settings: MPCSettings | None = None, solver: str = "ipopt", P0=None):
        if solver not in ("ipopt", "rti"):
            raise ValueError(f"solver must be 'ipopt' or 'rti', got {solver!r}")
        self.model, self.noise, self.P0 = model, noise, P0
        self.mpc = (MPC if solver == "ipopt" else RTIMPC)(model, settings)
        self.name = "EKF-MPC" if solver == "ipopt" else "EKF-RTI-MPC"
        self.reset()

    @property
    def settings(self) -> MPCSettings:
        return self.mpc.settings

    def reset(self):
        self.ekf = estimation.SGPIEKF.from_noise(self.model, self.noise, P0=self.P0)
        self.mpc.reset()
        self.u_prev = 0.0
        self._first = True

    def __call__(self, T_meas: float, y_meas: float, y_ref: float):
        z = np.array([T_meas, y_meas])
        if self._first:  # the first reading is of the initial state: update only
            self.ekf.update(z)
            self._first = False
        else:
            self.ekf.step(z, self.u_prev)
        st = self.mpc.step(self.ekf.x, self.u_prev, y_ref)
        du = st.u - self.u_prev
        self.u_prev = st.u
        # y_plan[0] = y(k+1) is fixed before u(k) acts; the bounds apply to y(k+2..k+Np)
        return st.u, {"success": st.success, "iterations": st.iterations, "solve_time_s": st.solve_time_s,
                      "T_hat": float(self.ekf.x[0]), "y_hat": self.ekf.y_hat, "du": du, "slack": st.slack,
                      "y_plan_min": float(st.y_plan[1:].min()), "y_plan_max": float(st.y_plan[1:].max())}


# --- the loop ---------------------------------------------------------------------------------
@dataclass
class LoopRecord:
    """Everything of one closed-loop run (arrays of length N, sample k at t[k]).

    t [s]; y_ref [N/m]; u [A^2] applied from t[k] to t[k+1]; current_A = sqrt(u) [A];
    T_meas [degC], y_meas [N/m]: the readings the controller saw; T_true, y_true: the plant's
    hidden truth; info: the controller's per-sample extras as arrays (e.g. MPC solve times);
    wall_s: wall time of the run.
    """

    controller: str
    t: np.ndarray
    y_ref: np.ndarray
    u: np.ndarray
    current_A: np.ndarray
    T_meas: np.ndarray
    y_meas: np.ndarray
    T_true: np.ndarray
    y_true: np.ndarray
    info: dict = field(default_factory=dict)
    wall_s: float = 0.0

    def metrics(self, band: float = DEFAULT_BAND, signal: str = "true") -> dict:
        """Table 5 step metrics of this run on the true (default) or measured stiffness."""
        if signal not in ("true", "measured"):
            raise ValueError(f"signal must be 'true' or 'measured', got {signal!r}")
        y = self.y_true if signal == "true" else self.y_meas
        return steps_summary(self.t, y, self.y_ref, band)


def run(controller, plant, scenario: Scenario | None = None) -> LoopRecord:
    """Run one controller on one plant through the scenario (plant and controller are reset)."""
    scenario = Scenario(Ts=plant.Ts) if scenario is None else scenario
    if abs(scenario.Ts - plant.Ts) > 1e-12:
        raise ValueError(f"scenario.Ts ({scenario.Ts}) must equal the plant's Ts ({plant.Ts})")
    t, y_ref = scenario.reference()
    N = t.size
    cols = {k: np.empty(N) for k in ("u", "current_A", "T_meas", "y_meas", "T_true", "y_true")}
    info: dict[str, list] = {}
    controller.reset()
    reading = plant.reset()
    t0 = time.perf_counter()
    for k in range(N):
        cols["T_true"][k], cols["y_true"][k] = _truth(plant)
        cols["T_meas"][k], cols["y_meas"][k] = reading.T_meas, reading.y_meas
        u, extra = controller(reading.T_meas, reading.y_meas, y_ref[k])
        u = min(max(float(u), 0.0), 1.0)
        for key, v in extra.items():
            info.setdefault(key, []).append(v)
        reading = plant.step(math.sqrt(u))
        cols["u"][k], cols["current_A"][k] = u, reading.current_A  # what the supply delivered
    wall = time.perf_counter() - t0
    return LoopRecord(getattr(controller, "name", type(controller).__name__), t, y_ref, **cols,
                      info={k: np.asarray(v) for k, v in info.items()}, wall_s=wall)


# --- PID tuning: relay experiment, Ziegler-Nichols, fine-tune ----------------------------------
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


def tune_pid(plant_factory, scenario: Scenario | None = None, y_set: float = 110.0, u_bias: float = 0.45,
             d: float = 0.3, h: float = 1.0, kp_grid=KP_GRID, ti_grid=TI_GRID,
             td_scale: float = 0.0) -> PIDTuning:
    """Relay experiment on a fresh plant, ZN classic gains, then the grid fine-tune (PIDTuning).

    plant_factory() -> a fresh plant. td_scale multiplies ZN's Td (0: PI, since the noisy
    stiffness measurement makes derivative action add noise rather than damping).
    """
    relay = relay_experiment(plant_factory(), y_set, u_bias, d, h)
    zn = ziegler_nichols(relay.Ku, relay.Pu, "classic")
    scenario = Scenario(Ts=relay.t[1] - relay.t[0]) if scenario is None else scenario
    best, grid = None, []
    for kp in kp_grid:
        for ti in ti_grid:
            g = zn.scaled(kp, ti, td_scale)
            rec = run(StiffnessPID(g, scenario.Ts), plant_factory(), scenario)
            avg = rec.metrics()["average"]
            score = avg["rmse"] + OVERSHOOT_COST * avg["overshoot_pct"]
            grid.append((kp, ti, score))
            if best is None or score < best[0]:
                best = (score, kp, ti, g)
    _, kp, ti, g = best
    return PIDTuning(relay.Ku, relay.Pu, zn, g, kp, ti, td_scale, tuple(grid))


# --- the comparison ---------------------------------------------------------------------------
@dataclass
class Setup:
    """A plant factory and the controllers' view of it: the model preset they use, the EKF's
    noise, and how that model was obtained."""

    mode: str
    plant_factory: object
    preset: Preset
    noise: estimation.NoiseSpec
    source: str
    extra: dict = field(default_factory=dict)


def paper_setup(noise: estimation.NoiseSpec | None = None, seed: int = 0) -> Setup:
    """Paper mode: plant = PAPER SGPI model with Q_c/R_c noise (R_c as printed, std 0.25 by
    default); controllers use the same model and the EKF the same noise (Q_a = Q_c, R_a = R_c)."""
    noise = estimation.NoiseSpec.paper() if noise is None else noise
    return Setup("paper", lambda: PaperPlant(PAPER, noise, seed), PAPER, noise,
                 "PAPER preset (Table 1, a_c = 0.9398)")


@lru_cache(maxsize=4)
def _rig_identified(seed: int, Ts: float = 0.1):
    """The controllers' model from the rig's identification run (recorded at 0.01 s, as the
    data file): thermal part by an output-error fit through the thermocouple's datasheet lag
    (one-step least squares reads that lag as a slower, hotter spring: notebook 01), resampled to
    the control period Ts; SGPI by sma_lab.identify (PSO + refinement)."""
    from . import identify, rig, thermal

    rec = rig.identification_experiment(seed=seed, Ts=0.01)
    th = thermal.fit_output_error(rec.temperature_degC, rec.current_A**2, rec.Ts,
                                  sensor_lag_s=rig.DEFAULT_RIG.tc_lag)
    hy = identify.fit(rec.temperature_degC, rec.stiffness_N_per_m, "sgpi", seed=seed)
    preset = Preset(thermal=thermal.resample(th.params, Ts), hysteresis=hy.params, n_ops=hy.n_ops,
                    eps=hy.eps, T0=float(rec.temperature_degC[0]),
                    source=f"identified from sma_lab.rig.identification_experiment(seed={seed}, Ts=0.01)")
    return preset, th.rmse, hy.metrics["rmse"]


def rig_setup(seed: int = 0) -> Setup:
    """Rig mode: plant = sma_lab.rig.Rig(seed=seed); the controllers' model is identified from the
    rig's identification run (thermal least squares + SGPI by sma_lab.identify: PSO and
    refinement). The EKF's R_a is the identification residuals' variance (T, y), Q_a the paper's."""
    from . import rig

    preset, T_rmse, y_rmse = _rig_identified(seed)
    noise = estimation.NoiseSpec.from_std(estimation.PAPER_Q_STD[0], estimation.PAPER_Q_STD[1],
                                          max(T_rmse, 0.1), max(y_rmse, 0.1), preset.n_ops)
    return Setup("rig", lambda: rig.Rig(seed=seed, Ts=preset.thermal.Ts), preset, noise,
                 preset.source, {"thermal_fit_rmse_degC": T_rmse, "sgpi_fit_rmse_N_per_m": y_rmse})


def make_controllers(setup: Setup, scenario: Scenario, mpc_settings: MPCSettings | None = None,
                     pid_tuning: PIDTuning | None = None, rti: bool = False) -> dict:
    """The three controllers of Table 5 (plus EKF-RTI-MPC with rti=True) for a setup."""
    model = StateSpaceModel(setup.preset)
    tuning = tune_pid(setup.plant_factory, scenario) if pid_tuning is None else pid_tuning
    ctrls = {
        "EKF-MPC": EKFMPC(model, setup.noise, mpc_settings),
        "PID": StiffnessPID(tuning.gains, scenario.Ts),
        "Feedforward": FeedforwardController(setup.preset),
    }
    if rti:
        ctrls["EKF-RTI-MPC"] = EKFMPC(model, setup.noise, mpc_settings, solver="rti")
    return ctrls


def compare(setup: Setup, scenario: Scenario | None = None, band: float = DEFAULT_BAND,
            mpc_settings: MPCSettings | None = None, pid_tuning: PIDTuning | None = None,
            rti: bool = False) -> dict:
    """Run every controller on fresh plants of the setup: {"records", "metrics", "pid_tuning"}."""
    scenario = Scenario(Ts=setup.preset.thermal.Ts) if scenario is None else scenario
    tuning = tune_pid(setup.plant_factory, scenario) if pid_tuning is None else pid_tuning
    ctrls = make_controllers(setup, scenario, mpc_settings, tuning, rti)
    records = {name: run(c, setup.plant_factory(), scenario) for name, c in ctrls.items()}
    return {"records": records, "metrics": {n: r.metrics(band) for n, r in records.items()},
            "pid_tuning": tuning}


def seed_spread(scenario: Scenario, seeds, pid_tuning: PIDTuning | None = None, setup=paper_setup,
                mpc_settings: MPCSettings | None = None, progress: bool = False) -> dict:
    """How much of a comparison is the noise: compare() once per seed, average RMSE of each.

    For every seed s: setup(seed=s) (a Setup: by default paper_setup, so plant noise seed s),
    then compare(setup, scenario, pid_tuning=pid_tuning, mpc_settings=mpc_settings). pid_tuning:
    one tuning used for every seed (the noise alone varies); None tunes the PID on each seed's
    plant (tune_pid, a grid of scenario runs per seed). progress: a tqdm bar over the seeds.

    Returns {controller: np.ndarray (len(seeds),)} for the controllers of CONTROLLERS: the
    average step RMSE [N/m] (metrics' "average" of the true stiffness) per seed, in seed order.
    """
    from tqdm.auto import tqdm

    seeds = list(seeds)
    if not seeds:
        raise ValueError("seed_spread needs at least one seed")
    rmse = {name: [] for name in CONTROLLERS}
    for seed in tqdm(seeds, desc="seeds", disable=not progress, leave=False):
        res = compare(setup(seed=seed), scenario, mpc_settings=mpc_settings, pid_tuning=pid_tuning)
        for name in CONTROLLERS:
            rmse[name].append(res["metrics"][name]["average"]["rmse"])
    return {name: np.array(v) for name, v in rmse.items()}


def solve_time_stats(record: LoopRecord) -> dict:
    """Median, p95 and max MPC solve time [ms] and the number of failed solves of a run."""
    ts = np.asarray(record.info["solve_time_s"]) * 1e3
    return {"median": float(np.median(ts)), "p95": float(np.percentile(ts, 95)), "max": float(ts.max()),
            "failures": int(np.sum(~np.asarray(record.info["success"], dtype=bool)))}


# --- reproduce --------------------------------------------------------------------------------
STEP_KEYS = ("from", "to", "overshoot_pct", "settling_s", "rmse", "steady_error", "settled")


def _table(metrics: dict) -> dict:
    """{controller: {"steps": [...], "average": {...}}} with plain JSON numbers."""
    return {name: {"steps": [{k: (bool(s[k]) if k == "settled" else float(s[k])) for k in STEP_KEYS}
                             for s in m["steps"]],
                   "average": {k: float(v) for k, v in m["average"].items()}}
            for name, m in metrics.items() if name in CONTROLLERS}


def reproduce_section(out_dir, quick: bool) -> dict:
    """`sma-lab reproduce` section "control": Table 5 in paper mode and on the rig, Figure 12
    (control_figure12_paper.png, control_figure12_rig.png) and the MPC's solve times.

    Full: the default scenario (40 s per level); quick: 10 s per level. mpc_solve_ms and
    mpc_failures pool the EKF-MPC runs of both plants."""
    from pathlib import Path

    from .widgets.control import save_figure12

    out_dir = Path(out_dir)
    scenario = Scenario(step_s=10.0 if quick else 40.0)
    result, solve, failures, extra = {}, [], 0, {}
    for mode, setup in (("paper", paper_setup()), ("rig", rig_setup())):
        res = compare(setup, scenario)
        result[mode] = _table(res["metrics"])
        rec = res["records"]["EKF-MPC"]
        solve.append(np.asarray(rec.info["solve_time_s"]) * 1e3)
        failures += int(np.sum(~np.asarray(rec.info["success"], dtype=bool)))
        tun = res["pid_tuning"]
        extra[mode] = {"model": setup.source, "pid": {"Ku": tun.Ku, "Pu_s": tun.Pu, "Kp": tun.gains.Kp,
                                                       "Ti_s": tun.gains.Ti, "kp_scale": tun.kp_scale,
                                                       "ti_scale": tun.ti_scale},
                       "wall_s": {n: round(r.wall_s, 3) for n, r in res["records"].items()},
                       **{k: float(v) for k, v in setup.extra.items()}}
        save_figure12(res["records"], out_dir / f"control_figure12_{mode}.png", f"{mode} plant")
    ms = np.concatenate(solve)
    return {**result,
            "mpc_solve_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                             "max": float(ms.max())},
            "mpc_failures": failures,
            "scenario": {"levels": list(scenario.levels), "step_s": scenario.step_s, "Ts": scenario.Ts},
            "metrics": {"band": DEFAULT_BAND, "smooth_s": DEFAULT_SMOOTH_S, "signal": "true stiffness"},
            "mpc_settings": {k: v for k, v in MPCSettings().__dict__.items()},
            "details": extra}
