"""Grids of runs on dask.distributed: Monte Carlo sweeps over the kit's knobs, laptop to cluster.

A **grid** (a JSON object, ``example_grid()``) names a point kind and the knobs it varies:

    {"kind": "closed_loop",
     "fixed": {"step_s": 10.0, "plant": "paper"},
     "vary": {"controller": ["EKF-MPC", "PID"], "Np": [8, 15]},
     "seeds": 3}

Every combination of the ``vary`` lists (a Cartesian product) times every seed is one **point**;
``"sample": {"n": N, "seed": S, "space": {knob: {"uniform" | "log_uniform": [lo, hi]} |
{"choice": [...]} | {"int": [lo, hi]}}}`` adds N random draws on top, and ``"parts": [grid, ...]``
unites several sub-grids that inherit the top level's kind, fixed, seeds (duplicates are run once).

**Kinds and knobs** live in one registry (``KINDS``): a point kind is a function from a point's
knobs to a row of metrics, and every knob has a default, a validator, a role and a rule for which
points it applies to. Knobs that do not apply to a point (the MPC's horizon for a PID, a rig's
wire for the paper's plant) are dropped from it, so a grid that varies Np with controller in
[EKF-MPC, PID] runs the PID once per seed, not once per Np. Adding a knob is one ``add_knob`` call
and one line where the point runner reads it. The kinds:

- ``closed_loop``: one run of sma_lab.loop.run on a plant of sma_lab.pipeline (paper mode, or any
  RigParams: knobs ``rig.<field>``) with one controller; the row holds the Table 5 averages of
  LoopRecord.metrics();
- ``ekf``: the paper's EKF experiment (Section 4: simulate_truth, run_ekf, mse_table);
- ``fit``: an identification run of a rig fitted by sma_lab.identify.fit;
- ``null``: no work (the sweep's own cost per task, for the benchmark).

**Reproducible regardless of workers.** A point's random numbers come from a
numpy.random.SeedSequence whose entropy is a SHA-256 hash of the point's content: the knobs
that define the experiment (plant, noise, scenario, seed), not the method knobs (controller
and its settings, filter tuning, fit options). So the same point gives the same row on any
worker, in any order, and every controller of a grid meets the same noise realisation for the
same seed (common random numbers: the differences between controllers are paired). Every
column of a row but the ``time_*`` ones is a pure function of the point.

**Nothing lost.** Each finished point is written at once as ``DIR/points/<id>.json`` (atomic
rename); a rerun with the same grid and DIR computes only the points missing there; a point
that raises is recorded with its error (status "error") and the sweep goes on; a worker that
dies takes no result with it (Dask reschedules its tasks on the others). At the end (and on an
interruption) the rows are consolidated, in grid order, into ``DIR/results.csv`` (and
``results.parquet`` when pyarrow is installed), with ``DIR/grid.json`` and ``DIR/sweep.json``
(counts, and per call of run_sweep: what it computed and reused, where, the dashboard link and
the versions that made those rows) beside them.

**Where it runs.** ``run_sweep(grid, out)`` starts a dask.distributed LocalCluster (one
single-threaded worker process per core, BLAS/OpenMP threads pinned to 1 so workers do not fight),
or connects to an existing scheduler (``scheduler="tcp://host:8786"``: dask-jobqueue, Kubernetes),
or takes a ``client``; ``serial=True`` runs in this process without Dask. Work shared by many
points (a rig's identification, a PID's tuning) is a task of its own that those points depend
on, computed once per grid, not once per point or worker.

Analysis: ``summarize`` (mean and t confidence interval per group), ``paired_difference`` (one
controller minus another over common random numbers, with its interval), and ``tuning_table``
(a controller's parameter grid on a given plant, scenario and seeds, ranked: what `sma-lab tune`
runs).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import platform
import time
from dataclasses import dataclass, field, fields
from functools import lru_cache
from pathlib import Path

import numpy as np

from ._checks import check_bool, check_choice, check_eps, check_int, check_number, check_seed
from .io import atomic_write_text

# BLAS / OpenMP thread pools of one worker: one thread each, so n workers use n cores
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
ROLES = ("replicate", "plant", "scenario", "method")  # all but "method" key the random numbers
TABLE_NAME = "results"
_UNSET = None


# --- the registry: knobs and point kinds ---------------------------------------------------------
@dataclass(frozen=True)
class Knob:
    """One parameter a grid can set.

    Parameters
    ----------
    name : str
        The key in a grid and the column in the table.
    default : object
        The value when a grid does not set it (None: unset, the knob is then dropped).
    check : callable
        check(name, value) -> the validated, normalised value (ValueError naming ``name``).
    role : str
        'replicate' (the seed), 'plant', 'scenario' or 'method'. Knobs of every role but
        'method' key the point's random numbers (module docstring).
    doc : str
        One line for `sma-lab sweep --example` and the docs (with the unit).
    when : callable, optional
        when(point) -> bool: whether the knob applies to a point (a dict of the knobs set so
        far); None: always.
    """

    name: str
    default: object
    check: object
    role: str
    doc: str
    when: object = None

    def applies(self, point: dict) -> bool:
        """Whether this knob applies to a point (its ``when`` rule)."""
        return self.when is None or bool(self.when(point))


@dataclass
class Stage:
    """Work shared by many points of a kind (e.g. a rig's identification), computed once per key.

    key(point) -> dict or None (None: this point does not need the stage); run(point, *earlier)
    -> a picklable object, given the outputs of the kind's earlier stages for the same point.
    """

    name: str
    key: object
    run: object


@dataclass
class PointKind:
    """A kind of point: its knobs (in column order), shared stages and the point runner.

    run(point, *stage_outputs, seeds) -> dict of metrics, where seeds is the point's
    numpy.random.SeedSequence. cost(point) -> a rough relative run time (any unit, same kind
    only), or None: on Dask the costly points start first, so that a short point, not a long one,
    is what the last busy worker runs while the others wait (longest-first list scheduling,
    _run_on_dask).
    """

    name: str
    run: object
    doc: str
    knobs: dict = field(default_factory=dict)
    stages: tuple = ()
    cost: object = None


KINDS: dict[str, PointKind] = {}


def add_knob(kind: str, knob: Knob) -> Knob:
    """Register a knob for a point kind (appended to its columns).

    Parameters
    ----------
    kind : str
        A registered point kind.
    knob : Knob
        The knob (its name must be new for that kind).

    Returns
    -------
    Knob
        The knob.
    """
    k = KINDS[check_choice("kind", kind, tuple(KINDS))]
    if knob.name in k.knobs:
        raise ValueError(f"kind {kind!r} already has a knob {knob.name!r}")
    check_choice(f"knob {knob.name!r}: role", knob.role, ROLES)
    k.knobs[knob.name] = knob
    return knob


def _int(lo=None, hi=None):
    return lambda name, v: check_int(name, v, lo=lo, hi=hi)


def _num(**kw):
    return lambda name, v: check_number(name, v, **kw)


def _opt(check):
    """A check that also lets None through (a knob left unset)."""
    return lambda name, v: None if v is None else check(name, v)


def _choice(*choices):
    return lambda name, v: check_choice(name, v, choices)


def _seed(name, v):
    return check_seed(v, name)


def _eps(name, v):
    return check_eps(v, name)


def _bool(name, v):
    return check_bool(name, v)


# --- closed loop: the pipeline's plants and controllers --------------------------------------------
MPC_CONTROLLERS = ("EKF-MPC", "EKF-RTI-MPC")
# the pipeline's EKF-MPC defaults (sma_lab.pipeline.MPC_SETTINGS, MPC_DISTURBANCE, MPC_Q_D; a test
# checks they agree), typed here so that building the registry imports no solver
MPC_KNOB_DEFAULTS = {"Np": 15, "Nc": 3, "Q": 1.0, "R": 0.05, "disturbance": "output", "q_d": 0.2}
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
    from .plants.rig import RigParams

    return RigParams(**{k[4:]: v for k, v in p.items() if k.startswith("rig.")})


# transformation temperatures are valid only together (A_s < A_f, M_f < M_s, ...): a rig that moves
# them all is checked when its RigParams is built (_rig_params), not one field against the defaults
_ORDERED_FIELDS = ("A_s", "A_f", "M_s", "M_f")


def _rig_field_knobs(kind: str) -> None:
    """One knob rig.<field> per RigParams field; the default rig's value counts as unset."""
    from .plants.rig import DEFAULT_RIG, RigParams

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
    from . import pipeline
    from .estimation.ekf import NoiseSpec

    if p["plant"] == "paper":
        return pipeline.paper_setup(NoiseSpec.paper(p["r_std"]), seed=0)
    return pipeline.rig_setup(_rig_params(p), seed=p["ident_seed"])


def _scenario(p: dict, setup):
    if p.get("staircase", "table5") == "tuning":
        from .tuning_protocol import tuning_scenario

        return tuning_scenario(setup, p["step_s"])
    return setup.scenario(p["step_s"])


def _tuning_key(p: dict):
    if not _is_pid(p) or (p.get("Kp") is not None and p.get("Ti") is not None):
        return None
    # the relay's fine-tune runs on the point's staircase, so the staircase is part of the key
    return {**_setup_key(p), "step_s": p["step_s"], "staircase": p.get("staircase", "table5")}


def _stage_tuning(p: dict, setup):
    """The PID tuned on the nominal plant (sma_lab.pipeline.tune_setup_pid) over the point's staircase."""
    from . import pipeline
    from ._cache import cached

    # the relay experiment and fine-tune take half a minute and depend only on the tuning key
    return cached("pid_tuning", sorted(_tuning_key(p).items()),
                  lambda: pipeline.tune_setup_pid(setup, _scenario(p, setup)))


def _plant(p: dict, setup, seed: int):
    """A fresh plant of the point: the nominal plant with its noise scaled by noise_scale, seeded."""
    from dataclasses import replace

    s = p["noise_scale"]
    if p["plant"] == "paper":
        from .plants.paper import PaperPlant

        return PaperPlant(setup.preset, setup.noise.scaled(s * s, s * s), seed)
    from .plants.rig import Rig

    params = _rig_params(p)
    params = replace(params, tc_noise=params.tc_noise * s, laser_noise=params.laser_noise * s)
    return Rig(params, seed=seed, Ts=setup.preset.thermal.Ts)


def make_controller(p: dict, setup, tuning=None):
    """The controller of a closed-loop point, built from the pipeline's set-up.

    Parameters
    ----------
    p : dict
        The point's knobs (controller, and Np/Nc/Q/R/eps, Kp/Ti/kp_scale/ti_scale as they apply).
    setup : sma_lab.pipeline.Setup
        The nominal plant's set-up (model, noise, limits, sensors).
    tuning : sma_lab.control.tuning.PIDTuning, optional
        The PID's tuning (needed for a PID unless Kp and Ti are given).

    Returns
    -------
    sma_lab.control.base.Controller
        The controller.
    """
    from dataclasses import replace

    from .control.ekf_mpc import EKFMPC
    from .control.feedforward import FeedforwardController
    from .control.pid import PIDGains, StiffnessPID
    from .models.statespace import StateSpaceModel
    from .pipeline import MPC_SETTINGS as pl_settings
    from .pipeline import mpc_defaults, mpc_noise

    name = p["controller"]
    if name in MPC_CONTROLLERS:
        model = StateSpaceModel(replace(setup.preset, eps=p["eps"]))
        settings = pl_settings.with_(Np=p["Np"], Nc=p["Nc"], Q=p["Q"], R=p["R"],
                                     weights=p.get("weights", "normalised"))
        solver = "ipopt" if name == "EKF-MPC" else "rti"
        kw = mpc_defaults(setup, settings, solver=solver)
        for knob in ("disturbance", "q_d", "drive"):
            if p.get(knob) is not None:
                kw[knob] = p[knob]
        # the pipeline's filter noise (pipeline.mpc_noise: on a rig with a disturbance state, R_a is the
        # sensors' noise, not the identification residuals): the controller compare() scores
        return EKFMPC(model, mpc_noise(setup, kw["disturbance"]), kw.pop("settings"), setup.limits, **kw)
    if name == "Feedforward":
        from .tuning_protocol import feedforward_options

        return FeedforwardController(replace(setup.preset, eps=p["eps"]), setup.limits, setup.sensors,
                                     **feedforward_options(p, setup.sensors))
    base = tuning.gains if tuning is not None else None
    Kp = p["Kp"] if p.get("Kp") is not None else base.Kp
    Ti = p["Ti"] if p.get("Ti") is not None else base.Ti
    gains = PIDGains(Kp * p["kp_scale"], Ti * p["ti_scale"])
    return StiffnessPID(gains, setup.preset.thermal.Ts, setup.limits)


def _run_closed_loop(p: dict, setup, tuning, seeds: np.random.SeedSequence) -> dict:
    from .loop import run

    scenario = _scenario(p, setup)
    ctrl = make_controller(p, setup, tuning)
    rec = run(ctrl, _plant(p, setup, seed_int(seeds)), scenario)
    m = rec.metrics()
    row = {k: float(v) for k, v in m["average"].items()}
    row["settled_frac"] = float(np.mean([bool(s["settled"]) for s in m["steps"]]))
    row["u_mean"] = float(np.mean(rec.u))
    if "success" in rec.info:
        row["solver_failures"] = int(np.sum(~np.asarray(rec.info["success"], dtype=bool)))
        row["time_solve_median_ms"] = float(np.median(rec.info["solve_time_s"]) * 1e3)
    if tuning is not None:
        row["pid_Kp"], row["pid_Ti"] = float(tuning.gains.Kp), float(tuning.gains.Ti)
    return row


KINDS["closed_loop"] = PointKind(
    "closed_loop", _run_closed_loop,
    "one closed-loop run (sma_lab.loop.run) of a controller on a plant through the Table 5 staircase",
    stages=(Stage("setup", _setup_key, _stage_setup), Stage("pid_tuning", _tuning_key, _stage_tuning)),
    cost=lambda p: p["step_s"] * (p["Np"] if _is_mpc(p) else 1.0))  # an MPC solve grows with Np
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
    Knob("weights", "normalised", _choice("normalised", "raw"), "method",
         "MPC cost scaling: 'normalised' by the output and input ranges, or 'raw' (the paper's)", _is_mpc),
    Knob("disturbance", MPC_KNOB_DEFAULTS["disturbance"], _choice("both", "output", "input", "none"),
         "method", "EKF-MPC disturbance model: both (d_T and d_y), output d_y, input d_T, or none "
         "(not offset-free)", _is_mpc),
    Knob("q_d", MPC_KNOB_DEFAULTS["q_d"], _num(nonneg=True), "method",
         "process noise std of the disturbance per step [N/m (output) or degC (input)]", _is_mpc),
    Knob("drive", _UNSET, _opt(_choice("current", "next", "sensor")), "method",
         "temperature driving the model's operators: T(k), T(k+1) or the sensor's T_tc(k+1) "
         "(unset: the pipeline's, 'current' in paper mode, 'sensor' on a rig)", _is_mpc),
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
    Knob("staircase", "table5", _choice("table5", "tuning"), "scenario",
         "'table5' (the scored staircase) or 'tuning' (sma_lab.tuning_protocol.TUNING_LEVELS)"),
    Knob("ff_trim_kp", 1.0, _num(nonneg=True), "method", "feedforward: trim PID gain [degC per N/m]", _is_ff),
    Knob("ff_tau_m", 1.0, _num(positive=True), "method", "feedforward: MRAC reference time constant [s]",
         _is_ff),
):
    add_knob("closed_loop", _k)


