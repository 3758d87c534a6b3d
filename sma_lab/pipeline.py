"""Any plant -> identified models -> tuned controllers -> the comparison (what `sma-lab compare` runs).

Nothing here is a constant of one bench: every number a controller needs is derived from the
plant it will drive.

- **Identification** (``identify_rig``): the paper's protocol on the rig (heat at the supply's
  I_max until the thermocouple reads A_f, then cool; Section 2.4), recorded at 0.01 s; the thermal
  model by an output-error fit through the rig's own thermocouple lag (its datasheet, RigParams.
  tc_lag), resampled to the control period; the SGPI by sma_lab.identify (PSO and refinement),
  fitted against the spring's own temperature as that thermal model reconstructs it from the
  current (``spring_temperature``), not against the lagging thermocouple.
- **Limits**: the input range is the plant's supply ([0, I_max^2] A^2); the reachable output
  range is the identified model's, from its cold stiffness at ambient to its peak after heating
  to the steady temperature at full supply (``output_range``).
- **Scenario**: Table 5's staircase expressed as fractions of the paper's model range and
  mapped into the identified range (``scaled_levels``): the paper's plant gets 80 -> 90 -> 110 ->
  150 -> 120 -> 90 N/m exactly, a stiffer spring the same steps higher up.
- **Controllers**: MPC bounds from the limits, the relay's set point scaled like a level, its
  output a fraction of the supply and its hysteresis four standard deviations of the stiffness
  sensor, the feedforward's MRAC dead zone two of the thermocouple's (sma_lab.control).

``paper_setup`` (paper mode: the plant is the paper's model) and ``rig_setup(params)`` (any
RigParams) give a Setup; ``compare`` runs the controllers on it; ``compare_summary`` is the JSON
of `sma-lab compare`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from . import metrics, paper
from .control.ekf_mpc import EKFMPC
from .control.feedforward import FeedforwardController
from .control.mpc import MPCSettings
from .control.pid import StiffnessPID
from .control.tuning import RELAY_Y_SET, PIDTuning, tune_pid
from .estimation.ekf import PAPER_Q_STD, NoiseSpec
from .loop import Scenario, run
from .metrics import DEFAULT_BAND
from .models.hysteresis import SGPI, triangle_loop
from .models.statespace import StateSpaceModel
from .params import PAPER, Preset
from .plants.base import PlantLimits, SensorSpec
from .plants.paper import PaperPlant
from .plants.rig import DEFAULT_RIG, Rig, RigParams

CONTROLLERS = ("EKF-MPC", "PID", "Feedforward")
TABLE_ROWS = CONTROLLERS + ("Oracle",)  # the rows of the control schema
IDENTIFICATION_TS = 0.01  # [s] the identification run is logged at 100 Hz, like the shipped record


# --- ranges and levels ------------------------------------------------------------------------
def output_range(preset: Preset, u_max: float = 1.0) -> tuple[float, float]:
    """The stiffness range [N/m] a model reaches: heated from ambient to the steady temperature at
    u_max [A^2] and back (a major loop, sma_lab.models.hysteresis.triangle_loop).

    Parameters
    ----------
    preset : Preset
        The model.
    u_max : float
        The supply's largest input [A^2].

    Returns
    -------
    tuple of float
        (y_min, y_max) [N/m].
    """
    th = preset.thermal
    T_lo, T_hi = th.T_amb, th.steady_state(u_max)
    if not T_hi > T_lo:
        raise ValueError(f"the model does not heat above ambient at u_max = {u_max:g} A^2")
    y = SGPI(preset.hysteresis, preset.n_ops, preset.eps).simulate(triangle_loop(T_lo, T_hi))
    return float(y.min()), float(y.max())


@lru_cache(maxsize=1)
def reference_range() -> tuple[float, float]:
    """The paper's model's output range [N/m] (output_range of PAPER with its 1 A supply): the
    range Table 5's levels are expressed in."""
    return output_range(PAPER, 1.0)


def scaled_levels(y_range, levels=paper.TABLE5_LEVELS) -> tuple:
    """Levels of the paper's model range [N/m] mapped into another output range (rounded to 0.01 N/m).

    Each level L becomes y_lo + f (y_hi - y_lo) with f = (L - lo) / (hi - lo), (lo, hi) the
    paper's model range (reference_range): the paper's own range returns the levels unchanged.

    Parameters
    ----------
    y_range : tuple of float
        (y_lo, y_hi) [N/m] of the plant's identified model.
    levels : sequence of float
        Levels in the paper's range [N/m] (default Table 5's).

    Returns
    -------
    tuple of float
        The scaled levels [N/m].
    """
    lo, hi = reference_range()
    y_lo, y_hi = (float(v) for v in y_range)
    if not (np.isfinite(y_lo) and np.isfinite(y_hi) and y_hi > y_lo):
        raise ValueError(f"y_range must be finite with y_hi > y_lo, got {y_range!r}")
    return tuple(round(y_lo + (float(L) - lo) / (hi - lo) * (y_hi - y_lo), 2) for L in levels)


