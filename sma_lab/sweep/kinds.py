"""The point kinds: closed_loop (a controller on a plant through the Table 5 staircase), ekf (the
paper's EKF experiment), fit (a rig's identification fitted) and null (no work), each with its
knobs and stages.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from .._checks import check_number
from .points import seed_int
from .registry import _UNSET, KINDS, Knob, PointKind, Stage, _choice, _eps, _int, _num, _opt, _seed, add_knob

# --- closed loop: the pipeline's plants and controllers --------------------------------------------
MPC_CONTROLLERS = ("EKF-MPC", "EKF-RTI-MPC")
# the pipeline's EKF-MPC defaults (sma_lab.pipeline.MPC_SETTINGS, MPC_DISTURBANCE, MPC_Q_D; a test
# checks they agree), typed here so that building the registry imports no solver
MPC_KNOB_DEFAULTS = {"Np": 15, "Nc": 3, "Q": 1.0, "R": 0.05, "disturbance": "output", "q_d": 0.2,
                     "Q_terminal": 3.0, "tail_tau": 0.0, "hold_weight": 0.0, "target_weight": 0.0,
                     "target_rule": "range", "input_weight": 0.0, "move_l1": 0.0, "tol": 1e-6}
CONTROLLER_CHOICES = MPC_CONTROLLERS + ("PID", "Feedforward")


def _is_mpc(p):
    return p.get("controller") in MPC_CONTROLLERS


def _has_model(p):
    return p.get("controller") in MPC_CONTROLLERS + ("Feedforward",)


def _is_pid(p):
    return p.get("controller") == "PID"


def _is_rig(p):
    return p.get("plant") == "rig"


def _is_paper(p):
    return p.get("plant") == "paper"


def _rig_params(p: dict):
    """The RigParams of a point's rig.<field> knobs (the others at their defaults)."""
    from ..plants.rig import RigParams

    return RigParams(**{k[4:]: v for k, v in p.items() if k.startswith("rig.")})


# transformation temperatures are valid only together (A_s < A_f, M_f < M_s, ...): a rig that moves
# them all is checked when its RigParams is built (_rig_params), not one field against the defaults
_ORDERED_FIELDS = ("A_s", "A_f", "M_s", "M_f")


def _rig_field_knobs(kind: str) -> None:
    """One knob rig.<field> per RigParams field; the default rig's value counts as unset."""
    from ..plants.rig import DEFAULT_RIG, RigParams

    for f in fields(RigParams):
        default = getattr(DEFAULT_RIG, f.name)

        def check(name, v, f=f, default=default):
            if v is None:
                return None
            v = check_number(name, v)
            if f.name not in _ORDERED_FIELDS:  # the order of the bands is checked with the whole rig
                RigParams(**{f.name: v})  # the field's own validation, naming it
            return None if v == default else v

        add_knob(kind, Knob(f"rig.{f.name}", _UNSET, check, "plant",
                            f"RigParams.{f.name} (default {default!r}; sma_lab.plants.rig)", _is_rig))


def _setup_key(p: dict) -> dict:
    return {k: v for k, v in p.items()
            if k == "plant" or k.startswith("rig.") or k in ("ident_seed", "r_std")}


def _stage_setup(p: dict):
    """The controllers' view of the nominal plant (sma_lab.pipeline.paper_setup / rig_setup)."""
    from .. import pipeline
    from ..estimation.ekf import NoiseSpec

    if p["plant"] == "paper":
        return pipeline.paper_setup(NoiseSpec.paper(p["r_std"]), seed=0)
    return pipeline.rig_setup(_rig_params(p), seed=p["ident_seed"])


def _scenario(p: dict, setup):
    staircase = p.get("staircase", "table5")
    if staircase in ("tuning", "screen"):
        from ..tuning_protocol import SCREEN_LEVELS, TUNING_LEVELS, tuning_scenario

        return tuning_scenario(setup, p["step_s"], TUNING_LEVELS if staircase == "tuning" else SCREEN_LEVELS)
    return setup.scenario(p["step_s"])


