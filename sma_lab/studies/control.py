"""Control studies: how much of the Table 5 comparison is the noise, how much of one run is the
draw of its last digits, where each spring ends the top level (top_level_runs), how a held
spring creeps under the paper's process noise (held_input_drift), which part of that noise costs
what (noise_parts), what a held level needs (held_level_limit: the full-information input), the
hold against the move weight (hold_tradeoff) and the causal frontier (causal_frontier)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._checks import check_number
from ..control.mpc import MPCSettings
from ..control.tuning import PIDTuning
from ..estimation.ekf import PAPER_Q_STD, NoiseSpec
from ..loop import Scenario, run
from ..pipeline import CONTROLLERS, Setup, compare, paper_setup, reseeded, stored_tuning
from ..plants.paper import PaperPlant
from ..plants.rig import Rig


def seed_spread(scenario: Scenario, seeds, pid_tuning: PIDTuning | None = None, setup=paper_setup,
                mpc_settings: MPCSettings | None = None, progress: bool = False) -> dict:
    """compare() once per noise seed: the average step RMSE of each controller.

    Parameters
    ----------
    scenario : Scenario
        The staircase.
    seeds : iterable of int
        Noise seeds; for every seed s the set-up is setup(seed=s).
    pid_tuning : PIDTuning, optional
        One tuning for every seed (the noise alone varies); None tunes the PID on each seed's
        plant.
    setup : callable
        setup(seed=s) -> sma_lab.pipeline.Setup (default paper_setup).
    mpc_settings : MPCSettings, optional
        The MPC's settings.
    progress : bool
        A tqdm bar over the seeds.

    Returns
    -------
    dict
        {controller: numpy.ndarray (len(seeds),)}: the average step RMSE [N/m] of the true
        stiffness per seed, in seed order, for the controllers of sma_lab.pipeline.CONTROLLERS.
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


SPLIT_DU = 1e-6  # [A^2] two runs' inputs this far apart: the runs have split


def nudged_runs(setup: Setup, controller, scenario: Scenario, nudge: float = 1e-9, seed: int = 0) -> dict:
    """One controller on the same plant and noise twice: as it is, and nudged by ``nudge`` degC.

    A rig's room is made ``nudge`` warmer (its T_amb, where it starts and to which it cools); a
    paper-mode plant starts ``nudge`` warmer. Everything else is the same, the noise too. With a
    plant that remembers its path (hysteresis) and an optimiser that stops within a tolerance, a
    difference far below anything measurable can end in a different trajectory: where it does,
    one run's numbers are one draw, and only a mean over seeds says more.

    Parameters
    ----------
    setup : sma_lab.pipeline.Setup
        The set-up (its plant a Rig or a PaperPlant).
    controller : object
        The controller (reset() and step(); sma_lab.loop.run resets it before each run).
    scenario : Scenario
        The staircase.
    nudge : float
        How much warmer [degC] (finite; 0 runs the same loop twice).
    seed : int
        The plant's noise seed.

    Returns
    -------
    dict
        {"records": (LoopRecord as it is, LoopRecord nudged), "du": |u_a - u_b| per sample [A^2],
        "split_step": the first sample where the inputs differ by more than SPLIT_DU (None if
        never), "step_rmse": ([...], [...]) each run's RMSE per step [N/m]}.
    """
    nudge = check_number("nudge", nudge)
    make = reseeded(setup, seed)
    plant = make()
    if isinstance(plant, Rig):
        warmer = Rig(dataclasses.replace(plant.params, T_amb=plant.params.T_amb + nudge), seed=seed,
                     Ts=plant.Ts)
    elif isinstance(plant, PaperPlant):
        x0 = np.array(plant.x0, dtype=float)
        x0[0] += nudge
        warmer = PaperPlant(plant.model, plant.noise, seed, I_max=math.sqrt(plant.limits.u_max), x0=x0)
    else:
        raise ValueError(f"nudged_runs needs a Rig or a PaperPlant, got {type(plant).__name__}")
    a, b = run(controller, plant, scenario), run(controller, warmer, scenario)
    du = np.abs(np.asarray(a.u) - np.asarray(b.u))
    apart = np.flatnonzero(du > SPLIT_DU)
    return {"records": (a, b), "du": du, "split_step": int(apart[0]) if apart.size else None,
            "step_rmse": tuple([s["rmse"] for s in r.metrics()["steps"]] for r in (a, b))}