# --- set-ups -------------------------------------------------------------------------------------
@dataclass
class Setup:
    """A plant factory and the controllers' view of it.

    mode: 'paper' or 'rig'; plant_factory() -> a fresh plant; preset: the model the controllers
    use; noise: the EKF's Q_a, R_a; limits: the plant's input range with the identified output
    range; sensors: the instruments' datasheet; levels: the Table 5 staircase in this plant's
    range [N/m]; source: how the model was obtained; extra: fit quality and the like.
    """

    mode: str
    plant_factory: object
    preset: Preset
    noise: NoiseSpec
    limits: PlantLimits
    sensors: SensorSpec
    levels: tuple
    source: str
    extra: dict = field(default_factory=dict)

    def scenario(self, step_s: float = 40.0) -> Scenario:
        """The staircase of this set-up at the model's Ts, each level held step_s [s]."""
        return Scenario(levels=self.levels, step_s=step_s, Ts=self.preset.thermal.Ts)


def paper_setup(noise: NoiseSpec | None = None, seed: int = 0) -> Setup:
    """Paper mode: plant = the PAPER SGPI model with Q_c/R_c noise (R_c as printed, std 0.25 by
    default); the controllers use the same model and the EKF the same noise (Q_a = Q_c, R_a = R_c).

    Parameters
    ----------
    noise : NoiseSpec, optional
        The plant's (and the EKF's) noise.
    seed : int
        The plant's noise seed.

    Returns
    -------
    Setup
        The paper-mode set-up, with Table 5's levels.
    """
    noise = NoiseSpec.paper() if noise is None else noise
    plant = PaperPlant(PAPER, noise, seed)
    y_range = reference_range()
    return Setup("paper", lambda: PaperPlant(PAPER, noise, seed), PAPER, noise,
                 plant.limits.with_output_range(*y_range), plant.sensors, scaled_levels(y_range),
                 "PAPER preset (Table 1, a_c = 0.9398)")