# --- the EKF study (paper Section 4) -----------------------------------------------------------------
def _run_ekf(p: dict, seeds: np.random.SeedSequence) -> dict:
    from dataclasses import replace

    from .estimation import NoiseSpec, mse_table, paper_excitation, run_ekf, simulate_truth
    from .models.statespace import StateSpaceModel
    from .params import PAPER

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
    from .identify import PSOOptions, fit
    from .plants.rig import identification_experiment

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


# --- points ---------------------------------------------------------------------------------------
def _canonical(obj) -> str:
    return json.dumps(_strict(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _strict(obj):
    """obj with every non-finite float as None: the kit writes strict JSON (no NaN, no Infinity)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    return obj


_ROW_TEXT = ("point", "kind", "status", "error")


def _row_from_json(row: dict) -> dict:
    """A point file read back: the metrics written as null (NaN, infinite) are NaN again."""
    knobs = KINDS[row["kind"]].knobs if row.get("kind") in KINDS else ()
    return {k: (math.nan if v is None and k not in _ROW_TEXT and k not in knobs else v)
            for k, v in row.items()}


def _digest(obj) -> str:
    return hashlib.sha256(_canonical(obj).encode("utf-8")).hexdigest()


def seed_int(seeds: np.random.SeedSequence) -> int:
    """A plain integer seed (63 bits) for APIs that take an int, drawn from a SeedSequence.

    Parameters
    ----------
    seeds : numpy.random.SeedSequence
        The sequence.

    Returns
    -------
    int
        The seed, >= 0.
    """
    return int(seeds.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class Point:
    """One point of a grid: its kind and knobs (defaults filled in, irrelevant knobs dropped).

    id: the first 16 hex digits of the SHA-256 of the kind and knobs (the file name of its
    result); noise_key: the knobs that key its random numbers (all but the method knobs).
    """

    kind: str
    params: dict

    @property
    def id(self) -> str:
        return _digest({"kind": self.kind, **self.params})[:16]

    @property
    def noise_key(self) -> dict:
        knobs = KINDS[self.kind].knobs
        return {"kind": self.kind, **{k: v for k, v in self.params.items() if knobs[k].role != "method"}}

    def seed_sequence(self) -> np.random.SeedSequence:
        """The point's SeedSequence: entropy = SHA-256 of its noise key (module docstring)."""
        return np.random.SeedSequence(int(_digest(self.noise_key), 16))


def _resolve(kind: PointKind, given: dict, where: str, used: set) -> dict:
    """Validate the knobs given for a point, fill defaults, drop those that do not apply."""
    p = {}
    for name, knob in kind.knobs.items():  # registry order: controller/plant come before their knobs
        v = given.get(name, knob.default)
        v = knob.check(f"{where}: {name}", v)
        if not knob.applies(p):
            continue
        if name in given:
            used.add(name)
        if v is not None:
            p[name] = v
    return p


def _draw(space: dict, rng: np.random.Generator, where: str) -> dict:
    out = {}
    for name, spec in space.items():
        if not (isinstance(spec, dict) and len(spec) == 1):
            raise ValueError(f"{where}.space.{name} must be one of {{'uniform': [lo, hi]}}, {{'log_uniform': "
                             f"[lo, hi]}}, {{'int': [lo, hi]}}, {{'choice': [...]}}, got {spec!r}")
        (how, arg), = spec.items()
        if how == "choice":
            if not isinstance(arg, list) or not arg:
                raise ValueError(f"{where}.space.{name}.choice must be a non-empty list")
            out[name] = arg[int(rng.integers(len(arg)))]
            continue
        check_choice(f"{where}.space.{name}", how, ("uniform", "log_uniform", "int", "choice"))
        if not (isinstance(arg, list) and len(arg) == 2):
            raise ValueError(f"{where}.space.{name}.{how} must be [lo, hi], got {arg!r}")
        lo, hi = (check_number(f"{where}.space.{name}.{how}", v) for v in arg)
        if not lo < hi:
            raise ValueError(f"{where}.space.{name}.{how} needs lo < hi, got {arg!r}")
        if how == "uniform":
            out[name] = float(rng.uniform(lo, hi))
        elif how == "log_uniform":
            if lo <= 0:
                raise ValueError(f"{where}.space.{name}.log_uniform needs lo > 0, got {lo!r}")
            out[name] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        else:
            out[name] = int(rng.integers(int(lo), int(hi) + 1))
    return out


GRID_KEYS = ("kind", "fixed", "vary", "seeds", "sample", "parts", "name", "description")


def _seeds(v, where: str) -> list:
    if isinstance(v, list):
        if not v:
            raise ValueError(f"{where}.seeds must not be empty")
        return [check_seed(s, f"{where}.seeds[{i}]") for i, s in enumerate(v)]
    return list(range(check_int(f"{where}.seeds (a count or a list)", v, lo=1)))


def expand(grid: dict) -> list[Point]:
    """The points of a grid, in grid order, each once (module docstring for the format).

    Parameters
    ----------
    grid : dict
        {"kind", "fixed", "vary", "seeds", "sample", "parts"} (all optional but some way to make
        at least one point; kind defaults to "closed_loop").

    Returns
    -------
    list of Point
        The distinct points; ValueError naming the grid entry for an unknown knob, a bad value,
        or a knob that applies to no point.
    """
    if not isinstance(grid, dict):
        raise ValueError(f"a grid must be a JSON object, got {type(grid).__name__}")
    points, seen, used, offered = [], set(), set(), set()

    def one(g: dict, where: str, inherit: dict):
        unknown = sorted(set(g) - set(GRID_KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown entry {', '.join(map(repr, unknown))} "
                             f"(known: {', '.join(GRID_KEYS)})")
        kind_name = g.get("kind", inherit.get("kind", "closed_loop"))
        kind = KINDS[check_choice(f"{where}.kind", kind_name, tuple(KINDS))]
        fixed = {**inherit.get("fixed", {}), **g.get("fixed", {})}
        vary = g.get("vary", {})
        for label, d in (("fixed", fixed), ("vary", vary)):
            if not isinstance(d, dict):
                raise ValueError(f"{where}.{label} must be an object of knobs")
            bad = sorted(set(d) - set(kind.knobs))
            if bad:
                raise ValueError(f"{where}.{label}: unknown knob {', '.join(map(repr, bad))} for kind "
                                 f"{kind.name!r} (known: {', '.join(kind.knobs)})")
        for name, values in vary.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"{where}.vary.{name} must be a non-empty list of values")
        if "seed" in vary or "seed" in fixed:
            raise ValueError(f"{where}: give the seeds as 'seeds' (a count or a list), not as a knob")
        seeds = _seeds(g.get("seeds", inherit.get("seeds", 1)), where)
        draws = [{}]
        if "sample" in g:
            s = g["sample"]
            if not isinstance(s, dict) or set(s) - {"n", "seed", "space"} or "space" not in s:
                raise ValueError(f"{where}.sample must be {{'n': N, 'seed': S, 'space': {{knob: spec}}}}")
            bad = sorted(set(s["space"]) - set(kind.knobs))
            if bad:
                raise ValueError(f"{where}.sample.space: unknown knob {', '.join(map(repr, bad))}")
            rng = np.random.default_rng(check_seed(s.get("seed", 0), f"{where}.sample.seed"))
            draws = [_draw(s["space"], rng, f"{where}.sample")
                     for _ in range(check_int(f"{where}.sample.n", s.get("n", 1), lo=1))]
        offered.update(fixed, vary, *draws)
        names = list(vary)
        for combo in itertools.product(*(vary[n] for n in names)):
            for d in draws:
                for seed in seeds:
                    given = {**fixed, **dict(zip(names, combo, strict=True)), **d, "seed": seed}
                    pt = Point(kind.name, _resolve(kind, given, where, used))
                    if pt.id not in seen:
                        seen.add(pt.id)
                        points.append(pt)

    if "parts" in grid:
        parts = grid["parts"]
        if not isinstance(parts, list) or not parts:
            raise ValueError("grid.parts must be a non-empty list of grids")
        if set(grid) & {"vary", "sample"}:
            raise ValueError("grid: with 'parts', put 'vary' and 'sample' inside the parts")
        top = {k: grid[k] for k in ("kind", "fixed", "seeds") if k in grid}
        unknown = sorted(set(grid) - set(GRID_KEYS))
        if unknown:
            raise ValueError(f"grid: unknown entry {', '.join(map(repr, unknown))} "
                             f"(known: {', '.join(GRID_KEYS)})")
        for i, part in enumerate(parts):
            if not isinstance(part, dict) or "parts" in part:
                raise ValueError(f"grid.parts[{i}] must be a grid object without parts of its own")
            one(part, f"grid.parts[{i}]", top)
    else:
        one(grid, "grid", {})
    idle = sorted(offered - used - {"seed"})
    if idle:
        raise ValueError(f"grid: knob {', '.join(map(repr, idle))} applies to no point of the grid "
                         "(e.g. Np to a PID, rig.<field> to the paper's plant)")
    return points


def example_grid() -> dict:
    """A small grid to start from (`sma-lab sweep --example`): EKF-MPC at two horizons against the
    PID on the paper's plant, two seeds, 10 s per level (6 closed-loop runs, under a minute on
    2 workers of a quiet 2-core machine).

    Returns
    -------
    dict
        The grid.
    """
    return {"name": "example", "description": "EKF-MPC at two horizons against the PID, paper mode",
            "kind": "closed_loop", "fixed": {"plant": "paper", "step_s": 10.0},
            "vary": {"controller": ["EKF-MPC", "PID"], "Np": [8, 15]}, "seeds": 2}


def load_grid(path) -> dict:
    """A grid from a JSON file, checked by expanding it.

    Parameters
    ----------
    path : str or pathlib.Path
        The JSON file.

    Returns
    -------
    dict
        The grid; ValueError naming the file for a missing file, bad JSON or a bad grid.
    """
    path = Path(path)
    try:
        grid = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}") from None
    try:
        expand(grid)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    return grid


# --- running one point (on a worker or here) ---------------------------------------------------------
class _StageFailed:
    """A stage that raised: every point depending on it is recorded with this error."""

    def __init__(self, stage: str, error: str):
        self.stage, self.error = stage, error


def _error_text(e: BaseException) -> str:
    msg = str(e).splitlines()[0] if str(e) else ""
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def run_stage(kind: str, stage: int, params: dict, *earlier):
    """Run stage number ``stage`` of a kind for a point (a task of its own on a cluster).

    Parameters
    ----------
    kind : str
        The point kind.
    stage : int
        Index into the kind's stages.
    params : dict
        A point's knobs (any point with this stage's key).
    *earlier : object
        The outputs of the earlier stages.

    Returns
    -------
    object
        The stage's output, or a marker of its failure (the points record the error).
    """
    st = KINDS[kind].stages[stage]
    failed = next((e for e in earlier if isinstance(e, _StageFailed)), None)
    if failed is not None:
        return failed
    try:
        return st.run(params, *earlier)
    except Exception as e:  # noqa: BLE001 - recorded in every dependent row
        return _StageFailed(st.name, _error_text(e))


def run_point(kind: str, params: dict, *stage_outputs) -> dict:
    """One point's row: its knobs, status ('ok' or 'error'), error text, metrics and time_wall_s.

    Parameters
    ----------
    kind : str
        The point kind.
    params : dict
        The point's knobs (as Point.params).
    *stage_outputs : object
        The outputs of the kind's stages for this point (None where a stage does not apply).

    Returns
    -------
    dict
        The row. An exception inside the point is caught and recorded, never raised.
    """
    pt = Point(kind, dict(params))
    row = {"point": pt.id, "kind": kind, **pt.params, "status": "ok", "error": ""}
    t0 = time.perf_counter()
    failed = next((s for s in stage_outputs if isinstance(s, _StageFailed)), None)
    if failed is not None:
        row.update(status="error", error=f"{failed.stage}: {failed.error}")
    else:
        try:
            row.update(KINDS[kind].run(pt.params, *stage_outputs, seeds=pt.seed_sequence()))
        except Exception as e:  # noqa: BLE001 - a failing point is data, the sweep goes on
            row.update(status="error", error=_error_text(e))
    row["time_wall_s"] = time.perf_counter() - t0
    return row


def _stage_keys(pt: Point) -> list:
    """(stage index, digest or None) for the stages of a point."""
    out = []
    for st in KINDS[pt.kind].stages:
        key = st.key(pt.params)
        out.append(None if key is None else _digest({"kind": pt.kind, "stage": st.name, **key}))
    return out


# --- the sweep -------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    """What run_sweep gives back.

    table: the rows in grid order (pandas.DataFrame); out: the folder (None: nothing written);
    computed / reused: points run now / found finished in out; errors: rows with status
    'error'; complete: every point has a row; wall_s: wall time of this call [s];
    dashboard: the Dask dashboard's address (None without a cluster).
    """

    table: object
    out: Path | None
    computed: int
    reused: int
    errors: int
    complete: bool
    wall_s: float
    dashboard: str | None = None


def versions() -> dict:
    """The versions of Python and of the libraries behind a sweep's numbers.

    Returns
    -------
    dict
        {name: version} (libraries that are not installed are left out).
    """
    from importlib import metadata

    from . import __version__

    out = {"python": platform.python_version(), "platform": platform.platform(), "sma_lab": __version__}
    for name in ("numpy", "scipy", "casadi", "filterpy", "pandas", "dask", "distributed", "pyarrow"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def start_cluster(workers: int | None = None, scheduler: str | None = None):
    """A dask.distributed Client: to the scheduler at ``scheduler``, or on a new LocalCluster.

    Parameters
    ----------
    workers : int, optional
        LocalCluster worker processes (default os.cpu_count()), one thread each, with the
        BLAS/OpenMP pools pinned to one thread (THREAD_ENV).
    scheduler : str, optional
        Address of a running scheduler (e.g. "tcp://10.0.0.5:8786"); workers is then ignored.

    Returns
    -------
    distributed.Client
        The client (close it, and its cluster, with ``client.close(); client.cluster.close()``
        or ``stop_cluster(client)``).
    """
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError("a sweep on Dask needs dask and distributed: pip install -e \".[cluster]\" "
                         "(or run it serially)") from None
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler:
            raise ValueError(f"scheduler must be an address such as tcp://host:8786, got {scheduler!r}")
        try:
            return Client(scheduler, timeout="20s")
        except OSError as e:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    import dask

    n = (os.cpu_count() or 1) if workers is None else check_int("workers", workers, lo=1)
    # Dask's nanny starts its workers with MALLOC_TRIM_THRESHOLD_=65536 (memory back to the OS
    # sooner). With the kit's many small numpy temporaries glibc then trims on most frees, and a
    # closed-loop point ran 15-35 % slower on a worker than the same point in a plain process
    # (bench_sweep's point_slowdown_on_workers: 1.26-1.35 with it, 1.03-1.11 without). The workers
    # keep glibc's default (a value set in this process's environment still wins).
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=dict(THREAD_ENV),
                               dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster)


def stop_cluster(client) -> None:
    """Close a client and, if it owns one, its LocalCluster.

    Parameters
    ----------
    client : distributed.Client
        A client from start_cluster.
    """
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _dashboard(client) -> str | None:
    try:
        return client.dashboard_link
    except Exception:  # noqa: BLE001 - no dashboard (bokeh missing) is not an error
        return None


def _rows_frame(points: list, rows: dict):
    import pandas as pd

    ordered = [rows[p.id] for p in points if p.id in rows]
    if not ordered:
        return pd.DataFrame(columns=["point", "kind", "status", "error"])
    kinds = {p.kind for p in points}
    knob_cols = [k for kind in sorted(kinds) for k in KINDS[kind].knobs]
    knob_cols = list(dict.fromkeys(knob_cols))
    knob_cols = [k for k in knob_cols if any(k in r for r in ordered)]
    other = list(dict.fromkeys(k for r in ordered for k in r))
    metrics = [k for k in other if k not in knob_cols and k not in ("point", "kind", "status", "error")
               and not k.startswith("time_")]
    times = [k for k in other if k.startswith("time_")]
    frame = pd.DataFrame(ordered, columns=["point", "kind", *knob_cols, "status", "error", *metrics, *times])
    for c in [*knob_cols, *metrics]:  # integer knobs (Np, seed) stay integers beside the rows that lack them
        vals = [r[c] for r in ordered if r.get(c) is not None]
        if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            frame[c] = frame[c].astype("Int64")
    return frame


def _write_table(out: Path, table) -> list[str]:
    written = []
    text = table.to_csv(index=False)
    atomic_write_text(out / f"{TABLE_NAME}.csv", text, overwrite=True)
    written.append(f"{TABLE_NAME}.csv")
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return written
    tmp = out / f".{TABLE_NAME}.parquet.tmp"
    table.to_parquet(tmp, index=False)
    os.replace(tmp, out / f"{TABLE_NAME}.parquet")
    written.append(f"{TABLE_NAME}.parquet")
    return written


def _read_out(out: Path, grid: dict) -> dict:
    """Check that out is new, empty or holds this grid, and read the finished points in it."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} is a file, not a folder")
    gfile = out / "grid.json"
    if not out.exists():
        return {}
    if gfile.exists():
        try:
            old = json.loads(gfile.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            raise ValueError(f"{gfile} is not valid JSON; choose another output folder") from None
        if _canonical(old) != _canonical(grid):
            raise ValueError(f"{out} holds the results of another grid (its grid.json differs); "
                             "choose another output folder")
    elif any(out.iterdir()):
        raise ValueError(f"{out} is not empty and holds no sweep (no grid.json); "
                         "choose another output folder")
    done = {}
    pdir = out / "points"
    if pdir.is_dir():
        for f in sorted(pdir.glob("*.json")):
            try:
                row = json.loads(f.read_text(encoding="utf-8"))
            except json.JSONDecodeError:
                continue  # cannot happen with atomic writes; recomputed if it does
            done[f.stem] = _row_from_json(row)
    return done


def run_sweep(grid: dict, out=None, *, client=None, scheduler: str | None = None, workers: int | None = None,
              serial: bool = False, retry_errors: bool = False, progress: bool = True, log=None,
              on_row=None) -> SweepResult:
    """Run every point of a grid, persisting each as it completes (module docstring).

    Parameters
    ----------
    grid : dict
        The grid (expand()).
    out : str or pathlib.Path, optional
        The results folder (created; a rerun with the same grid computes only the missing
        points; a folder of another grid is refused). None: keep nothing on disk.
    client : distributed.Client, optional
        Run on this client (it is left open).
    scheduler : str, optional
        Connect to this Dask scheduler instead of starting a LocalCluster.
    workers : int, optional
        LocalCluster worker processes (default: the machine's cores).
    serial : bool
        Run in this process, one point after another, without Dask.
    retry_errors : bool
        Recompute points recorded with an error in out (default: keep them).
    progress : bool
        A progress bar (tqdm: text in a terminal, a widget in a notebook).
    log : callable, optional
        log(str) for the dashboard link and the summary (default: print).
    on_row : callable, optional
        on_row(row) after each computed row is saved (e.g. a live plot).

    Returns
    -------
    SweepResult
        The table in grid order and the counts.
    """
    from tqdm.auto import tqdm

    log = print if log is None else log
    check_bool("serial", serial)
    points = expand(grid)
    out = None if out is None else Path(out)
    done = _read_out(out, grid) if out is not None else {}
    want = {p.id for p in points}
    rows = {k: v for k, v in done.items() if k in want and (v.get("status") == "ok" or not retry_errors)}
    todo = [p for p in points if p.id not in rows]
    reused = len(points) - len(todo)
    t0 = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    own_client, dashboard, computed = False, None, 0
    if todo and not serial and client is None:  # before anything is written: a bad address leaves no folder
        client, own_client = start_cluster(workers, scheduler), True
    if out is not None and not (out / "grid.json").exists():
        try:
            text = json.dumps(_strict(grid), indent=2, sort_keys=True, allow_nan=False)
            atomic_write_text(out / "grid.json", text + "\n")
        except BaseException:
            if own_client:
                stop_cluster(client)
            raise
    bar = tqdm(total=len(points), initial=reused, desc="sweep", unit="point", disable=not progress,
               dynamic_ncols=True)

    def save(row: dict):
        nonlocal computed
        rows[row["point"]] = row
        computed += 1
        if out is not None:
            text = json.dumps(_strict(row), allow_nan=False)
            atomic_write_text(out / "points" / f"{row['point']}.json", text + "\n", overwrite=True)
        bar.update(1)
        if on_row is not None:
            on_row(row)

    try:
        if todo and serial:
            cache = {}
            for pt in todo:
                outs = []
                for i, key in enumerate(_stage_keys(pt)):
                    if key is None:
                        outs.append(None)
                        continue
                    if key not in cache:
                        cache[key] = run_stage(pt.kind, i, pt.params, *outs)
                    outs.append(cache[key])
                save(run_point(pt.kind, pt.params, *outs))
        elif todo:
            dashboard = _dashboard(client)
            if dashboard:
                log(f"Dask dashboard: {dashboard}")
            _run_on_dask(client, todo, save)
    finally:
        bar.close()
        if own_client:
            stop_cluster(client)
        table = _rows_frame(points, rows)
        errors = int((table["status"] == "error").sum()) if len(table) else 0
        wall = time.perf_counter() - t0
        if out is not None:
            written = _write_table(out, table)
            where = "serial" if serial else scheduler or ("LocalCluster" if own_client else "client")
            run_info = {"started": started, "computed": computed, "reused": reused, "wall_s": wall,
                        "scheduler": where if todo else "none (nothing to compute)",
                        "dashboard": dashboard, "versions": versions()}
            meta = {"grid": grid, "points": len(points), "rows": len(table), "errors": errors,
                    "complete": len(table) == len(points), "tables": written,
                    "runs": _previous_runs(out) + [run_info]}
            atomic_write_text(out / "sweep.json", json.dumps(_strict(meta), indent=2, allow_nan=False) + "\n",
                              overwrite=True)
    res = SweepResult(table, out, computed, reused, errors, len(table) == len(points), wall, dashboard)
    log(f"sweep: {len(points)} points ({computed} computed, {reused} reused, {errors} errors) in {wall:.1f} s"
        + (f"; table in {out}" if out is not None else ""))
    return res


def _previous_runs(out: Path) -> list:
    """The runs recorded in out/sweep.json so far (each call of run_sweep appends one)."""
    try:
        return list(json.loads((out / "sweep.json").read_text(encoding="utf-8")).get("runs", []))
    except (FileNotFoundError, json.JSONDecodeError, AttributeError):
        return []


def _run_on_dask(client, todo: list, save) -> None:
    """Submit the stages, then the points, costliest first, one per worker thread; collect rows.

    The points are dealt out here, not by the scheduler: one in flight per worker thread, the
    costliest ready point (PointKind.cost) next whenever one finishes (longest-first list
    scheduling). Left to Dask, each worker was given two points up front (worker-saturation
    1.1, and small graphs are not queued at all), and a point that took a stage's future as an
    argument was placed on the worker holding it: a 2-worker sweep ended with one worker idle while
    the other ran its second long point, or began with all points on one worker. So a point gets
    its stages' outputs as values (small: a setup is a few kB), once they are done.
    """
    from distributed import as_completed

    stage_futs: dict = {}  # stage digest -> future
    stage_of: dict = {}  # future key -> (stage digest, stage name)
    done: dict = {}  # stage digest -> its output (or _StageFailed)
    futs: dict = {}  # point future key -> (future, point)
    waiting: list = []  # (point, its stage digests), until every stage it needs is done
    ready: list = []  # (point, stage outputs), costliest first
    ac = as_completed()

    def cost(pt):
        c = KINDS[pt.kind].cost
        return float(c(pt.params)) if c is not None else 0.0

    def deal():
        slots = max(1, sum(client.nthreads().values())) - len(futs)  # workers may come and go
        ready.sort(key=lambda item: cost(item[0]), reverse=True)
        while ready and slots > 0:
            pt, outs = ready.pop(0)
            fut = client.submit(run_point, pt.kind, pt.params, *outs, key=f"point-{pt.id}", pure=False,
                                retries=2)
            futs[fut.key] = (fut, pt)
            ac.add(fut)
            slots -= 1

    for pt in todo:
        keys, outs = _stage_keys(pt), []
        for i, key in enumerate(keys):
            if key is not None and key not in stage_futs:
                fut = client.submit(run_stage, pt.kind, i, pt.params, *outs, key=f"stage-{key[:16]}-{i}",
                                    pure=False, retries=2)
                stage_futs[key] = fut
                stage_of[fut.key] = (key, KINDS[pt.kind].stages[i].name)
                ac.add(fut)
            outs.append(None if key is None else stage_futs[key])
        if all(k is None for k in keys):
            ready.append((pt, outs))
        else:
            waiting.append((pt, keys))
    try:
        deal()
        for fut in ac:
            if fut.key in stage_of:
                key, name = stage_of[fut.key]
                done[key] = (fut.result() if fut.status == "finished"
                             else _StageFailed(name, _error_text(fut.exception())))
                still = []
                for pt, keys in waiting:
                    if all(k is None or k in done for k in keys):
                        ready.append((pt, [None if k is None else done[k] for k in keys]))
                    else:
                        still.append((pt, keys))
                waiting = still
            else:
                fut, pt = futs.pop(fut.key)
                if fut.status == "finished":
                    row = fut.result()
                else:  # the task itself failed (e.g. its workers kept dying): recorded, not raised
                    row = {"point": pt.id, "kind": pt.kind, **pt.params, "status": "error",
                           "error": _error_text(fut.exception()), "time_wall_s": math.nan}
                fut.release()
                save(row)
            deal()
    finally:
        client.cancel([f for f, _ in futs.values()] + list(stage_futs.values()))


def load_results(out):
    """The table of a sweep folder (results.parquet if present, else results.csv).

    Parameters
    ----------
    out : str or pathlib.Path
        The folder run_sweep wrote.

    Returns
    -------
    pandas.DataFrame
        The rows (floats as written, bit for bit).
    """
    import pandas as pd

    out = Path(out)
    if (out / f"{TABLE_NAME}.parquet").exists():
        try:
            return pd.read_parquet(out / f"{TABLE_NAME}.parquet")
        except ImportError:
            pass
    path = out / f"{TABLE_NAME}.csv"
    if not path.exists():
        raise ValueError(f"{out}: no {TABLE_NAME}.csv (not a sweep folder, or the sweep never ran)")
    return read_csv_exact(path)


def read_csv_exact(path):
    """A CSV table with every float read back exactly as written (shortest round-trip repr).

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file.

    Returns
    -------
    pandas.DataFrame
        The table.
    """
    import pandas as pd

    if int(pd.__version__.split(".")[0]) < 3:  # pandas 3 parses round-trip by default
        return pd.read_csv(path, float_precision="round_trip")
    return pd.read_csv(path)


# --- analysis ----------------------------------------------------------------------------------------
def _t_interval(v: np.ndarray, level: float) -> tuple[float, float, float]:
    from scipy import stats

    v = v[np.isfinite(v)]
    n = v.size
    if n == 0:
        return math.nan, math.nan, math.nan
    m = float(v.mean())
    if n < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * v.std(ddof=1) / math.sqrt(n))
    return m, m - half, m + half