def _tuning_key(p: dict):
    if not _is_pid(p) or (p.get("Kp") is not None and p.get("Ti") is not None):
        return None
    # the relay's fine-tune runs on the point's staircase, so the staircase is part of the key
    return {**_setup_key(p), "step_s": p["step_s"], "staircase": p.get("staircase", "table5")}


def _stage_tuning(p: dict, setup):
    """The PID tuned on the nominal plant (sma_lab.pipeline.tune_setup_pid) over the point's staircase."""
    from .. import pipeline
    from .._cache import cached

    # the relay experiment and fine-tune take half a minute and depend only on the tuning key
    return cached("pid_tuning", sorted(_tuning_key(p).items()),
                  lambda: pipeline.tune_setup_pid(setup, _scenario(p, setup)))


def _plant(p: dict, setup, seed: int):
    """A fresh plant of the point: the nominal plant with its noise scaled by noise_scale, seeded."""
    from dataclasses import replace

    s = p["noise_scale"]
    if p["plant"] == "paper":
        from ..plants.paper import PaperPlant

        return PaperPlant(setup.preset, setup.noise.scaled(s * s, s * s), seed)
    from ..plants.rig import Rig

    params = _rig_params(p)
    params = replace(params, tc_noise=params.tc_noise * s, laser_noise=params.laser_noise * s)
    return Rig(params, seed=seed, Ts=setup.preset.thermal.Ts)


def make_controller(p: dict, setup, tuning=None, compiled: bool = False):
    """The controller of a closed-loop point, built from the pipeline's set-up.

    Parameters
    ----------
    p : dict
        The point's knobs (controller, and Np/Nc/Q/R/eps, Kp/Ti/kp_scale/ti_scale as they apply).
    setup : sma_lab.pipeline.Setup
        The nominal plant's set-up (model, noise, limits, sensors).
    tuning : sma_lab.control.tuning.PIDTuning, optional
        The PID's tuning (needed for a PID unless Kp and Ti are given).
    compiled : bool
        An MPC's functions as compiled machine code (MPCSettings.compiled).

    Returns
    -------
    sma_lab.control.base.Controller
        The controller.
    """
    from dataclasses import replace

    from ..control.feedforward import FeedforwardController
    from ..control.pid import PIDGains, StiffnessPID
    from ..pipeline import MPC_SETTINGS as pl_settings
    from ..pipeline import make_ekf_mpc

    name = p["controller"]
    if name in MPC_CONTROLLERS:
        settings = pl_settings.with_(Np=p["Np"], Nc=p["Nc"], Q=p["Q"], R=p["R"], Q_terminal=p["Q_terminal"],
                                     tail_tau=p["tail_tau"],
                                     hold_weight=p["hold_weight"], target_weight=p["target_weight"],
                                     target_rule=p["target_rule"],
                                     input_weight=p["input_weight"],
                                     move_l1=p["move_l1"], tol=p["tol"],
                                     weights=p.get("weights", "normalised"), compiled=compiled)
        solver = "ipopt" if name == "EKF-MPC" else "rti"
        given = {k: p[k] for k in ("disturbance", "q_d", "drive", "q_w_scale") if p.get(k) is not None}
        # the pipeline's EKF-MPC (its filter noise from pipeline.mpc_noise: on a rig with a
        # disturbance state, R_a is the sensors' noise, not the identification residuals): the
        # controller compare() scores
        return make_ekf_mpc(setup, settings, eps=p["eps"], solver=solver, **given)
    if name == "Feedforward":
        from ..tuning_protocol import feedforward_options

        return FeedforwardController(replace(setup.preset, eps=p["eps"]), setup.limits, setup.sensors,
                                     **feedforward_options(p, setup.sensors))
    base = tuning.gains if tuning is not None else None
    Kp = p["Kp"] if p.get("Kp") is not None else base.Kp
    Ti = p["Ti"] if p.get("Ti") is not None else base.Ti
    gains = PIDGains(Kp * p["kp_scale"], Ti * p["ti_scale"])
    return StiffnessPID(gains, setup.preset.thermal.Ts, setup.limits)