@dataclass(frozen=True)
class Identification:
    """What the identification of a rig gives: the controllers' model and how well it fits.

    preset: thermal + SGPI model at the control period; thermal_rmse [degC] and sgpi_rmse [N/m]:
    the fits' output errors on the identification record; output_range [N/m] of the model;
    record: the identification run (sma_lab.plants.rig.RigRecord); I_A: its heating current;
    against: the temperature the SGPI was fitted against ('spring' or 'sensor', identify_rig);
    sgpi_fit: the SGPI fit's FitResult.provenance() (seed kept, every restart's MSE, parameters on
    a bound).
    """

    preset: Preset
    thermal_rmse: float
    sgpi_rmse: float
    output_range: tuple
    record: object
    I_A: float
    against: str = "spring"
    sgpi_fit: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready numbers (the "identification" of `sma-lab compare`)."""
        th = self.preset.thermal
        return {"heating_current_A": self.I_A, "samples": len(self.record), "Ts_record_s": self.record.Ts,
                "thermal": {"a_c": th.a_c, "b_c": th.b_c, "c_c": th.c_c, "Ts": th.Ts,
                            "time_constant_s": th.time_constant_zoh, "rmse_degC": self.thermal_rmse},
                "sgpi": {"params": {k: float(v) for k, v in self.preset.hysteresis.__dict__.items()},
                         "rmse_N_per_m": self.sgpi_rmse, "fitted_against": self.against,
                         **self.sgpi_fit},
                "output_range_N_per_m": list(self.output_range)}


@lru_cache(maxsize=8)
def identify_rig(params: RigParams = DEFAULT_RIG, seed: int = 0, Ts: float = 0.1,
                 against: str = "spring") -> Identification:
    """The controllers' model from a rig's identification run (module docstring).

    Parameters
    ----------
    params : RigParams
        The rig.
    seed : int
        The rig's noise seed and the first PSO seed (identify.HEADLINE_RESTARTS swarm runs from
        it, the best kept, its box extended where it ends on a bound: identify.EXTEND_ROUNDS).
    Ts : float
        The control period the thermal model is resampled to [s].
    against : str
        The temperature the SGPI is fitted against: 'spring' (default: reconstructed by the
        thermal fit, spring_temperature) or 'sensor' (the thermocouple's readings, as the kit
        did before; notebook 06 compares the two).

    Returns
    -------
    Identification
        The model, its fit errors and output range.

    Notes
    -----
    The result is also kept on disk (sma_lab._cache: keyed by the arguments and the package's
    source), so notebooks, sweep workers and commands identify each rig once.
    """
    from ._cache import cached
    from ._checks import check_choice

    check_choice("against", against, ("spring", "sensor"))
    return cached("identify_rig", (params, int(seed), float(Ts), against),
                  lambda: _identify_rig(params, seed, Ts, against))


def spring_temperature(rec, thermal_params) -> np.ndarray:
    """The spring's temperature [degC] during a record, reconstructed by a thermal model from the current.

    The thermocouple lags the spring (a first-order lag of ~0.2 s on the default rig, seconds on
    a slow sensor), and the lag depends on how fast the spring heats: during the identification's
    full-current heating the spring leads the reading by several degC, at a hold of the staircase
    by none. A hysteresis model fitted against the *reading* learns the fast heating's shifted
    branch as if it were the spring's: on the default rig it then predicted a 62 degC hold from
    the cold state 20 N/m too stiff (notebook 06 shows it). Fitted against the spring's
    temperature the map holds at any heating rate, and the EKF-MPC, whose model carries the
    thermocouple as a state of its own, drives it by the spring's temperature ('next').

    Parameters
    ----------
    rec : sma_lab.plants.rig.RigRecord
        The record (current_A held from each sample to the next; the first reading at rest, where
        the thermocouple reads the spring).
    thermal_params : sma_lab.params.ThermalParams
        The thermal model at the record's period (thermal.fit_output_error of the record).

    Returns
    -------
    numpy.ndarray
        T[k] [degC] at each sample of the record.
    """
    from .models import thermal

    u = np.asarray(rec.current_A, dtype=float) ** 2
    return thermal.simulate(thermal_params, u[:-1], float(rec.temperature_degC[0]))


def _identify_rig(params: RigParams, seed: int, Ts: float, against: str) -> Identification:
    from . import identify
    from .models import thermal
    from .plants.rig import identification_experiment

    rec = identification_experiment(params, seed=seed, Ts=IDENTIFICATION_TS)
    th = thermal.fit_output_error(rec.temperature_degC, rec.current_A**2, rec.Ts, sensor_lag_s=params.tc_lag)
    T_fit = spring_temperature(rec, th.params) if against == "spring" else rec.temperature_degC
    hy = identify.fit(T_fit, rec.stiffness_N_per_m, "sgpi", seed=seed, restarts=identify.HEADLINE_RESTARTS,
                      extend=identify.EXTEND_ROUNDS)
    which = "the default rig" if params == DEFAULT_RIG else "a custom RigParams"
    preset = Preset(thermal=thermal.resample(th.params, Ts), hysteresis=hy.params, n_ops=hy.n_ops,
                    eps=hy.eps, T0=float(rec.temperature_degC[0]),
                    source=f"identified from sma_lab.plants.rig.identification_experiment({which}, "
                           f"seed={seed}, Ts={IDENTIFICATION_TS:g}); SGPI against the "
                           + ("spring's temperature reconstructed by the thermal fit" if against == "spring"
                              else "thermocouple's readings"))
    return Identification(preset, th.rmse, hy.metrics["rmse"], output_range(preset, params.I_max ** 2), rec,
                          float(rec.meta["I"]), against, hy.provenance())


def rig_setup(params: RigParams = DEFAULT_RIG, seed: int = 0) -> Setup:
    """Rig mode: plant = sma_lab.plants.rig.Rig(params, seed); the controllers' model is identified
    from the rig's identification run (identify_rig). The EKF's R_a is the identification
    residuals' variance (T, y), each standard deviation at least 0.1, Q_a the paper's.

    Parameters
    ----------
    params : RigParams
        The rig (default the course's default bench).
    seed : int
        The rig's noise seed.

    Returns
    -------
    Setup
        The rig set-up, with the staircase scaled into the identified range.
    """
    ident = identify_rig(params, seed)
    preset = ident.preset
    noise = NoiseSpec.from_std(PAPER_Q_STD[0], PAPER_Q_STD[1], max(ident.thermal_rmse, 0.1),
                               max(ident.sgpi_rmse, 0.1), preset.n_ops)
    Ts = preset.thermal.Ts
    plant = Rig(params, seed=seed, Ts=Ts)
    return Setup("rig", lambda: Rig(params, seed=seed, Ts=Ts), preset, noise,
                 plant.limits.with_output_range(*ident.output_range), plant.sensors,
                 scaled_levels(ident.output_range), preset.source,
                 {"thermal_fit_rmse_degC": ident.thermal_rmse, "sgpi_fit_rmse_N_per_m": ident.sgpi_rmse})


# --- controllers and the comparison --------------------------------------------------------------
def tune_setup_pid(setup: Setup, scenario: Scenario | None = None) -> PIDTuning:
    """The PID tuned on the set-up's plant (sma_lab.control.tuning.tune_pid), the relay's set
    point scaled into the plant's range like a Table 5 level.

    Parameters
    ----------
    setup : Setup
        The set-up.
    scenario : Scenario, optional
        The fine-tune's staircase (default the set-up's).

    Returns
    -------
    PIDTuning
        The tuning.
    """
    scenario = setup.scenario() if scenario is None else scenario
    y_set = scaled_levels((setup.limits.y_min, setup.limits.y_max), (RELAY_Y_SET,))[0]
    return tune_pid(setup.plant_factory, scenario, y_set=y_set)


# The EKF-MPC's defaults (notebook 06 shows how they were chosen, on an exploration staircase that
# is not Table 5's): normalised weights (Q on ((y - y_ref)/y_span)^2, R on (du/u_span)^2, so they
# carry across rigs), Np = 15 (1.5 s, about the dominant thermal time constant), Nc = 3, an output
# disturbance state (offset-free) with process noise MPC_Q_D [N/m per step].
MPC_SETTINGS = MPCSettings(Np=15, Nc=3, Q=1.0, R=0.05, weights="normalised", Q_terminal=3.0,
                           du_max_frac=1.0)
MPC_DISTURBANCE = "output"
MPC_Q_D = 0.2
MPC_Q_W_SCALE_RIG = 0.1  # the operators' process noise on a rig, a factor on the paper's Q_c std


def mpc_defaults(setup: Setup, settings: MPCSettings | None = None, **changes) -> dict:
    """The keyword arguments of the pipeline's EKF-MPC for a set-up (sma_lab.control.ekf_mpc.EKFMPC).

    The thermocouple lag state comes from the set-up's sensors; the operators are driven by T(k)
    in paper mode (the plant is the paper's eq. 20) and by the spring's T(k+1) on a rig (its SGPI
    is fitted to y[k] against the spring's reconstructed temperature T[k]: spring_temperature).

    Parameters
    ----------
    setup : Setup
        The set-up.
    settings : MPCSettings, optional
        The MPC's settings (default MPC_SETTINGS).
    **changes
        Overrides of the other arguments (disturbance, q_d, drive, sensors, q_w_scale, solver, P0).

    Returns
    -------
    dict
        {"settings", "disturbance", "q_d", "sensors", "drive", "q_w_scale"} (+ the changes).
    """
    paper_mode = setup.mode == "paper"
    out = {"settings": MPC_SETTINGS if settings is None else settings, "disturbance": MPC_DISTURBANCE,
           "q_d": MPC_Q_D, "sensors": setup.sensors, "drive": "current" if paper_mode else "next",
           "q_w_scale": 1.0 if paper_mode else MPC_Q_W_SCALE_RIG}
    unknown = set(changes) - set(out) - {"solver", "P0"}
    if unknown:
        raise ValueError(f"mpc_defaults: unknown argument(s) {sorted(unknown)}")
    out.update(changes)
    return out


def make_ekf_mpc(setup: Setup, settings: MPCSettings | None = None, eps: float | None = None,
                 **changes) -> EKFMPC:
    """The pipeline's EKF-MPC for a set-up (mpc_defaults; ``solver='rti'`` for the RTI one).

    Parameters
    ----------
    setup : Setup
        The set-up.
    settings : MPCSettings, optional
        The MPC's settings (default MPC_SETTINGS).
    eps : float, optional
        The SGPI smoothing of the controller's model, filter and plan [operator units] (default:
        the set-up's model's; a stored tuning may choose another, sma_lab.tuning_protocol.structures_for).
    **changes
        Overrides (disturbance, q_d, drive, sensors, q_w_scale, solver, P0).

    Returns
    -------
    EKFMPC
        The controller.
    """
    from dataclasses import replace

    from ._checks import check_eps

    kw = mpc_defaults(setup, settings, **changes)
    preset = setup.preset if eps is None else replace(setup.preset, eps=check_eps(eps))
    return EKFMPC(StateSpaceModel(preset), mpc_noise(setup, kw["disturbance"]), kw.pop("settings"),
                  setup.limits, **kw)


def mpc_noise(setup: Setup, disturbance: str = MPC_DISTURBANCE) -> NoiseSpec:
    """The EKF-MPC's noise for a set-up: the set-up's (Q_a, R_a), except on a rig with a disturbance
    state, where R_a is the sensors' datasheet noise (SensorSpec, floored at 0.05).

    A rig's R_a (rig_setup) is the identification's residual variance: the *model's* error taken
    as sensor noise. With a disturbance state the model's error has its own place, and a filter
    told that a 0.1 N/m sensor is a 3 N/m one trusts the model over the measurement: on the thick
    wire (with an SGPI fitted against the thermocouple, whose heating branch sat ~9 degC early) the
    estimate then stayed 10 N/m above the measured stiffness for seconds while the MPC held the
    wrong input.

    Parameters
    ----------
    setup : Setup
        The set-up.
    disturbance : str
        The EKF-MPC's disturbance model.

    Returns
    -------
    NoiseSpec
        Q_a (the set-up's) and R_a.
    """
    if setup.mode == "paper" or disturbance == "none":
        return setup.noise
    sd = setup.sensors
    return NoiseSpec(setup.noise.Q, np.diag([max(sd.T_std, 0.05) ** 2, max(sd.y_std, 0.05) ** 2]))


def make_controllers(setup: Setup, scenario: Scenario, mpc_settings: MPCSettings | None = None,
                     pid_tuning: PIDTuning | None = None, rti: bool = False,
                     mpc_options: dict | None = None, compiled: bool = False) -> dict:
    """The three controllers of Table 5 (plus EKF-RTI-MPC with rti=True) for a set-up.

    Parameters
    ----------
    setup : Setup
        The set-up (model, noise, limits, sensors).
    scenario : Scenario
        The staircase (the PID is tuned on it unless pid_tuning is given).
    mpc_settings : MPCSettings, optional
        The MPC's settings (default MPC_SETTINGS; bounds left at None come from the set-up's
        limits).
    pid_tuning : PIDTuning, optional
        A tuning to use instead of tuning the PID here.
    rti : bool
        Add the real-time-iteration MPC.
    mpc_options : dict, optional
        Overrides of the EKF-MPC's other defaults (mpc_defaults: disturbance, q_d, drive, sensors).
    compiled : bool
        The MPCs' functions as compiled machine code (MPCSettings.compiled).

    Returns
    -------
    dict
        {name: controller}.
    """
    tuning = tune_setup_pid(setup, scenario) if pid_tuning is None else pid_tuning
    opts = dict(mpc_options or {})
    if compiled:
        mpc_settings = (MPC_SETTINGS if mpc_settings is None else mpc_settings).with_(compiled=True)
    ctrls = {
        "EKF-MPC": make_ekf_mpc(setup, mpc_settings, **opts),
        "PID": StiffnessPID(tuning.gains, scenario.Ts, setup.limits),
        "Feedforward": FeedforwardController(setup.preset, setup.limits, setup.sensors),
    }
    if rti:
        ctrls["EKF-RTI-MPC"] = make_ekf_mpc(setup, mpc_settings, **{**opts, "solver": "rti"})
    return ctrls


def reseeded(setup: Setup, seed: int):
    """A factory of the set-up's plant with another noise seed (the model and the identification stay).

    Parameters
    ----------
    setup : Setup
        The set-up.
    seed : int
        The plant's noise seed (>= 0).

    Returns
    -------
    callable
        factory() -> a fresh plant with that seed.
    """
    import math

    from ._checks import check_seed

    seed = check_seed(seed)
    proto = setup.plant_factory()
    if isinstance(proto, PaperPlant):
        return lambda: PaperPlant(proto.model, proto.noise, seed, I_max=math.sqrt(proto.limits.u_max),
                                  x0=proto.x0)
    if isinstance(proto, Rig):
        return lambda: Rig(proto.params, seed=seed, Ts=proto.Ts)
    raise ValueError(f"cannot reseed a {type(proto).__name__}")


def stored_tuning(setup: Setup):
    """The stored tuning of the set-up's plant (sma_lab.tuning_protocol.stored_for), or None.

    Parameters
    ----------
    setup : Setup
        The set-up.

    Returns
    -------
    dict or None
        The tuning document (its "path" says where it came from).
    """
    from .tuning_protocol import stored_for

    return stored_for(setup)


def tuned_controllers(setup: Setup, doc: dict, mpc_settings: MPCSettings | None = None,
                      rti: bool = False, compiled: bool = False) -> tuple:
    """The controllers with a stored tuning's chosen points (sma_lab.tuning_protocol).

    Parameters
    ----------
    setup : Setup
        The set-up.
    doc : dict
        The tuning document.
    mpc_settings : MPCSettings, optional
        MPC settings that override the stored ones.
    rti : bool
        Add the real-time-iteration MPC (with the EKF-MPC's stored knobs).
    compiled : bool
        The MPCs' functions as compiled machine code (MPCSettings.compiled).

    Returns
    -------
    tuple
        ({name: controller}, PIDTuning of the stored PI).
    """
    from . import sweep
    from .control.pid import PIDGains
    from .control.tuning import PIDTuning, ziegler_nichols
    from .tuning_protocol import feedforward_options

    ch = {c: r["chosen"] for c, r in doc["controllers"].items()}
    start = doc["pi_start"]
    zn = ziegler_nichols(start["Ku"], start["Pu"], "pi")
    g = PIDGains(ch["PID"]["Kp"], ch["PID"]["Ti"]) if "PID" in ch else zn
    tuning = PIDTuning(start["Ku"], start["Pu"], zn, g, g.Kp / zn.Kp, g.Ti / zn.Ti, 0.0, ())
    stored_mpc = mpc_settings is None and "EKF-MPC" in ch
    # the MPCs built here are replaced by the stored ones below: not compiled for nothing
    ctrls = make_controllers(setup, setup.scenario(), mpc_settings, tuning, rti,
                             compiled=compiled and not stored_mpc)
    if stored_mpc:
        for name in [n for n in ("EKF-MPC", "EKF-RTI-MPC") if n in ctrls]:
            p = sweep._resolve(sweep.KINDS["closed_loop"], {"plant": setup.mode, "controller": name,
                                                            **ch["EKF-MPC"]}, "stored tuning", set())
            ctrls[name] = sweep.make_controller(p, setup, compiled=compiled)
    if "Feedforward" in ch:
        ctrls["Feedforward"] = FeedforwardController(setup.preset, setup.limits, setup.sensors,
                                                     **feedforward_options(ch["Feedforward"], setup.sensors))
    return ctrls, tuning


def _aggregate(per_seed: list, level: float = 0.95) -> dict:
    """steps_summary of several seeds -> their mean per step and average, with the RMSE's t interval
    and the worst seed's limit cycle per step and overall (limit_cycle_pp_max [N/m])."""
    from .sweep import _t_interval

    first = per_seed[0]
    steps = []
    for j, s0 in enumerate(first["steps"]):
        row = {k: s0[k] for k in ("from", "to")}
        row["settled"] = all(bool(m["steps"][j]["settled"]) for m in per_seed)
        for k in metrics.STEP_KEYS:
            if k in s0:
                row[k] = float(np.mean([m["steps"][j][k] for m in per_seed]))
        steps.append(row)
    avg = {k: float(np.mean([m["average"][k] for m in per_seed])) for k in first["average"]}
    if "limit_cycle_pp" in first["steps"][0]:
        # the worst seed per level beside the mean: "no level of any seed above 1 N/m" is a claim
        # about the worst seed-level, which a mean over seeds hides
        for j, row in enumerate(steps):
            row["limit_cycle_pp_max"] = float(max(m["steps"][j]["limit_cycle_pp"] for m in per_seed))
        avg["limit_cycle_pp_max"] = max(row["limit_cycle_pp_max"] for row in steps)
    rm = np.array([m["average"]["rmse"] for m in per_seed])
    _, lo, hi = _t_interval(rm, level)
    ci = [float(lo), float(hi)] if len(per_seed) > 1 else None
    return {"steps": steps, "average": avg, "rmse_ci95": ci, "seeds": len(per_seed),
            "rmse_seeds": [float(v) for v in rm]}


def _with_default_rig(doc, setup: Setup) -> tuple:
    """(doc, note): a rig's tuning with every controller it leaves out (all of them when doc is
    None, a `tune --only` document's others) taken from the default rig's, carried over
    (tuning_protocol.carried_over: the MPC's weights are normalised), and what the tuning source
    adds to say so ("" when nothing is). So no controller of a rig of one's own is tuned on the
    staircase it is scored on, nor left at defaults tuned for no rig."""
    from .tuning_protocol import CONTROLLERS as TUNED
    from .tuning_protocol import carried_over, load_stored

    missing = [c for c in TUNED if doc is None or c not in doc["controllers"]]
    base = load_stored("rig") if missing else None
    if base is None:
        return doc, ""
    moved = carried_over(base, setup)
    if doc is None:
        return moved, ""  # its path says it is carried over
    filled = {c: moved["controllers"][c] for c in missing if c in moved["controllers"]}
    return ({**doc, "controllers": {**filled, **doc["controllers"]}},
            f"; {', '.join(filled)} carried over from {base['path']}")


def compare(setup: Setup, scenario: Scenario | None = None, band: float = DEFAULT_BAND,
            mpc_settings: MPCSettings | None = None, pid_tuning: PIDTuning | None = None,
            rti: bool = False, seeds=None, tuning="stored", oracle=None, oracle_seeds: int = 0,
            compiled: bool = False) -> dict:
    """Run every controller on fresh plants of the set-up, over one or several noise seeds.

    Parameters
    ----------
    setup : Setup
        The set-up.
    scenario : Scenario, optional
        The staircase (default the set-up's, 40 s per level).
    band : float
        Settling band of the step metrics (fraction of the step).
    mpc_settings : MPCSettings, optional
        The MPC's settings (override a stored tuning's).
    pid_tuning : PIDTuning, optional
        A PID tuning to use (default: the stored tuning's, else the relay-based one on this plant).
        Given, it replaces the stored tuning as a whole: the MPC and the feedforward then run
        with the pipeline's default settings (mpc_settings still applies).
    rti : bool
        Add the real-time-iteration MPC.
    seeds : sequence of int, optional
        The plant's noise seeds (default: the set-up's own plant only).
    tuning : "stored", dict or None
        "stored": the stored tuning of this plant when there is one (sma_lab.tuning_protocol), on
        a rig without one the default rig's carried over (tuning_protocol.carried_over); a tuning
        document; or None: the relay-based tuning fine-tuned on this scenario (and default
        MPC/feedforward settings).
    oracle : sma_lab.control.oracle.OracleSettings, optional
        Run the Oracle (with these settings) on the first ``oracle_seeds`` seeds.
    oracle_seeds : int
        Seeds the Oracle runs on (>= 1 and at most the number of seeds when oracle is given).
    compiled : bool
        The MPCs' functions as compiled machine code (MPCSettings.compiled): the same inputs, less
        time per solve; a problem not yet in the cache is compiled first (~30-60 s each).

    Returns
    -------
    dict
        {"records": {name: LoopRecord} of the first seed, "metrics": {name: steps_summary, the mean
        over seeds, with rmse_ci95 [N/m], seeds, rmse_seeds and per step and in the average
        limit_cycle_pp_max, the worst seed's [N/m]}, "pid_tuning", "tuning_source",
        "seeds", "records_by_seed", "mpc_settings" (the EKF-MPC's settings as it ran, bounds
        resolved), "mpc_model_eps" (the SGPI smoothing of its model); with the Oracle also
        metrics["Oracle"], "oracle" (its settings, seeds, evaluations, wall time) and "oracle_gap"
        {name: controller minus Oracle average RMSE [N/m] over the Oracle's seeds, with its t
        interval}}.
    """
    import time

    from ._checks import check_int

    scenario = setup.scenario() if scenario is None else scenario
    doc = stored_tuning(setup) if isinstance(tuning, str) and tuning == "stored" else tuning
    note = ""
    if setup.mode == "rig" and pid_tuning is None and (isinstance(tuning, str) or doc is not None):
        doc, note = _with_default_rig(doc, setup)
    if doc is not None and pid_tuning is None:
        ctrls, tun = tuned_controllers(setup, doc, mpc_settings, rti, compiled)
        made = f"made by {doc['command']}" if "carried_over_from" in doc else doc.get("command", "?")
        source = f"{doc.get('path', 'a tuning document')} ({made}){note}"  # carried over: not advice
    else:
        tun = tune_setup_pid(setup, scenario) if pid_tuning is None else pid_tuning
        ctrls = make_controllers(setup, scenario, mpc_settings, tun, rti, compiled=compiled)
        source = ("the PID tuning given" if pid_tuning is not None
                  else "relay + ZN + grid fine-tune on the scored staircase "
                       "(sma_lab.control.tuning.tune_pid); MPC and feedforward at their defaults")
    factories = [setup.plant_factory] if seeds is None else [reseeded(setup, s) for s in seeds]
    by_seed = []
    for fac in factories:
        by_seed.append({name: run(c, fac(), scenario) for name, c in ctrls.items()})
    per_seed_metrics = [{n: r.metrics(band) for n, r in recs.items()} for recs in by_seed]
    out = {"records": by_seed[0], "records_by_seed": by_seed, "pid_tuning": tun, "tuning_source": source,
           "seeds": [None] if seeds is None else [int(s) for s in seeds],
           "metrics": {n: _aggregate([m[n] for m in per_seed_metrics]) for n in ctrls}}
    if "EKF-MPC" in ctrls:  # what the EKF-MPC ran with (defaults, the stored tuning's knobs, bounds)
        out["mpc_settings"] = dict(ctrls["EKF-MPC"].settings.__dict__)
        # and its model's smoothing, which a tuning may choose (tuning_protocol.structures_for)
        out["mpc_model_eps"] = float(ctrls["EKF-MPC"].base_model.eps)
    if oracle is not None:
        from .control.oracle import oracle_run
        from .sweep import _t_interval

        k = check_int("oracle_seeds", oracle_seeds, lo=1, hi=len(factories))
        t0 = time.perf_counter()
        runs = [oracle_run(factories[i], {n: by_seed[i][n] for n in CONTROLLERS if n in by_seed[i]},
                           oracle, band) for i in range(k)]
        for r in runs:
            for s in r["steps"]:
                s.pop("u")
        out["metrics"]["Oracle"] = _aggregate(runs)
        out["oracle"] = {"seeds": k, "evaluations": int(sum(r["evaluations"] for r in runs)),
                         "wall_s": round(time.perf_counter() - t0, 2), "settings": dict(oracle.__dict__),
                         "start_from": [[s["start_from"] for s in r["steps"]] for r in runs]}
        o = np.array([r["average"]["rmse"] for r in runs])
        gap = {}
        for n in CONTROLLERS:
            if n not in ctrls:
                continue
            d = np.array([per_seed_metrics[i][n]["average"]["rmse"] for i in range(k)]) - o
            m, lo, hi = _t_interval(d, 0.95)
            gap[n] = {"rmse_minus_oracle": float(m), "ci95": [float(lo), float(hi)] if k > 1 else None,
                      "ratio": float(np.mean([per_seed_metrics[i][n]["average"]["rmse"] for i in range(k)])
                                     / o.mean())}
        out["oracle_gap"] = gap
    return out


# --- the JSON of `sma-lab compare` and of results.json's control section -------------------------
STEP_KEYS = ("from", "to", "settled") + metrics.STEP_KEYS
SEED_KEYS = ("limit_cycle_pp_max",)  # over several seeds: the largest of the seeds' values


def control_table(metrics: dict) -> dict:
    """{controller: {"steps": [...], "average": {...}}} with plain JSON numbers (the control
    schema of results.json and `sma-lab compare`).

    Parameters
    ----------
    metrics : dict
        {name: steps_summary} as compare() returns.

    Returns
    -------
    dict
        The table for the controllers of CONTROLLERS and the Oracle (with rmse_ci95 [N/m], seeds
        and rmse_seeds where compare() gives them).
    """
    out = {}
    for name, m in metrics.items():
        if name not in TABLE_ROWS:
            continue
        out[name] = {"steps": [{k: (bool(s[k]) if k == "settled" else float(s[k]))
                                for k in STEP_KEYS + SEED_KEYS if k in s} for s in m["steps"]],
                     "average": {k: float(v) for k, v in m["average"].items()}}
        for k in ("rmse_ci95", "seeds", "rmse_seeds"):
            if k in m:
                out[name][k] = m[k]
    return out


def oracle_budget(quick: bool) -> tuple:
    """The Oracle's search and number of seeds for a full or a quick run (stated in the JSON).

    Full: 16 pieces asked for (15 on a 40 s level: control.oracle.piece_edges), 20 pattern-search
    iterations from every controller's start state, on the first ORACLE_SEEDS seeds; quick: 6
    iterations from the best controller's start state, one seed.

    Parameters
    ----------
    quick : bool
        The quick budget.

    Returns
    -------
    tuple
        (sma_lab.control.oracle.OracleSettings, seeds).
    """
    from .control.oracle import OracleSettings

    if quick:
        return OracleSettings(iters=6, all_starts=False), 1
    return OracleSettings(), ORACLE_SEEDS


ORACLE_SEEDS = 10  # the Oracle's seeds in a full run: every seed reproduce scores (~10 s per seed and plant)


def oracle_rows(res: dict) -> dict:
    """The Oracle's run record and every controller's distance to it, JSON-ready (from compare()).

    Parameters
    ----------
    res : dict
        compare()'s result with the Oracle.

    Returns
    -------
    dict
        {"seeds", "evaluations", "wall_s", "settings", "start_from", "distance": {name:
        {"rmse_minus_oracle" [N/m], "ci95", "ratio"}}}.
    """
    if "oracle" not in res:
        return {}
    return {**res["oracle"], "distance": res["oracle_gap"]}


def compare_summary(params: RigParams = DEFAULT_RIG, seed: int = 0, quick: bool = False, seeds: int = 1,
                    oracle: bool = True, compiled: bool = False, tuning="stored") -> dict:
    """The whole pipeline on a rig, as `sma-lab compare` writes it.

    Parameters
    ----------
    params : RigParams
        The rig.
    seed : int
        The rig's noise seed (and the identification's); the seeds scored are seed, seed + 1, ...
    quick : bool
        10 s per level instead of 40 s (and the Oracle's quick budget).
    seeds : int
        Noise seeds the controllers are scored on (>= 1).
    oracle : bool
        Run the Oracle (oracle_budget) and report every controller's distance to it.
    compiled : bool
        The EKF-MPC's functions as compiled machine code (MPCSettings.compiled; compare).
    tuning : "stored", dict or None
        As compare's: the package's stored tuning of this rig when there is one, else the default
        rig's carried over (sma_lab.tuning_protocol.carried_over); a tuning document
        (sma_lab.tuning_protocol.load_tuning_file); or None (the relay-based fallback).

    Returns
    -------
    dict
        {"levels", "controllers" (the control schema, the Oracle included), "mpc_failures" (the
        EKF-MPC's failed solves over all seeds), "mpc_solve_ms", "identification", "scenario",
        "pid", "seeds", "tuning", "mpc_settings" (the EKF-MPC's settings as it ran: the stored
        tuning's R and tail), "mpc_model_eps" (its model's SGPI smoothing), "oracle"}.
    """
    from ._checks import check_int

    seeds = check_int("seeds", seeds, lo=1)
    setup = rig_setup(params, seed)
    scenario = setup.scenario(10.0 if quick else 40.0)
    o_settings, o_seeds = oracle_budget(quick)
    res = compare(setup, scenario, seeds=[seed + i for i in range(seeds)],
                  oracle=o_settings if oracle else None, oracle_seeds=min(o_seeds, seeds), compiled=compiled,
                  tuning=tuning)
    tun = res["pid_tuning"]
    ident = identify_rig(params, seed)
    mpc_runs = [recs["EKF-MPC"] for recs in res["records_by_seed"]]
    ms = np.concatenate([np.asarray(r.info["solve_time_s"]) * 1e3 for r in mpc_runs])
    failures = sum(int(np.sum(~np.asarray(r.info["success"], dtype=bool))) for r in mpc_runs)
    return {"levels": list(scenario.levels), "controllers": control_table(res["metrics"]),
            "mpc_failures": failures,
            "mpc_solve_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                             "max": float(ms.max())},
            "identification": {**ident.to_dict(), "thermal_source": params.thermal_source},
            "scenario": {"step_s": scenario.step_s, "Ts": scenario.Ts, "seed": seed, "quick": bool(quick)},
            "pid": {"Ku": tun.Ku, "Pu_s": tun.Pu, "Kp": tun.gains.Kp, "Ti_s": tun.gains.Ti},
            "seeds": seeds, "tuning": res["tuning_source"], "mpc_settings": res["mpc_settings"],
            "mpc_model_eps": res["mpc_model_eps"], "oracle": oracle_rows(res)}