def summarize(table, by, metric: str = "rmse", level: float = 0.95):
    """Mean and t confidence interval of a metric per group of the ok rows.

    Parameters
    ----------
    table : pandas.DataFrame
        A sweep's table.
    by : sequence of str
        The grouping columns (e.g. ["plant", "noise_scale", "controller"]).
    metric : str
        The metric column.
    level : float
        Confidence level of the interval, in (0, 1).

    Returns
    -------
    pandas.DataFrame
        One row per group: the by columns, n, mean, std, ci_low, ci_high.
    """
    import pandas as pd

    by = [by] if isinstance(by, str) else list(by)
    check_number("level", level, lo=0.5, hi=0.999999)
    ok = table[table["status"] == "ok"]
    out = []
    for key, g in ok.groupby(by, dropna=False, sort=True):
        v = g[metric].to_numpy(float)
        m, lo, hi = _t_interval(v, level)
        key = key if isinstance(key, tuple) else (key,)
        out.append({**dict(zip(by, key, strict=True)), "n": int(np.isfinite(v).sum()), "mean": m,
                    "std": float(np.std(v, ddof=1)) if v.size > 1 else math.nan, "ci_low": lo, "ci_high": hi})
    return pd.DataFrame(out, columns=[*by, "n", "mean", "std", "ci_low", "ci_high"])