def _run_closed_loop(p: dict, setup, tuning, seeds: np.random.SeedSequence) -> dict:
    from ..loop import run

    scenario = _scenario(p, setup)
    ctrl = make_controller(p, setup, tuning)
    rec = run(ctrl, _plant(p, setup, seed_int(seeds)), scenario)
    m = rec.metrics()
    row = {k: float(v) for k, v in m["average"].items()}
    row["settled_frac"] = float(np.mean([bool(s["settled"]) for s in m["steps"]]))
    for j, s in enumerate(m["steps"], 1):  # per level too: the comparison's goals are per level
        row[f"input_tv_step{j}"] = float(s["input_tv"])
        row[f"limit_cycle_pp_step{j}"] = float(s["limit_cycle_pp"])
    row["u_mean"] = float(np.mean(rec.u))
    if "success" in rec.info:
        row["solver_failures"] = int(np.sum(~np.asarray(rec.info["success"], dtype=bool)))
        row["time_solve_median_ms"] = float(np.median(rec.info["solve_time_s"]) * 1e3)
    if tuning is not None:
        row["pid_Kp"], row["pid_Ti"] = float(tuning.gains.Kp), float(tuning.gains.Ti)
    return row


def _check_closed_loop(where: str, p: dict) -> None:
    if "Nc" in p and "Np" in p and p["Nc"] > p["Np"]:
        raise ValueError(f"{where}: Nc ({p['Nc']}) must be <= Np ({p['Np']}): the plan's moves lie "
                         "inside its horizon")


KINDS["closed_loop"] = PointKind(
    "closed_loop", _run_closed_loop,
    "one closed-loop run (sma_lab.loop.run) of a controller on a plant through the Table 5 staircase",
    stages=(Stage("setup", _setup_key, _stage_setup), Stage("pid_tuning", _tuning_key, _stage_tuning)),
    cost=lambda p: p["step_s"] * (p["Np"] if _is_mpc(p) else 1.0),  # an MPC solve grows with Np
    check=_check_closed_loop)