def top_level_runs(controllers: dict, make_plant, scenario: Scenario) -> dict:
    """Each controller once on a fresh plant, with where the spring ends the staircase's top level.

    The temperature at the end of the highest level is where the next (cooling) step starts from:
    a spring kept hotter than its level needs answers it later (notebook 06, "Where the spring
    waits").

    Parameters
    ----------
    controllers : dict
        {name: controller} (reset() and step()).
    make_plant : callable
        make_plant() -> a fresh plant (the same noise for every controller).
    scenario : Scenario
        The staircase.

    Returns
    -------
    dict
        {name: {"record": LoopRecord, "rmse": average step RMSE [N/m], "step_rmse": [...] per step
        [N/m], "T_end_top": the spring's true temperature at the last sample of the top level
        [degC]}}.
    """
    out = {}
    for name, c in controllers.items():
        r = run(c, make_plant(), scenario)
        m = r.metrics()
        top = np.flatnonzero(r.y_ref == r.y_ref.max())[-1]
        out[name] = {"record": r, "rmse": m["average"]["rmse"], "step_rmse": [s["rmse"] for s in m["steps"]],
                     "T_end_top": float(r.T_true[top])}
    return out


def held_input_drift(u, seeds=range(20), eps_values=(), preset=None, noise=None) -> dict:
    """The paper plant's true stiffness under an open-loop input: the mean over noise seeds beside
    the noise-free model's trajectories.

    Under the paper's process noise a held input does not hold the stiffness: each operator the
    temperature holds at its clip is shaken off it by the noise and the clip catches it only on
    one side, so the operators creep away from the clip (and the temperature's own noise ratchets
    them by its peaks). The noise-free model of the same parameters misses that creep; an SGPI
    smoothed by matched_eps follows its mean (notebook 06, "What the process noise does to a held
    spring").

    Parameters
    ----------
    u : array_like
        The inputs (N,) [A^2], u[k] held from t_k to t_{k+1}.
    seeds : iterable of int
        Noise seeds of the mean.
    eps_values : iterable of float
        Smoothings of noise-free models to run beside the plant's own (whose eps is always run).
    preset : sma_lab.params.Preset, optional
        The plant's model (default PAPER).
    noise : sma_lab.estimation.NoiseSpec, optional
        Its noise (default the paper's, NoiseSpec.paper()).

    Returns
    -------
    dict
        {"t" [s], "mean", "sd" (N,) [N/m] of the true stiffness over the seeds, "noise_free":
        {eps: (N,) [N/m]} from the plant's own eps and each of eps_values}.
    """
    from ..models.statespace import StateSpaceModel
    from ..params import PAPER

    preset = PAPER if preset is None else preset
    noise = NoiseSpec.paper(n_ops=preset.n_ops) if noise is None else noise
    model = StateSpaceModel(preset)
    p = np.asarray(model.p, dtype=float)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must name at least one noise seed")
    runs = [PaperPlant(model, noise, s).simulate(u) for s in seeds]
    ys = np.array([r.x[:, 1:] @ p for r in runs])
    free = {}
    for eps in (preset.eps, *eps_values):
        m = StateSpaceModel(dataclasses.replace(preset, eps=float(eps)))
        free[float(eps)] = PaperPlant(m, None).simulate(u).x[:, 1:] @ p
    return {"t": runs[0].t, "mean": ys.mean(axis=0), "sd": ys.std(axis=0), "noise_free": free}