def paired_difference(table, by, metric: str = "rmse", a: str = "EKF-MPC", b: str = "PID",
                      level: float = 0.95):
    """Controller a minus controller b on a metric, paired over common random numbers.

    Each row of a is paired with the row of b that has the same values of every knob that
    applies to b (plant, noise, scenario, seed: the same noise realisation), so settings of a
    alone (Np, eps, ...) share one b row. Lower is better for the error metrics, so a negative
    difference means a is ahead.

    Parameters
    ----------
    table : pandas.DataFrame
        A sweep's table of closed-loop points with both controllers.
    by : sequence of str
        The columns to report per group (e.g. ["plant", "eps", "Np"]); the seeds are averaged.
    metric : str
        The metric column.
    a, b : str
        The two controllers.
    level : float
        Confidence level of the t interval on the mean difference.

    Returns
    -------
    pandas.DataFrame
        by columns, n (pairs), mean_a, mean_b, diff, ci_low, ci_high, a_ahead (ci_high < 0),
        b_ahead (ci_low > 0).
    """
    import pandas as pd

    by = [by] if isinstance(by, str) else list(by)
    ok = table[table["status"] == "ok"]
    ra, rb = ok[ok["controller"] == a], ok[ok["controller"] == b]
    if ra.empty or rb.empty:
        raise ValueError(f"paired_difference needs ok rows of both {a!r} and {b!r}")
    knobs = KINDS["closed_loop"].knobs
    pair_on = [c for c, k in knobs.items()
               if c in table.columns and k.role != "method" and rb[c].notna().any()]
    merged = ra.merge(rb[[*pair_on, metric]], on=pair_on, suffixes=("_a", "_b"), how="inner")
    if merged.empty:
        raise ValueError(f"no row of {a!r} has a {b!r} row with the same {', '.join(pair_on)}")
    rows = []
    for key, g in merged.groupby(by, dropna=False, sort=True):
        d = (g[f"{metric}_a"] - g[f"{metric}_b"]).to_numpy(float)
        m, lo, hi = _t_interval(d, level)
        key = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(by, key, strict=True)), "n": int(np.isfinite(d).sum()),
                     "mean_a": float(g[f"{metric}_a"].mean()), "mean_b": float(g[f"{metric}_b"].mean()),
                     "diff": m, "ci_low": lo, "ci_high": hi,
                     "a_ahead": bool(hi < 0), "b_ahead": bool(lo > 0)})
    return pd.DataFrame(rows)