for _k in (
    Knob("seed", 0, _seed, "replicate",
         "noise realisation (with the other non-method knobs: the point's SeedSequence)"),
    Knob("plant", "paper", _choice("paper", "rig"), "plant",
         "'paper' (the paper's SGPI model with Q_c/R_c noise) or 'rig' (the virtual bench, "
         "model identified)"),
    Knob("r_std", 0.25, _num(positive=True), "plant",
         "paper mode: R_c std of both sensors [degC, N/m] (0.25 as printed, 0.5 the Table 3 reading)",
         _is_paper),
    Knob("ident_seed", 0, _seed, "plant", "rig: seed of the identification run and its PSO", _is_rig),
    Knob("noise_scale", 1.0, _num(positive=True), "plant",
         "factor on every noise std of the plant at run time (the design stays nominal) [-]"),
    Knob("step_s", 40.0, _num(positive=True), "scenario", "seconds per Table 5 level [s]"),
    Knob("controller", "EKF-MPC", _choice(*CONTROLLER_CHOICES), "method", "the controller"),
    Knob("Np", MPC_KNOB_DEFAULTS["Np"], _int(lo=2), "method", "MPC prediction horizon [samples]", _is_mpc),
    Knob("Nc", MPC_KNOB_DEFAULTS["Nc"], _int(lo=1), "method", "MPC control horizon [samples] (<= Np)",
         _is_mpc),
    Knob("Q", MPC_KNOB_DEFAULTS["Q"], _num(positive=True), "method",
         "MPC tracking weight [-] on ((y - y_ref)/y_span)^2 ([1/(N/m)^2] with weights='raw')", _is_mpc),
    Knob("R", MPC_KNOB_DEFAULTS["R"], _num(nonneg=True), "method",
         "MPC increment weight [-] on (du/u_span)^2 ([1/A^4] with weights='raw')", _is_mpc),
    Knob("Q_terminal", MPC_KNOB_DEFAULTS["Q_terminal"], _num(nonneg=True), "method",
         "MPC weight [-] on the steady output's error of the plan's held input, like Q "
         "(MPCSettings.Q_terminal)", _is_mpc),
    Knob("tail_tau", MPC_KNOB_DEFAULTS["tail_tau"], _num(nonneg=True), "method",
         "MPC cost's tail after the horizon [thermal time constants] (0: none; MPCSettings.tail_tau)",
         _is_mpc),
    Knob("hold_weight", MPC_KNOB_DEFAULTS["hold_weight"], _num(nonneg=True), "method",
         "MPC weight [-] on the held input differing from the one that keeps the temperature still "
         "(0: none; MPCSettings.hold_weight)", _is_mpc),
    Knob("target_weight", MPC_KNOB_DEFAULTS["target_weight"], _num(nonneg=True), "method",
         "MPC weight [-] on the held input differing from the steady-state target, the input whose "
         "steady stiffness is the reference (0: none; MPCSettings.target_weight)", _is_mpc),
    Knob("target_rule", MPC_KNOB_DEFAULTS["target_rule"], _choice("range", "hold"), "method",
         "which held input of those that give the reference's stiffness is the target: 'range' (by "
         "the level's place in the output range) or 'hold' (the least move; MPCSettings.target_rule)",
         _is_mpc),
    Knob("input_weight", MPC_KNOB_DEFAULTS["input_weight"], _num(nonneg=True), "method",
         "MPC weight [-] on the held input's power above u_min, ((u - u_min)/u_span)^2 "
         "(0: none; MPCSettings.input_weight)", _is_mpc),
    Knob("move_l1", MPC_KNOB_DEFAULTS["move_l1"], _num(nonneg=True), "method",
         "MPC weight [-] on the moves' absolute size, sum |du|/u_span, smoothed (0: none; "
         "MPCSettings.move_l1)", _is_mpc),
    Knob("tol", MPC_KNOB_DEFAULTS["tol"], _num(positive=True), "method",
         "MPC solver's stopping tolerance [-] (IPOPT's tol on the normalised cost; MPCSettings.tol)",
         _is_mpc),
    Knob("weights", "normalised", _choice("normalised", "raw"), "method",
         "MPC cost scaling: 'normalised' by the output and input ranges, or 'raw' (the paper's)", _is_mpc),
    Knob("disturbance", MPC_KNOB_DEFAULTS["disturbance"], _choice("both", "output", "input", "none"),
         "method", "EKF-MPC disturbance model: both (d_T and d_y), output d_y, input d_T, or none "
         "(not offset-free)", _is_mpc),
    Knob("q_d", MPC_KNOB_DEFAULTS["q_d"], _num(nonneg=True), "method",
         "process noise std of the disturbance per step [N/m (output) or degC (input)]", _is_mpc),
    Knob("drive", _UNSET, _opt(_choice("current", "next", "sensor")), "method",
         "temperature driving the model's operators: T(k), T(k+1) or the sensor's T_tc(k+1) "
         "(unset: the pipeline's, 'current' in paper mode, 'next' on a rig)", _is_mpc),
    Knob("q_w_scale", _UNSET, _opt(_num(positive=True)), "method",
         "EKF-MPC filter's operator process noise, a factor on the paper's Q_c std [-] (unset: the "
         "pipeline's, 1 in paper mode, 0.1 on a rig)", _is_mpc),
    Knob("eps", 1e-3, _eps, "method", "SGPI smoothing of the controller's model [-]", _has_model),
    Knob("Kp", _UNSET, _opt(_num()), "method", "PID gain [A^2 per N/m] (unset: tuned on the plant)", _is_pid),
    Knob("Ti", _UNSET, _opt(_num(positive=True)), "method", "PID integral time [s] (unset: tuned)", _is_pid),
    Knob("kp_scale", 1.0, _num(positive=True), "method", "factor on the PID's Kp [-]", _is_pid),
    Knob("ti_scale", 1.0, _num(positive=True), "method", "factor on the PID's Ti [-]", _is_pid),
):
    add_knob("closed_loop", _k)
_rig_field_knobs("closed_loop")


# the tuning protocol's knobs (sma_lab.tuning_protocol): the staircase and the feedforward's parameters
def _is_ff(p):
    return p.get("controller") == "Feedforward"