def _row(m: dict) -> dict:
    """One row of a seeds' summary (pipeline._aggregate): the averages, the RMSE's interval, the
    worst level's limit cycle (its mean over the seeds) and the worst seed-level's [N/m]."""
    a = m["average"]
    lc = max(s["limit_cycle_pp"] for s in m["steps"])
    return {"rmse": a["rmse"], "rmse_ci95": m.get("rmse_ci95"), "rmse_seeds": m.get("rmse_seeds"),
            "steady_error": a["steady_error"], "input_tv": a["input_tv"], "limit_cycle_pp": lc,
            "limit_cycle_pp_max": a.get("limit_cycle_pp_max", lc)}


# Paper mode's noise, one part at a time: (process std on T [degC], on each operator [-]) with the
# sensors' noise of R_c as printed (NoiseSpec.paper(): 0.25 degC, 0.25 N/m) in every variant.
NOISE_PARTS = {"sensors": (0.0, 0.0), "sensors + temperature": (PAPER_Q_STD[0], 0.0),
               "sensors + operators": (0.0, PAPER_Q_STD[1]), "all (Table 5)": PAPER_Q_STD}


def noise_parts(seeds=range(10), parts=None, scenario: Scenario | None = None, oracle=None,
                compiled: bool = False, tuning: dict | None = None) -> dict:
    """Table 5 in paper mode with the process noise taken apart: which part costs which controller.

    Every variant runs the stored paper-mode tunings, unchanged, on the paper plant whose process
    noise is only the part named (the filter told the same), the sensors' noise always on.

    Parameters
    ----------
    seeds : iterable of int
        The plant's noise seeds.
    parts : iterable of str, optional
        Keys of NOISE_PARTS (default all).
    scenario : Scenario, optional
        The staircase (default Table 5's, 40 s levels).
    oracle : sma_lab.control.oracle.OracleSettings, optional
        Run the Oracle on every seed too.
    compiled : bool
        The MPCs' functions as compiled machine code (the same inputs, less time).
    tuning : dict, optional
        A paper-mode tuning document (sma_lab.tuning_protocol) for every variant (default: the
        stored one).

    Returns
    -------
    dict
        {part: {controller: {"rmse", "rmse_ci95", "rmse_seeds", "steady_error", "limit_cycle_pp"
        (the worst step's mean over seeds), "limit_cycle_pp_max" (the worst seed-level),
        "input_tv"} [N/m, A^2]}, with "oracle_gap" {controller: its
        average RMSE minus the Oracle's [N/m]} when the Oracle ran}.
    """
    seeds = list(seeds)
    if not seeds:
        raise ValueError("noise_parts needs at least one seed")
    parts = list(NOISE_PARTS) if parts is None else list(parts)
    unknown = [p for p in parts if p not in NOISE_PARTS]
    if unknown:
        raise ValueError(f"unknown noise part(s) {unknown}: choose from {list(NOISE_PARTS)}")
    r_T, r_y = np.sqrt(np.diag(NoiseSpec.paper().R))
    doc = stored_tuning(paper_setup()) if tuning is None else tuning  # the same in every variant
    out = {}
    for part in parts:
        q_T, q_w = NOISE_PARTS[part]
        setup = paper_setup(NoiseSpec.from_std(q_T, q_w, r_T, r_y))
        res = compare(setup, scenario or setup.scenario(40.0), seeds=seeds, tuning=doc, oracle=oracle,
                      oracle_seeds=len(seeds) if oracle is not None else 0, compiled=compiled)
        row = {name: _row(m) for name, m in res["metrics"].items()}
        if "oracle_gap" in res:
            row["oracle_gap"] = {n: g["rmse_minus_oracle"] for n, g in res["oracle_gap"].items()}
        out[part] = row
    return out