# --- tuning through the sweep (what `sma-lab tune` calls) ------------------------------------------
def default_score(table):
    """The tuning score of each row: mean step RMSE [N/m] + OVERSHOOT_COST x mean overshoot [%]
    (sma_lab.control.tuning: the PID fine-tune's balance of speed and overshoot).

    Parameters
    ----------
    table : pandas.DataFrame
        Closed-loop rows (columns rmse and overshoot_pct).

    Returns
    -------
    pandas.Series
        The score per row (lower is better).
    """
    from .control.tuning import OVERSHOOT_COST

    return table["rmse"] + OVERSHOOT_COST * table["overshoot_pct"]


def tv_score(tv_cost: float, u_max: float = 1.0):
    """A tuning score that penalises the input's total variation (sma_lab.tuning_protocol).

    score = mean step RMSE [N/m] + tv_cost x mean step input_tv / u_max, so a total variation of
    one full input range per step costs tv_cost N/m.

    Parameters
    ----------
    tv_cost : float
        The penalty [N/m per input range of total variation per step], >= 0.
    u_max : float
        The plant's input range [A^2].

    Returns
    -------
    callable
        score(table) -> pandas.Series (lower is better).
    """
    tv_cost = check_number("tv_cost", tv_cost, nonneg=True)
    u_max = check_number("u_max", u_max, positive=True)

    def score(table):
        return table["rmse"] + tv_cost * table["input_tv"] / u_max

    return score