for _k in (
    Knob("staircase", "table5", _choice("table5", "tuning", "screen"), "scenario",
         "'table5' (the scored staircase), 'tuning' (sma_lab.tuning_protocol.TUNING_LEVELS) or "
         "'screen' (its screening round's SCREEN_LEVELS)"),
    Knob("ff_trim_kp", 1.0, _num(nonneg=True), "method", "feedforward: trim PID gain [degC per N/m]", _is_ff),
    Knob("ff_tau_m", 1.0, _num(positive=True), "method", "feedforward: MRAC reference time constant [s]",
         _is_ff),
):
    add_knob("closed_loop", _k)


# --- the EKF study (paper Section 4) -----------------------------------------------------------------
def _run_ekf(p: dict, seeds: np.random.SeedSequence) -> dict:
    from dataclasses import replace

    from ..estimation import NoiseSpec, mse_table, paper_excitation, run_ekf, simulate_truth
    from ..models.statespace import StateSpaceModel
    from ..params import PAPER

    truth_model = StateSpaceModel(PAPER)
    noise = NoiseSpec.paper(p["r_std"], truth_model.n_ops)
    rec = simulate_truth(truth_model, paper_excitation(truth_model.thermal.Ts), noise, seed=seed_int(seeds))
    model = StateSpaceModel(replace(PAPER, eps=p["eps"]))
    run = run_ekf(model, rec, noise.scaled(p["q_scale"], p["r_scale"]), x0=model.initial_state(p["T0_guess"]))
    return mse_table(truth_model, rec, run)


KINDS["ekf"] = PointKind("ekf", _run_ekf, "the paper's EKF experiment (Tables 3-4) on one noise realisation")
for _k in (
    Knob("seed", 0, _seed, "replicate", "noise realisation"),
    Knob("r_std", 0.5, _num(positive=True), "plant", "sensor noise std of the truth [degC, N/m]"),
    Knob("q_scale", 1.0, _num(positive=True), "method", "the filter's Q_a / Q_c (Table 4: 0.1, 1, 10) [-]"),
    Knob("r_scale", 1.0, _num(positive=True), "method", "the filter's R_a / R_c [-]"),
    Knob("eps", 1e-3, _eps, "method", "SGPI smoothing of the filter's model [-]"),
    Knob("T0_guess", 20.0, _num(), "method", "the filter's initial temperature guess [degC] (Figure 11)"),
):
    add_knob("ekf", _k)


# --- a fit of the rig's identification run ----------------------------------------------------------
def _run_fit(p: dict, seeds: np.random.SeedSequence) -> dict:
    from ..identify import PSOOptions, fit
    from ..plants.rig import identification_experiment

    rig_seed, pso_seed = (seed_int(s) for s in seeds.spawn(2))
    rec = identification_experiment(_rig_params(p), seed=rig_seed, Ts=p["Ts"])
    res = fit(rec.temperature_degC, rec.stiffness_N_per_m, p["model"], eps=p["eps"], seed=pso_seed,
              options=PSOOptions(n_particles=p["n_particles"], iters=p["iters"]))
    return {k: float(v) for k, v in res.metrics.items()}


KINDS["fit"] = PointKind("fit", _run_fit,
                         "a GPI/SGPI fit (sma_lab.identify.fit) of a rig's identification run")
for _k in (
    Knob("seed", 0, _seed, "replicate", "noise realisation of the run and the swarm's seed"),
    Knob("plant", "rig", _choice("rig"), "plant", "the bench that is identified"),
    Knob("Ts", 0.1, _num(positive=True), "scenario", "sampling period of the identification run [s]"),
    Knob("model", "sgpi", _choice("sgpi", "gpi"), "method", "the model fitted"),
    Knob("eps", 1e-3, _eps, "method", "SGPI smoothing [-]"),
    Knob("n_particles", 40, _int(lo=2), "method", "swarm size"),
    Knob("iters", 150, _int(lo=1), "method", "swarm iterations"),
):
    add_knob("fit", _k)
_rig_field_knobs("fit")


# --- a point that does no work: the sweep's own cost per task (sma_lab.bench.bench_sweep) ---------------
def _run_null(p: dict, seeds: np.random.SeedSequence) -> dict:
    return {"value": float(np.random.default_rng(seeds).random())}


KINDS["null"] = PointKind("null", _run_null, "no work: one random number (times the sweep's own overhead)")
add_knob("null", Knob("seed", 0, _seed, "replicate", "the point's index"))