def held_level_limit(seeds=range(10), scenario: Scenario | None = None, oracle=None, compiled: bool = False,
                     tuning: dict | None = None, fi_settings=None, progress: bool = False) -> dict:
    """Paper mode's Table 5 beside three diagnostics: what knowing the state and the noise to come is worth.

    Per seed the stored controllers run (compare), then the stored EKF-MPC's optimiser fed the
    plant's true state (sma_lab.control.true_state: the truth now, the noise to come unknown) and
    the full-information input (sma_lab.control.full_information: every sample's input optimised
    with the noise to come known, level by level), with the Oracle (its piecewise-constant search
    with a hold) where ``oracle`` is given.

    Parameters
    ----------
    seeds : iterable of int
        The plant's noise seeds.
    scenario : Scenario, optional
        The staircase (default Table 5's, 40 s levels).
    oracle : sma_lab.control.oracle.OracleSettings, optional
        Run the Oracle on every seed too.
    compiled : bool
        The MPCs' functions as compiled machine code (the same inputs, less time).
    tuning : dict, optional
        A paper-mode tuning document (default: the stored one).
    fi_settings : sma_lab.control.full_information.FullInfoSettings, optional
        The full-information NLP's options.
    progress : bool
        A tqdm bar over the seeds.

    Returns
    -------
    dict
        {row: {"rmse" (mean over seeds), "rmse_ci95", "rmse_seeds", "steady_error" (mean),
        "limit_cycle_pp" (the worst level's mean over seeds), "limit_cycle_pp_max" (the worst
        seed-level), "input_tv" (mean per step)} [N/m, A^2]} for the
        controllers, "true-state MPC", "full information" and "Oracle" (when run); "seeds";
        "records": {row: sma_lab.loop.LoopRecord} of the first seed (the Oracle's is not a run);
        "full_information_levels": per seed the full-information NLP's levels (status,
        iterations, sse, sse_start, start_from: sma_lab.control.full_information.full_information_run).
    """
    from tqdm.auto import tqdm

    from ..control.full_information import full_information_run
    from ..control.true_state import TrueStateMPC
    from ..pipeline import _aggregate, reseeded, tuned_controllers

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("held_level_limit needs at least one seed")
    setup = paper_setup()
    doc = stored_tuning(setup) if tuning is None else tuning
    scenario = scenario or setup.scenario(40.0)
    res = compare(setup, scenario, seeds=seeds, tuning=doc, oracle=oracle,
                  oracle_seeds=len(seeds) if oracle is not None else 0, compiled=compiled)
    per_seed = {"true-state MPC": [], "full information": []}
    first, fi_levels = dict(res["records_by_seed"][0]), []
    mpc = tuned_controllers(setup, doc, compiled=compiled)[0]["EKF-MPC"]  # reset by every run
    for s, recs in tqdm(list(zip(seeds, res["records_by_seed"], strict=True)), desc="seeds",
                        disable=not progress, leave=False):
        factory = reseeded(setup, s)
        plant = factory()
        ts = run(TrueStateMPC(mpc, plant), plant, scenario)
        fi_run = full_information_run(factory, recs, fi_settings)
        fi = fi_run["record"]
        fi_levels.append(fi_run["levels"])
        if s == seeds[0]:
            first.update({"true-state MPC": ts, "full information": fi})
        per_seed["true-state MPC"].append(ts.metrics())
        per_seed["full information"].append(fi.metrics())
    rows = dict(res["metrics"])
    rows.update({name: _aggregate(ms) for name, ms in per_seed.items()})
    out = {name: _row(m) for name, m in rows.items()}
    out["seeds"], out["records"], out["full_information_levels"] = seeds, first, fi_levels
    return out


HOLD_KEYS = ("rmse", "steady_error", "limit_cycle_pp", "limit_cycle_pp_max", "input_tv")


def _paper_controller(setup: Setup, kind: str, point: dict, where: str, compiled: bool = False):
    """A paper-mode controller of the sweep's closed-loop kind at a tuning point (its knobs checked
    and completed by the sweep's registry; ``where`` names the caller in its errors)."""
    from .. import sweep

    p = sweep._resolve(sweep.KINDS["closed_loop"], {"plant": "paper", "controller": kind, **point}, where,
                       set())
    return sweep.make_controller(p, setup, compiled=compiled)