def tuning_grid(controller: str, space: dict, fixed: dict | None = None, seeds=3) -> dict:
    """The grid of a controller's parameters on a given plant/scenario/seeds.

    Parameters
    ----------
    controller : str
        One of CONTROLLER_CHOICES.
    space : dict
        {knob: [values]} of the controller's knobs (e.g. {"Np": [8, 15], "R": [0.1, 1]}).
    fixed : dict, optional
        The plant and scenario knobs (e.g. {"plant": "rig", "step_s": 20.0}).
    seeds : int or list of int
        The seeds every setting is scored on (the same noise for every setting).

    Returns
    -------
    dict
        A grid for run_sweep.
    """
    check_choice("controller", controller, CONTROLLER_CHOICES)
    if not isinstance(space, dict) or not space:
        raise ValueError("space must be a non-empty {knob: [values]} of the controller's parameters")
    knobs = KINDS["closed_loop"].knobs
    for name in space:
        if name in knobs and knobs[name].role != "method":
            raise ValueError(f"space: {name!r} is a {knobs[name].role} knob; put it in fixed "
                             "(tuning varies the controller's parameters only)")
    fixed = dict(fixed or {})
    if "controller" in fixed or "controller" in space:
        raise ValueError("give the controller as the first argument, not as a knob")
    return {"kind": "closed_loop", "fixed": {**fixed, "controller": controller},
            "vary": {k: list(v) if isinstance(v, (list, tuple)) else v for k, v in space.items()},
            "seeds": seeds}


