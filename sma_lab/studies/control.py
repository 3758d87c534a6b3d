"""Control studies: how much of the Table 5 comparison is the noise, and how much of one run is the
draw of its last digits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._checks import check_number
from ..control.mpc import MPCSettings
from ..control.tuning import PIDTuning
from ..loop import Scenario, run
from ..pipeline import CONTROLLERS, Setup, compare, paper_setup, reseeded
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