def hold_tradeoff(R_values=(0.5, 0.05, 5e-3, 5e-4, 5e-5), kp_scales=(1.0, 2.0, 4.0), seeds=None,
                  scenario: Scenario | None = None, compiled: bool = False, tuning: dict | None = None,
                  true_state: bool = False, progress: bool = False) -> dict:
    """Paper mode: how still a held level gets for how much input movement, per controller knob.

    The stored EKF-MPC with its du weight R replaced, and the stored PI with its gain Kp scaled
    (Ti kept), each on the tuning staircase with the tuning seeds' numbers as plant seeds
    (sma_lab.tuning_protocol; not Table 5's),
    the stored controllers otherwise unchanged; with ``true_state`` the EKF-MPC's optimiser fed
    the plant's true state too (sma_lab.control.true_state), for each R. Under paper mode's
    process noise a held level is held only by moving the input against the noise every sample;
    this maps what each knob buys.

    Parameters
    ----------
    R_values : iterable of float
        The EKF-MPC's du weights (normalised, MPCSettings.R) [-].
    kp_scales : iterable of float
        Factors on the stored PI's Kp [-].
    seeds : iterable of int, optional
        The plant's noise seeds (default sma_lab.tuning_protocol.TUNING_SEEDS).
    scenario : Scenario, optional
        The staircase (default the tuning staircase, sma_lab.tuning_protocol.tuning_scenario).
    compiled : bool
        The MPC's functions as compiled machine code.
    tuning : dict, optional
        A paper-mode tuning document (default: the stored one).
    true_state : bool
        Run the true-state MPC at each R as well.
    progress : bool
        A tqdm bar over the points.

    Returns
    -------
    dict
        {"EKF-MPC": [{"R", "rmse", "steady_error", "limit_cycle_pp" (the worst level's mean over
        seeds), "limit_cycle_pp_max" (the worst seed-level), "input_tv" (mean per step)}, ...],
        "PID": [{"kp_scale", ...}, ...], and "true-state MPC" as "EKF-MPC" with ``true_state``}
        [N/m, A^2].
    """
    from tqdm.auto import tqdm

    from ..control.true_state import TrueStateMPC
    from ..pipeline import _aggregate, reseeded
    from ..tuning_protocol import TUNING_SEEDS, tuning_scenario

    setup = paper_setup()
    doc = stored_tuning(setup) if tuning is None else tuning
    seeds = [int(s) for s in (TUNING_SEEDS if seeds is None else seeds)]
    if not seeds:
        raise ValueError("hold_tradeoff needs at least one seed")
    scenario = scenario or tuning_scenario(setup)
    chosen = {c: r["chosen"] for c, r in doc["controllers"].items()}
    points = [("EKF-MPC", "R", float(R), {**chosen["EKF-MPC"], "R": float(R)}) for R in R_values]
    points += [("PID", "kp_scale", float(s), {**chosen["PID"], "kp_scale": float(s)}) for s in kp_scales]
    if true_state:
        points += [("true-state MPC", "R", float(R), {**chosen["EKF-MPC"], "R": float(R)}) for R in R_values]
    out: dict = {name: [] for name, *_ in points}

    def one_run(name, point, seed):
        plant = reseeded(setup, seed)()
        kind = "EKF-MPC" if name == "true-state MPC" else name
        ctrl = _paper_controller(setup, kind, point, "hold_tradeoff", compiled)
        return run(TrueStateMPC(ctrl, plant) if name == "true-state MPC" else ctrl, plant, scenario).metrics()

    for name, knob, value, point in tqdm(points, desc="points", disable=not progress, leave=False):
        row = _row(_aggregate([one_run(name, point, s) for s in seeds]))
        out[name].append({knob: value, **{k: row[k] for k in HOLD_KEYS}})
    return out