def tuning_table(controller: str, space: dict, fixed: dict | None = None, seeds=3, score=None,
                 level: float = 0.95, **run_kwargs):
    """Run a controller's parameter grid through the sweep and rank the settings.

    Parameters
    ----------
    controller : str
        The controller (one of CONTROLLER_CHOICES).
    space : dict
        {knob: [values]} of its parameters (tuning_grid).
    fixed : dict, optional
        Plant and scenario knobs.
    seeds : int or list of int
        Seeds per setting (common random numbers across settings).
    score : callable, optional
        score(table) -> pandas.Series per row, lower is better (default default_score).
    level : float
        Confidence level of the score's interval.
    **run_kwargs
        Passed to run_sweep (out, client, scheduler, workers, serial, progress, log).

    Returns
    -------
    pandas.DataFrame
        One row per setting, best first: the space's knobs, rank, n (ok seeds), errors,
        score_mean, score_ci_low, score_ci_high and the mean of every metric; the per-point
        table is in ``.attrs["points"]``.
    """
    import pandas as pd

    grid = tuning_grid(controller, space, fixed, seeds)
    res = run_sweep(grid, **run_kwargs)
    table = res.table.copy()
    score = default_score if score is None else score
    ok = table["status"] == "ok"
    table["score"] = np.where(ok, score(table.where(ok)), np.nan)
    names = [k for k in space if k in table.columns]
    metrics = [c for c in ("rmse", "overshoot_pct", "settling_s", "steady_error", "input_tv",
                           "limit_cycle_pp") if c in table.columns]
    rows = []
    for key, g in table.groupby(names, dropna=False, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        m, lo, hi = _t_interval(g["score"].to_numpy(float), level)
        gok = g[g["status"] == "ok"]
        rows.append({**dict(zip(names, key, strict=True)), "n": len(gok), "errors": int(len(g) - len(gok)),
                     "score_mean": m, "score_ci_low": lo, "score_ci_high": hi,
                     **{f"{c}_mean": float(gok[c].mean()) if len(gok) else math.nan for c in metrics}})
    ranked = pd.DataFrame(rows).sort_values("score_mean", na_position="last", kind="stable")
    ranked = ranked.reset_index(drop=True)
    ranked.insert(len(names), "rank", np.arange(1, len(ranked) + 1))
    ranked.attrs["points"] = table
    return ranked


@lru_cache(maxsize=1)
def knob_table() -> str:
    """Every kind and knob with its default, role and description, as text (for --example).

    Returns
    -------
    str
        One line per knob.
    """
    lines = []
    for kind in KINDS.values():
        lines.append(f"kind {kind.name}: {kind.doc}")
        for k in kind.knobs.values():
            if k.name.startswith("rig.") and k.name != "rig.d_wire":
                continue
            lines.append(f"  {k.name:<12} default {k.default!r:<10} [{k.role}] {k.doc}")
        if any(n.startswith("rig.") for n in kind.knobs):
            lines.append("  rig.<field>  every RigParams field (rig.d_wire above is one) [plant]")
    return "\n".join(lines)