# The causal frontier's default points: (preview [samples], R): the causal NLP at four du weights,
# then one weight with 1, 3 and 10 samples of the noise known, and 10 samples at the heaviest weight.
FRONTIER_POINTS = ((0, 1e-2), (0, 1e-3), (0, 1e-4), (0, 1e-6), (1, 1e-4), (3, 1e-4), (10, 1e-4), (10, 1e-2))


def causal_frontier(points=FRONTIER_POINTS, seeds=None, scenario: Scenario | None = None,
                    settings=None, tuning: dict | None = None, progress: bool = False) -> dict:
    """Paper mode: the stillest hold a controller that knows the state can buy, and what foresight adds.

    Each point runs the receding-horizon NLP of sma_lab.control.preview (every input of its
    horizon free, the plant's true state, ``preview`` samples of the noise known) with du weight R,
    beside the stored PI as the input-movement reference. By default it runs on the tuning
    staircase with the tuning seeds' numbers as plant seeds (sma_lab.tuning_protocol; not Table
    5's), so a weight picked from it by the protocol's objective (notebook 06 picks R = 1e-2 so,
    then scores it on Table 5) is not picked on the scored staircase.

    Parameters
    ----------
    points : iterable of (int, float)
        (preview [samples], R [-]) per point.
    seeds : iterable of int, optional
        The plant's noise seeds (default sma_lab.tuning_protocol.TUNING_SEEDS).
    scenario : Scenario, optional
        The staircase (default the tuning staircase).
    settings : sma_lab.control.preview.PreviewSettings, optional
        The other options (horizon, eps, solver); each point sets preview and R.
    tuning : dict, optional
        A paper-mode tuning document, for the PI (default: the stored one).
    progress : bool
        A tqdm bar over the points.

    Returns
    -------
    dict
        {"points": [{"preview", "R", "rmse", "steady_error", "limit_cycle_pp" (the worst level's
        mean over seeds), "limit_cycle_pp_max" (the worst seed-level), "input_tv" (mean per
        step), "tv_over_pi" (its input_tv over the PI's), "failed_solves" (samples whose NLP did
        not converge: its last iterate was applied)}, ...], "PID": the PI's row, "seeds",
        "records": per point the first seed's sma_lab.loop.LoopRecord} [N/m, A^2].
    """
    from tqdm.auto import tqdm

    from ..control.preview import PreviewMPC, PreviewSettings
    from ..pipeline import _aggregate
    from ..tuning_protocol import TUNING_SEEDS, tuning_scenario

    setup = paper_setup()
    doc = stored_tuning(setup) if tuning is None else tuning
    seeds = [int(s) for s in (TUNING_SEEDS if seeds is None else seeds)]
    if not seeds:
        raise ValueError("causal_frontier needs at least one seed")
    base = PreviewSettings() if settings is None else settings
    todo = [dataclasses.replace(base, preview=int(p), R=float(R)) for p, R in points]  # checked up front
    scenario = scenario or tuning_scenario(setup)
    pid = doc["controllers"]["PID"]["chosen"]
    pi = _row(_aggregate([run(_paper_controller(setup, "PID", pid, "causal_frontier"), reseeded(setup, s)(),
                              scenario).metrics() for s in seeds]))
    out = {"points": [], "PID": {k: pi[k] for k in HOLD_KEYS}, "seeds": seeds, "records": []}
    for st in tqdm(todo, desc="points", disable=not progress, leave=False):
        ms, failed = [], 0
        for s in seeds:
            plant = reseeded(setup, s)()
            rec = run(PreviewMPC(plant, setup.limits.y_span, st), plant, scenario)
            failed += int(np.sum(~rec.info["success"].astype(bool)))
            ms.append(rec.metrics())
            if s == seeds[0]:
                out["records"].append(rec)
        row = _row(_aggregate(ms))
        out["points"].append({"preview": st.preview, "R": st.R, **{k: row[k] for k in HOLD_KEYS},
                              "tv_over_pi": row["input_tv"] / pi["input_tv"], "failed_solves": failed})
    return out
