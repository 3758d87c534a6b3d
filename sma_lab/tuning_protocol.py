"""The fair tuning protocol: every controller tuned by one procedure, on a staircase it is not scored on.

What `sma-lab tune` runs and what sma_lab.pipeline and `sma-lab reproduce` read back.

- **Tuning staircase** (``TUNING_LEVELS``, ``TUNING_STEP_S``): other levels than Table 5's
  (80 -> 100 -> 135 -> 105 -> 145 -> 95 N/m in the paper's model range, up and down steps of
  several sizes), scaled into each plant's identified range like Table 5's
  (sma_lab.pipeline.scaled_levels), 40 s per level like the scored staircase (with 20 s levels
  the score was the steps' first seconds: it could not see an oscillation that grows over a
  level, which Table 5's limit-cycle metric reads in a level's last 10 s); four other seeds
  (``TUNING_SEEDS``, and the sweep hashes them with the point, so the noise is not that of the
  scored seeds 0, 1, ...): with two, neighbouring points of a grid differed by a few tenths of a
  N/m that no trend explained (docs/control_scores.md).
- **Objective**, the same for every controller (sma_lab.sweep.tv_score): mean step RMSE [N/m]
  + ``TV_COST`` x mean step input total variation / u_max (+ ``LC_COST`` x mean step limit-cycle
  amplitude [N/m], sma_lab.metrics.limit_cycle_pp; 0 in the protocol). TV_COST = 0.01 N/m per
  input range: the rig's chattering first EKF-MPC (total variation 111 A^2 per step) pays
  1.1 N/m, a PI's 22 A^2 pays 0.22 N/m; smooth inputs win where the RMSE is within a few tenths.
  Both prices are options of `sma-lab tune` (--tv-cost, --lc-cost). TV_COST 0.3 with LC_COST 1
  (a hunt costs its own amplitude) was run on the three rigs: the input variation came within
  1.5x the PI's on every level of every rig, but the chosen EKF-MPCs hunted on Table 5 (the
  default rig, the thick wire, the slow sensor: 3, 1 and 10 of 50 seed-levels, on 90 -> 110, on
  150 -> 120 and on the first, 10 N/m step) and on their tuning staircase hardly at all (0.05-0.15
  N/m mean): a hunt is an event of one seed-level in ten or twenty, mostly on or just after a
  10 N/m step, which the tuning staircase has not (docs/control_scores.md, "Pricing the limit cycle").
- **Screening round** (``screen``, ``passes``, ``pick``; on by default and in the stored
  tunings, ``--no-screen`` leaves it out): every candidate (each EKF-MPC structure's chosen
  point, the PI's and the feedforward's) run on ``SCREEN_LEVELS`` (the range scanned up and down
  in 4 N/m steps) on ``SCREEN_SEEDS``; the best one whose limit cycle stays within ``LC_LIMIT`` on
  every seed-level and whose input variation over the scan within ``TV_RATIO_LIMIT`` x the PI's is
  kept (all are candidates if none passes).
- **Search spaces** (``spaces``, the one place they are defined): each knob an ``Axis``, a
  geometric grid around a start (the PI's start is the Ziegler-Nichols PI rule, ZN_RULES["pi"],
  on the plant's relay experiment). Coarse grid (the product of the axes), then, while the best
  point lies on the edge of what was tried along an axis (and not on a hard bound), two more
  values beyond it along that axis (each extension reported), then a refinement: the
  geometric midpoints on either side of the best along every axis. The EKF-MPC's structures
  (``MPC_STRUCTURES``: its cost with the steady-state target, without and with the tail after
  the horizon, the tail with the control horizon Nc = 3 or the paper's 5; ``structures_for``
  adds each again with the model smoothed to its filter's operator noise where that differs from
  the model's own, in paper mode) are each searched so; each one's chosen point is then run on
  four more seeds (``CONFIRM_SEEDS``, ``confirm``) and screened, and the structure with the
  lowest mean score over all eight seeds among those that pass the screen kept (each one's
  search, confirmation and screen stored under "structures").
- **Runs** go through sma_lab.sweep.tuning_table (a dask LocalCluster with --workers N, or serial;
  common random numbers across settings).
- **Stored** as strict JSON in sma_lab/data/tuning/<plant>.json with the command that
  regenerates it, the staircase, the seeds, every point tried, the chosen point, its score, the
  extensions and the versions (``store``, ``load_stored``, ``stored_for``).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from pathlib import Path

TUNING_LEVELS = (80.0, 100.0, 135.0, 105.0, 145.0, 95.0)  # [N/m] in the paper's model range
TUNING_STEP_S = 40.0  # [s] per level, as Table 5's
TUNING_SEEDS = (101, 102, 103, 104)  # sweep seeds of the tuning runs (Table 5 is scored on seeds 0, 1, ...)
# The EKF-MPC's structures are picked after a confirmation round: each structure's chosen point run
# again on these seeds (still not Table 5's), the lowest mean score over all eight seeds kept. The
# minimum of several searches on four noisy seeds is biased towards whichever got lucky seeds: the
# structures' scores differ by less than their intervals (docs/control_scores.md).
CONFIRM_SEEDS = (105, 106, 107, 108)
# The screening round (`sma-lab tune`, on by default and in the stored tunings): every candidate (each
# EKF-MPC structure's chosen point; the PI's and the feedforward's one) run on a scan of the range,
# 80 -> 152 N/m and back in 4 N/m steps (paper range, 40 s levels), on two seeds. A candidate passes
# if its limit cycle stays within LC_LIMIT on every seed-level and its input variation over the scan
# within TV_RATIO_LIMIT x the PI's there: the limit-cycle goal at every level of the range
# rather than at Table 5's five, and its input-variation point over the whole scan. The best-scoring
# candidate that passes is kept (all are candidates if none does). Small steps are where the
# EKF-MPCs without the steady-state target hunted (1-26 of 36 levels), and a staircase stepping like
# Table 5 at levels 2-4 N/m off its own missed the thick wire's hunt at 90 N/m, which it shows on
# every seed (docs/control_scores.md, "A steady-state target").
SCREEN_LEVELS = tuple(80.0 + 4.0 * i for i in range(19)) + tuple(148.0 - 4.0 * i for i in range(18))  # [N/m]
SCREEN_SEEDS = TUNING_SEEDS[:2]  # a hunt on a small step is a property of the level, seen on most seeds
LC_LIMIT = 1.0  # [N/m] peak-to-peak on every level (the comparison's goal)
TV_RATIO_LIMIT = 1.5  # [-] input total variation over the scan against the PI's (the goal: 1.5 per level)
TV_COST = 0.01  # [N/m] per input range u_max of mean step input total variation
LC_COST = 0.0  # [N/m] per N/m of mean step limit-cycle amplitude (peak-to-peak)
MAX_EXTEND = 3  # rounds of edge extension per controller
CONTROLLERS = ("PID", "Feedforward", "EKF-MPC")
TUNING_DIR = Path(__file__).parent / "data" / "tuning"


@dataclass(frozen=True)
class Axis:
    """One knob's search range: a geometric grid ``start x ratio^i`` for i in -below..above.

    Parameters
    ----------
    start : float
        The centre (e.g. the ZN-PI gain) [the knob's unit].
    ratio : float
        The grid's ratio between neighbours (> 1).
    below, above : int
        Grid points below and above the start.
    lo, hi : float
        Hard bounds of the knob (the search never goes past them).
    integer : bool
        Round to integers (horizons).
    """

    start: float
    ratio: float = 2.0
    below: int = 2
    above: int = 2
    lo: float = 0.0
    hi: float = math.inf
    integer: bool = False

    def fix(self, v: float) -> float:
        """v within the bounds (and rounded for an integer knob)."""
        v = min(max(float(v), self.lo), self.hi)
        return int(round(v)) if self.integer else v

    def grid(self) -> list:
        """The coarse grid's values, ascending and distinct."""
        return sorted({self.fix(self.start * self.ratio ** i) for i in range(-self.below, self.above + 1)})


def pi_start(setup) -> dict:
    """The PI's start: ZN_RULES["pi"] on the plant's relay experiment (as the kit's tune_pid runs it).

    Parameters
    ----------
    setup : sma_lab.pipeline.Setup
        The plant's set-up.

    Returns
    -------
    dict
        {"Ku" [A^2 per N/m], "Pu" [s], "Kp" [A^2 per N/m], "Ti" [s]}.
    """
    from .control.tuning import (
        RELAY_D,
        RELAY_H_NOISE,
        RELAY_U_BIAS,
        RELAY_Y_SET,
        relay_experiment,
        ziegler_nichols,
    )
    from .pipeline import scaled_levels

    plant = setup.plant_factory()
    y_set = scaled_levels((setup.limits.y_min, setup.limits.y_max), (RELAY_Y_SET,))[0]
    u_max = plant.limits.u_max
    relay = relay_experiment(plant, y_set, RELAY_U_BIAS * u_max, RELAY_D * u_max,
                             RELAY_H_NOISE * plant.sensors.y_std)
    zn = ziegler_nichols(relay.Ku, relay.Pu, "pi")
    return {"Ku": relay.Ku, "Pu": relay.Pu, "Kp": zn.Kp, "Ti": zn.Ti}


# The MPC's knobs, by preference: the first group whose knobs the sweep registers is searched
# (sma_lab.sweep.KINDS["closed_loop"]), each around the knob's registered default, so the protocol
# follows whichever EKF-MPC the kit has (its R is the increment weight, normalised by the input range
# in the offset-free EKF-MPC). Each entry: Axis's arguments after the start (ratio, below, above[,
# lo, hi, integer]). One knob: the control horizon Nc as a second one (3, 6, 12 around R's grid)
# was tried and left the search path-dependent, its choice worse than the one-knob search's on the
# thick wire (docs/control_scores.md), so Nc is a structure below (two values, each searched over
# R); Np and the disturbance noise stay at the pipeline's defaults (Np 30 with the tail, searched
# on every plant, would be taken in paper mode and on the slow sensor, and on Table 5 gained 0.04
# N/m in one and lost 0.03 and the input-variation point in the other, at 1.4x the solve time;
# paper mode's q_d moved Table 5 within the seeds' spread: docs/control_scores.md, "A longer
# horizon" and "Paper mode: the output disturbance's noise").
MPC_AXES = (
    {"R": (math.sqrt(10.0), 1, 2)},
)
# The hold term's weight (MPCSettings.hold_weight, normalised like R; a structure until 12-24, below).
# A tie-breaker must not outweigh an error the loop should correct: crossing a dead zone can take half
# the input range held, and that must cost less than a 0.3 N/m error (the steady-error goal) over the
# horizon, Q Np (0.3 / y_span)^2 = 15 (0.3 / 74)^2 = 2.5e-4: hold_weight x (1/2)^2 <= 2.5e-4, so
# hold_weight <= 1e-3. At 0.1 it held the thick wire 1.2 N/m off a level and slowed the default
# rig's climb to its saturated top (docs/control_scores.md, "A hold term"). The bound is a static
# argument (at a steady state of the model the held input is the holding one and the term is zero);
# 1e-2 and 1e-1 were searched as three more structures on the rigs, the protocol would have kept
# 1e-2 with Nc = 5 on the default rig by 0.013 N/m, and on Table 5 that traded the steady-error and
# input-variation points for the limit cycles (docs/control_scores.md, "Heavier hold terms").
HOLD_WEIGHT = 1e-3
# The target's weight in the structures (MPCSettings.target_weight, normalised like R). Set, not
# tuned, on the thick wire's first levels from a cold spring (seed 101, before any scoring): at 0.1
# a 4 N/m step from cold is made within its level, and on the scan of the range (SCREEN_LEVELS) no
# level of the default rig or of the thick wire hunts (docs/control_scores.md, "A steady-state
# target"). It is a pull towards where the input must end, so it only needs to outweigh a
# finite horizon's kept error; R, searched, sets how fast the plan goes there.
TARGET_WEIGHT = 0.1
# The EKF-MPC's structures, each searched over MPC_AXES, screened (screen), the best after the
# confirmation round and the screen kept: the cost with the steady-state target, without and with
# its tail after the horizon (MPCSettings.tail_tau, in thermal time constants; 3 covers 95 % of the
# transient), the tail with the pipeline's control horizon Nc = 3 and with the paper's Nc = 5. The
# tail prices how long the held input takes to reach the reference, which a 1.5 s horizon cannot
# see from below a transformation band, with the model's long-run prediction, so it helps where
# that prediction is good and can hurt where it is not (the protocol keeps it for paper mode and
# the slow sensor, not for the default rig and the thick wire); five moves shape a step more finely
# than three, at a slower solve. A choice per plant, made by the same search, confirmation and
# screen for every plant.
# The structures without the target were tried by the protocol until 12-24 (the tail or not, Nc 3
# or 5, the hold term, a heavy steady-state weight Q_terminal 300 or 3000: eight): on the scan
# every one hunted on 1 to 26 of its 36 levels at its chosen point, where no PI did, because a
# small step that needs a large input change cost more to make than to keep; the hold term and the
# steady-state weight were two earlier answers to that cause, the target answers it where it
# arises (docs/control_scores.md, "A steady-state target").
MPC_STRUCTURES = ({"tail_tau": 0.0, "target_weight": TARGET_WEIGHT},
                  {"tail_tau": 3.0, "target_weight": TARGET_WEIGHT},
                  {"tail_tau": 3.0, "Nc": 5, "target_weight": TARGET_WEIGHT})
# Each structure again with the controller's model smoothed to the noise its filter gives the
# operators (the sweep knob eps = models.hysteresis.matched_eps of that std), where that smoothing is
# more than MATCHED_EPS_MIN_RATIO x the model's own. Why: an operator shaken by process noise is a
# random walk reflected at the clip the temperature holds it at, so the noisy plant's mean leaves
# the clip where the model as fitted keeps it (paper mode, held inputs: 103.8 -> 118.9 N/m after
# 40 s against the model's 103.8), and a certainty-equivalent plan from that model under-predicts
# the drift it must correct; the SGPI smoothed so follows the mean (1.00 N/m RMS against 6.55).
# Paper mode's filter assumes the paper's 0.01 per sample (eps 0.0113, 11x the model's 1e-3); the
# rigs' filters a tenth of it (eps 1.13e-3, the model's own within 13 %), where the structures
# would repeat the ones above (docs/control_scores.md, "The model smoothed to its filter's noise").
MATCHED_EPS_MIN_RATIO = 2.0
# Not a structure: the power term (MPCSettings.input_weight). Searched as two more structures on
# 12-23 it was kept for paper mode and the slow sensor, and on the slow sensor's Table 5 it left a
# ~1 N/m steady error (0.98-1.06): a cost on the input moves the loop's steady state off the reference
# wherever the model puts the stiffness's sensitivity to the input near zero, which an identified
# model does at the wrong temperature (docs/control_scores.md, "A power term").
# Not a structure either: the filter's operator noise (the sweep knob q_w_scale, 0.3 or 1 against
# the rig's 0.1). Searched on the rigs it won the default rig's tuning by 0.02 N/m, well inside the
# scores' spread, and on Table 5 it moved the 150 -> 120 N/m hunt from two seeds to another one
# (7.2 N/m) instead of removing it; the hunt itself appears or not with a 1e-8 change of the
# identified model (docs/control_scores.md, "The filter's operator noise").
# Nor the solver's tolerance (the sweep knob tol, MPCSettings.tol): every stored tuning was made at
# 1e-6, where most warm-started solves stop after one iteration. Searched on every plant with 1e-8
# (solved to the end) the protocol picked the stored point in paper mode and other weights on the
# rigs, and on Table 5 no rig gained without losing an acceptance point: the default rig and the
# thick wire met the input-variation point and hunted on more levels (the thick wire 1.29 N/m on
# the seeds' mean of one level), the slow sensor drew level with the PI and varied its input 3.35x
# the PI's on its last level (docs/control_scores.md, "The solver's tolerance" and "The protocol
# at tol 1e-8").
# Nor a linear move price (the sweep knob move_l1, MPCSettings.move_l1), the dead band stated in
# the cost: on the default rig's tuning staircase it scored 4.84 against 3.93, slowing three of its
# five transients (docs/control_scores.md, "A linear move price").


def mpc_structures(model_eps: float, q_w: float) -> tuple:
    """The EKF-MPC's structures on a plant: MPC_STRUCTURES, then each with its model smoothed to
    its filter's operator noise where that is more than MATCHED_EPS_MIN_RATIO x the model's eps.

    Parameters
    ----------
    model_eps : float
        The SGPI smoothing of the controller's model [operator units].
    q_w : float
        The std of the operators' process noise that the controller's filter assumes, per sample
        [operator units] (0: none).

    Returns
    -------
    tuple of dict
        The structures, each the knobs it fixes.
    """
    from .models.hysteresis import matched_eps

    if q_w <= 0:
        return MPC_STRUCTURES
    eps = matched_eps(q_w)
    if eps <= MATCHED_EPS_MIN_RATIO * model_eps:
        return MPC_STRUCTURES
    return MPC_STRUCTURES + tuple({**st, "eps": eps} for st in MPC_STRUCTURES)


def structures_for(setup) -> tuple:
    """mpc_structures of a set-up: its model's eps and its EKF-MPC's operator noise.

    Parameters
    ----------
    setup : sma_lab.pipeline.Setup
        The plant's set-up.

    Returns
    -------
    tuple of dict
        The structures.
    """
    from .pipeline import mpc_defaults

    q_w = math.sqrt(float(setup.noise.Q[1, 1])) * mpc_defaults(setup)["q_w_scale"]
    return mpc_structures(setup.preset.eps, q_w)


def spaces(setup, quick: bool = False) -> dict:
    """The search spaces of every controller on a plant (module docstring): the one place.

    Parameters
    ----------
    setup : sma_lab.pipeline.Setup
        The plant (the PI's start comes from its relay experiment).
    quick : bool
        At most one grid point on either side of each knob's start (a smoke run).

    Returns
    -------
    dict
        {controller: {knob: Axis}} and "_pi_start": pi_start(setup).
    """
    from .sweep import KINDS

    knobs = KINDS["closed_loop"].knobs
    start = pi_start(setup)
    out = {"PID": {"Kp": Axis(start["Kp"], 2.0, 2, 1), "Ti": Axis(start["Ti"], 2.0, 1, 2)},
           "Feedforward": {"ff_trim_kp": Axis(1.0, 2.0, 2, 1), "ff_tau_m": Axis(1.0, 2.0, 1, 1)},
           "EKF-MPC": {k: Axis(float(knobs[k].default), *spec)
                       for k, spec in next(g for g in MPC_AXES if all(k in knobs for k in g)).items()}}
    if quick:
        out = {c: {k: Axis(a.start, a.ratio, min(a.below, 1), min(a.above, 1), a.lo, a.hi, a.integer)
                   for k, a in sp.items()} for c, sp in out.items()}
    out["_pi_start"] = start
    return out


def tuning_scenario(setup, step_s: float = TUNING_STEP_S, levels=TUNING_LEVELS):
    """The tuning staircase (or the screening round's, levels=SCREEN_LEVELS) in a set-up's range.

    Parameters
    ----------
    setup : sma_lab.pipeline.Setup
        The set-up (its identified output range).
    step_s : float
        Seconds per level [s].
    levels : sequence of float
        The levels in the paper's model range [N/m] (default TUNING_LEVELS).

    Returns
    -------
    sma_lab.loop.Scenario
        The levels scaled into the plant's range.
    """
    from .loop import Scenario
    from .pipeline import scaled_levels

    return Scenario(levels=scaled_levels((setup.limits.y_min, setup.limits.y_max), levels),
                    step_s=step_s, Ts=setup.preset.thermal.Ts)


def feedforward_options(p: dict, sensors) -> dict:
    """The feedforward's keyword arguments for its tuned knobs (defaults: the controller's own).

    Parameters
    ----------
    p : dict
        Knobs ff_trim_kp [degC per N/m] and ff_tau_m [s] (either may be missing).
    sensors : sma_lab.plants.base.SensorSpec
        The instruments (the MRAC's dead zone is two thermocouple noise stds, as by default).

    Returns
    -------
    dict
        {"trim": PIDGains, "mrac": MRACSettings}.
    """
    from .control.feedforward import DEFAULT_TRIM, MRACSettings
    from .control.pid import PIDGains

    trim = PIDGains(Kp=float(p.get("ff_trim_kp", DEFAULT_TRIM.Kp)), Ti=DEFAULT_TRIM.Ti, Td=DEFAULT_TRIM.Td)
    mrac = MRACSettings(tau_m=float(p.get("ff_tau_m", MRACSettings.tau_m)), dead_zone=2.0 * sensors.T_std)
    return {"trim": trim, "mrac": mrac}


# --- the plants ---------------------------------------------------------------------------------------
def rig_knobs(params) -> dict:
    """The sweep's knobs of a rig: plant 'rig' and rig.<field> for every field off the default."""
    from dataclasses import fields

    from .plants.rig import DEFAULT_RIG

    out = {"plant": "rig"}
    for f in fields(params):
        v = getattr(params, f.name)
        if v is not None and v != getattr(DEFAULT_RIG, f.name):
            out[f"rig.{f.name}"] = v
    return out


def setup_for(params):
    """The pipeline's set-up of a plant: paper mode for None, else the rig of these RigParams."""
    from . import pipeline

    return pipeline.paper_setup() if params is None else pipeline.rig_setup(params)


# --- the search -------------------------------------------------------------------------------------
def _num(v):
    """A float, or None for NaN (an interval of one seed): strict JSON."""
    v = float(v)
    return v if math.isfinite(v) else None


def _order(r: dict) -> float:
    return math.inf if r["score_mean"] is None else r["score_mean"]


def _key(point: dict, names) -> tuple:
    return tuple(round(float(point[k]), 12) for k in names)


def search(controller: str, axes: dict, fixed: dict, seeds, score, run_kwargs: dict, refine: bool = True,
           max_extend: int = MAX_EXTEND, log=print, cache=None) -> dict:
    """Coarse grid, edge extension, refinement of one controller (module docstring).

    Parameters
    ----------
    controller : str
        The controller.
    axes : dict
        {knob: Axis}.
    fixed : dict
        The plant and scenario knobs of the sweep.
    seeds : sequence of int
        The tuning seeds.
    score : callable
        score(table) -> Series (sma_lab.sweep.tv_score).
    run_kwargs : dict
        For sma_lab.sweep.tuning_table (serial / client, progress, log).
    refine : bool
        Refine around the best after the edges.
    max_extend : int
        Rounds of edge extension at most.
    log : callable
        Progress lines.
    cache : str or pathlib.Path, optional
        A folder where every sweep of the search keeps its points (a rerun of the same code
        computes only the missing ones; each sweep's folder is keyed by its grid and by the
        package's source digest, sma_lab._cache.source_digest, so an edited kit computes afresh).

    Returns
    -------
    dict
        {"chosen": {knob: value}, "score", "score_ci95" (the chosen point's 95 % interval over the
        seeds), "rmse", "input_tv", "limit_cycle_pp" (the chosen point's means over the seeds [N/m,
        A^2, N/m]), "points": every point tried,
        "extended": [{"knob", "direction", "values"}], "on_edge": knobs still on an edge,
        "axes": the coarse grids}.
    """
    from .sweep import tuning_table

    names = list(axes)
    done: dict = {}

    def run(space: dict):
        todo = [p for p in itertools.product(*(space[k] for k in names))
                if _key(dict(zip(names, p, strict=True)), names) not in done]
        if not todo:
            return
        space = {k: sorted({p[i] for p in todo}) for i, k in enumerate(names)}
        kw = dict(run_kwargs)
        if cache is not None:
            from ._cache import source_digest
            from .sweep import _digest, tuning_grid

            # keyed by the code too: a sweep folder of the same grid made by another version of
            # the kit (an edited controller) would otherwise hand back its old scores
            key = {"grid": tuning_grid(controller, space, fixed, list(seeds)), "code": source_digest()}
            kw["out"] = Path(cache) / _digest(key)[:16]
        tab = tuning_table(controller, space, fixed, list(seeds), score=score, **kw)
        if len(tab) and not (tab["n"] > 0).any():
            pts = tab.attrs.get("points")
            err = "" if pts is None or "error" not in pts else str(pts["error"].iloc[0])
            log(f"  {controller}: every run of {len(tab)} point(s) failed ({err[:200]}); they are left out")
        for row in tab.to_dict("records"):
            cols = ("score_mean", "score_ci_low", "score_ci_high", "rmse_mean", "input_tv_mean",
                    "limit_cycle_pp_mean")
            done[_key(row, names)] = {**{k: axes[k].fix(row[k]) for k in names},
                                      **{c: _num(row[c]) for c in cols if c in row},
                                      "n": int(row["n"]), "errors": int(row["errors"])}

    def best():
        ok = [r for r in done.values() if r["n"] > 0 and r["score_mean"] is not None]
        if not ok:
            raise RuntimeError(f"tuning {controller}: every point failed")
        return min(ok, key=lambda r: r["score_mean"])

    run({k: ax.grid() for k, ax in axes.items()})
    extended = []
    for _ in range(max_extend):
        b = best()
        moved = False
        for k, ax in axes.items():
            tried = sorted({r[k] for r in done.values()})
            for direction, edge, sign in (("down", tried[0], -1), ("up", tried[-1], 1)):
                if b[k] != edge:
                    continue
                new = sorted({ax.fix(edge * ax.ratio ** (sign * i)) for i in (1, 2)} - {edge})
                if not new:
                    continue  # on a hard bound: reported as on_edge below
                log(f"  {controller}: best {k} = {edge:.4g} on the {direction} edge; extending to "
                    f"{', '.join(f'{v:.4g}' for v in new)}")
                extended.append({"knob": k, "direction": direction, "values": new})
                run({**{j: [b[j]] for j in names}, k: new})
                moved = True
        if not moved:
            break
    if refine:
        b = best()
        for k, ax in axes.items():
            mids = sorted({ax.fix(b[k] * ax.ratio ** s) for s in (-0.5, 0.5)} - {b[k]})
            if mids:
                run({**{j: [b[j]] for j in names}, k: mids})
    b = best()
    on_edge = []
    for k in names:
        tried = sorted({r[k] for r in done.values()})
        if b[k] in (tried[0], tried[-1]) and len(tried) > 1:
            on_edge.append(k)
    return {"chosen": {k: b[k] for k in names}, "score": b["score_mean"], "rmse": b.get("rmse_mean"),
            "input_tv": b.get("input_tv_mean"), "limit_cycle_pp": b.get("limit_cycle_pp_mean"),
            "score_ci95": [b["score_ci_low"], b["score_ci_high"]],
            "points": sorted(done.values(), key=_order), "extended": extended,
            "on_edge": on_edge, "axes": {k: ax.grid() for k, ax in axes.items()}}


def confirm(controller: str, tried: list, fixed: dict, seeds, score, run_kwargs: dict, log=print) -> None:
    """The confirmation round of a controller's structures (CONFIRM_SEEDS): each one's score over all
    seeds, by which pick keeps one.

    Parameters
    ----------
    controller : str
        The controller.
    tried : list of dict
        One entry per structure searched ({"structure", "chosen", "score", ...}); each gains
        "confirm_score" (its chosen point's mean score on CONFIRM_SEEDS [N/m]) and "score_all"
        (the mean over the search's seeds and CONFIRM_SEEDS [N/m]).
    fixed : dict
        The plant and scenario knobs of the search.
    seeds : sequence of int
        The search's seeds.
    score : callable
        The tuning score (sma_lab.sweep.tv_score).
    run_kwargs : dict
        For sma_lab.sweep.tuning_table.
    log : callable
        Progress lines.
    """
    for t in tried:
        row = _run_chosen(controller, t, fixed, CONFIRM_SEEDS, run_kwargs, score).iloc[0]
        n = int(row["n"])
        t["confirm_score"] = _num(row["score_mean"]) if n else None
        t["score_all"] = (t["score"] if not n else
                          (t["score"] * len(seeds) + t["confirm_score"] * n) / (len(seeds) + n))
        log(f"  {controller} {t['structure']}: confirmation {t['confirm_score']}, over all seeds "
            f"{t['score_all']:.4g}")


def screen(controller: str, candidates: list, fixed: dict, seeds, run_kwargs: dict, log=print) -> None:
    """The screening round: each candidate's chosen point on the screening staircase (SCREEN_LEVELS).

    Parameters
    ----------
    controller : str
        The controller.
    candidates : list of dict
        {"structure", "chosen", ...} each; each gains "screen": {"runs" (runs made), "n" (runs that
        ended),
        "lc_worst" (the worst seed-level limit cycle [N/m]), "levels_over" (seed-levels over
        LC_LIMIT), "input_tv_levels" (each level's mean input total variation over the runs [A^2]),
        "rmse_mean" [N/m]}, the numbers None if every run failed.
    fixed : dict
        The plant and scenario knobs of the search (its staircase is replaced by the screening one).
    seeds : sequence of int
        The round's seeds (SCREEN_SEEDS).
    run_kwargs : dict
        For sma_lab.sweep.tuning_table.
    log : callable
        Progress lines.
    """
    import numpy as np

    for t in candidates:
        pts = _run_chosen(controller, t, {**fixed, "staircase": "screen"}, seeds, run_kwargs).attrs["points"]
        ok = pts[pts["status"] == "ok"] if "status" in pts else pts.iloc[:0]
        steps = range(1, len(SCREEN_LEVELS))  # the runs' per-level columns (sweep: closed_loop)
        lc = ok[[f"limit_cycle_pp_step{j}" for j in steps]].to_numpy(float) if len(ok) else None
        tv = ok[[f"input_tv_step{j}" for j in steps]].to_numpy(float) if len(ok) else None
        t["screen"] = {"runs": len(pts), "n": len(ok),
                       "lc_worst": None if lc is None else _num(lc.max()),
                       "levels_over": None if lc is None else int(np.sum(lc > LC_LIMIT)),
                       "input_tv_levels": None if tv is None else [_num(v) for v in tv.mean(axis=0)],
                       "rmse_mean": None if lc is None else _num(ok["rmse"].mean())}
        h = t["screen"]
        if h["lc_worst"] is None:
            log(f"  {controller} {t['structure'] or ''}: screening round, no run completed")
            continue
        tv_sum = sum(v or 0.0 for v in h["input_tv_levels"])
        log(f"  {controller} {t['structure'] or ''}: screening round, worst limit cycle {h['lc_worst']:.3g} "
            f"N/m ({h['levels_over']} seed-levels over {LC_LIMIT:g}), input variation over the scan "
            f"{tv_sum:.4g}")


def _run_chosen(controller: str, t: dict, fixed: dict, seeds, run_kwargs: dict, score=None):
    """A candidate's chosen point ({"structure", "chosen"}) on seeds: sma_lab.sweep.tuning_table's
    one-row table (the structure's knobs fixed, the searched ones a one-value space)."""
    from .sweep import tuning_table

    space = {k: [v] for k, v in t["chosen"].items() if k not in t["structure"]}
    return tuning_table(controller, space, {**fixed, **t["structure"]}, list(seeds), score=score,
                        **run_kwargs)


def passes(candidate: dict, tv_ref=None) -> bool:
    """Whether a screened candidate meets the round's two points.

    Parameters
    ----------
    candidate : dict
        With "screen" (screen).
    tv_ref : sequence of float, optional
        The PI's input variation per level on the same round [A^2] (None: that point not checked).

    Returns
    -------
    bool
        Every run ended, the worst seed-level limit cycle <= LC_LIMIT and (with tv_ref) the input
        variation over the whole scan <= TV_RATIO_LIMIT x the PI's: over its 36 small steps, where
        a PI's variation per level is mostly its noise, a per-level ratio would judge the noise.
    """
    h = candidate.get("screen") or {}
    if h.get("lc_worst") is None or h["lc_worst"] > LC_LIMIT:
        return False
    if h.get("n") is not None and h.get("runs") is not None and h["n"] < h["runs"]:
        return False  # a failed run may have hunted: the round cannot vouch for it
    if tv_ref is None:
        return True
    tv = h.get("input_tv_levels")
    if tv is None or any(v is None for v in tv) or any(v is None for v in tv_ref):
        return False
    return sum(tv) <= TV_RATIO_LIMIT * sum(tv_ref)


def pick(candidates: list, screened: bool = False, tv_ref=None) -> int:
    """The candidate kept: the lowest score over all seeds ("score_all", else "score"), among those that
    pass the screening round (passes) if it ran and any does, else among all of them.

    Parameters
    ----------
    candidates : list of dict
        {"score", optional "score_all", optional "screen"} each.
    screened : bool
        Whether the screening round ran.
    tv_ref : sequence of float, optional
        The PI's input variation per level on the round [A^2] (passes).

    Returns
    -------
    int
        The index kept.
    """
    def order(i):
        t = candidates[i]
        s = t.get("score_all", t["score"])
        return math.inf if s is None else s

    ok = [i for i, t in enumerate(candidates) if passes(t, tv_ref)] if screened else []
    return min(ok or range(len(candidates)), key=order)


def tune(plant: str = "paper", params=None, out=None, workers: int | None = None, quick: bool = False,
         controllers=CONTROLLERS, keep_others: bool = True, command: str | None = None,
         regenerate: str | None = None, cache=None, tv_cost: float | None = None,
         lc_cost: float | None = None, screen_round: bool = True, force: bool = False,
         log=print) -> dict:
    """Tune every controller on one plant by the protocol and store the result.

    Parameters
    ----------
    plant : str
        'paper', 'rig' or a name for the RigParams given in params (the stored file's stem).
    params : sma_lab.plants.rig.RigParams, optional
        The rig (default the default rig for 'rig'; ignored for 'paper').
    out : str or pathlib.Path, optional
        The JSON file (default ``default_out(plant, quick)``: the package's stored tuning for a
        full run, a file in the current folder for a quick one).
    workers : int, optional
        LocalCluster workers (None or 1: serial, in this process).
    quick : bool
        10 s levels, one seed, a narrower grid, no refinement (a smoke run; said so in the JSON).
    controllers : sequence of str
        The controllers tuned.
    keep_others : bool
        Keep the other controllers' results of an existing file made for the same plant (each
        records its own command and versions).
    command : str, optional
        The command line of this run (recorded with each controller it tuned).
    regenerate : str, optional
        The command that regenerates the whole file (default ``sma-lab tune --plant <plant>``).
    cache : str or pathlib.Path, optional
        Keep every sweep's points there (search): an interrupted tuning resumes.
    tv_cost : float, optional
        The objective's price of input variation [N/m per input range of mean step total
        variation] (default TV_COST, the protocol's; recorded under "objective").
    lc_cost : float, optional
        The objective's price of limit cycles [N/m per N/m of mean step limit-cycle amplitude]
        (default LC_COST, the protocol's; recorded under "objective").
    screen_round : bool
        Run the screening round (screen on SCREEN_SEEDS, pick; recorded under "screen" in the
        document and in each candidate; default on, as in the stored tunings).
    force : bool
        Replace an existing ``out`` that is not a tuning of this plant, run length and objective
        (without it such a file is refused before any run, so nothing saved there is lost).
    log : callable
        Progress lines.

    Returns
    -------
    dict
        The stored document.
    """
    from . import sweep
    from .plants.rig import DEFAULT_RIG

    t0 = time.perf_counter()
    if plant == "paper":
        params, fixed_plant = None, {"plant": "paper"}
    else:
        params = DEFAULT_RIG if params is None else params
        fixed_plant = rig_knobs(params)
    tv_cost = TV_COST if tv_cost is None else tv_cost
    lc_cost = LC_COST if lc_cost is None else lc_cost
    out = default_out(plant, quick) if out is None else Path(out)
    old = _existing_tuning(out, params, quick, (tv_cost, lc_cost), screen_round, force)  # before any work
    setup = setup_for(params)
    step_s = 10.0 if quick else TUNING_STEP_S
    seeds = TUNING_SEEDS[:1] if quick else TUNING_SEEDS
    screen_seeds = SCREEN_SEEDS[:1] if quick else SCREEN_SEEDS
    own_command = f"sma-lab tune --plant {plant}" + (" --quick" if quick else "") \
        + ("" if screen_round else " --no-screen")
    fixed = {**fixed_plant, "staircase": "tuning", "step_s": step_s}
    sp = spaces(setup, quick)
    score = sweep.tv_score(tv_cost, setup.limits.u_max, lc_cost)  # checks both (finite, >= 0)
    results = {} if old is None or not keep_others else \
        {c: r for c, r in old["controllers"].items() if c not in controllers}
    client = None
    if workers is not None and workers > 1:
        client = sweep.start_cluster(workers)
        run_kwargs = {"client": client, "log": lambda s: None}
    else:
        run_kwargs = {"serial": True, "log": lambda s: None}
    try:
        for c in controllers:
            tc = time.perf_counter()
            structures = structures_for(setup) if c == "EKF-MPC" else ({},)
            tried, runs = [], []
            for st in structures:
                what = ", ".join(f"{k} = {v:g}" for k, v in st.items())
                log(f"tuning {c} on {plant} ({', '.join(sp[c])}{'; ' + what if what else ''})")
                r = search(c, sp[c], {**fixed, **st}, seeds, score, run_kwargs, refine=not quick, log=log,
                           cache=None if cache is None else Path(cache) / plant / c)
                r["chosen"] = {**st, **r["chosen"]}
                runs.append(r)
                if st:
                    tried.append({"structure": st, "chosen": r["chosen"], "score": r["score"],
                                  "score_ci95": r["score_ci95"], "points": r["points"],
                                  "on_edge": r["on_edge"]})
            if len(tried) > 1 and not quick:
                confirm(c, tried, fixed, seeds, score, run_kwargs, log)  # each structure's score_all
            cands = tried or [{"structure": {}, "chosen": r["chosen"], "score": r["score"]} for r in runs]
            if screen_round:
                screen(c, cands, fixed, screen_seeds, run_kwargs, log)
            # the PI is tuned first: its variation on the round is the others' reference
            pi_screen = results.get("PID", {}).get("screen") or {}
            tv_ref = None if c == "PID" else pi_screen.get("input_tv_levels")
            i = pick(cands, screen_round, tv_ref)
            res = runs[i]
            if screen_round:
                res["screen"] = {**cands[i]["screen"], "passed": passes(cands[i], tv_ref),
                                 "tv_reference": tv_ref}
            if tried:
                res["structures"] = tried
            res["wall_s"] = round(time.perf_counter() - tc, 1)
            res["versions"] = sweep.versions()
            log(f"  {c}: chosen {res['chosen']} score {res['score']:.4g} ({res['wall_s']} s)")
            res["command"] = command or own_command
            results[c] = res
    finally:
        if client is not None:
            sweep.stop_cluster(client)
    doc = {"plant": plant, "rig_params": None if params is None else _params_dict(params),
           "command": regenerate or own_command,
           "quick": bool(quick),
           "staircase": {"levels_paper_range": list(TUNING_LEVELS),
                         "levels": list(tuning_scenario(setup, step_s).levels), "step_s": step_s,
                         "Ts": setup.preset.thermal.Ts},
           "seeds": list(seeds),
           "screen": None if not screen_round else {
               "levels_paper_range": list(SCREEN_LEVELS),
               "levels": list(tuning_scenario(setup, step_s, SCREEN_LEVELS).levels),
               "step_s": step_s, "seeds": list(screen_seeds), "lc_limit": LC_LIMIT,
               "tv_ratio_limit": TV_RATIO_LIMIT},
           "objective": {"score": "mean step rmse + tv_cost * mean step input_tv / u_max"
                                  " + lc_cost * mean step limit_cycle_pp",
                         "tv_cost": tv_cost, "lc_cost": lc_cost, "u_max": setup.limits.u_max, "units": "N/m"},
           "pi_start": {"rule": "ZN_RULES['pi']", **{k: float(v) for k, v in sp["_pi_start"].items()}},
           "controllers": results, "wall_s": round(time.perf_counter() - t0, 1),
           "versions": sweep.versions(), "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    doc["controllers"] = {c: results[c] for c in CONTROLLERS if c in results}
    store(doc, out)
    return doc


def _existing_tuning(out: Path, params, quick: bool, prices: tuple, screen_round: bool,
                     force: bool) -> dict | None:
    """The tuning already in ``out`` when it is one of this plant, run length and objective (its
    other controllers are kept), else None; a file that is anything else is refused unless force."""
    from .io import read_json

    if not out.is_file():
        return None
    try:
        old = read_json(out, "tuning")
    except ValueError:  # unreadable or not JSON: not a tuning either
        old = None
    if not isinstance(old, dict) or not isinstance(old.get("controllers"), dict):
        if force:
            return None
        raise ValueError(f"--out {out}: exists and is not a tuning of sma-lab tune; pass --force to "
                         "replace it, or give another --out")
    same = (old.get("rig_params") == (None if params is None else _params_dict(params))
            and bool(old.get("quick")) == bool(quick) and _prices(old) == tuple(prices)
            and bool(old.get("screen")) == bool(screen_round))
    if same:
        return old
    if force:
        return None
    raise ValueError(f"--out {out}: holds the tuning of another plant, run length or objective; pass "
                     "--force to replace it, or give another --out")


def _prices(doc: dict) -> tuple:
    """(tv_cost, lc_cost) of a stored document's objective (a document made before the limit-cycle
    price had none: 0)."""
    obj = doc.get("objective", {})
    return obj.get("tv_cost", TV_COST), obj.get("lc_cost", 0.0)


KIT_RIGS = TUNING_DIR.parent / "rigs"  # the kit's own rig files; their tunings are stored in TUNING_DIR


def default_out(plant: str, quick: bool = False, rig_file=None) -> Path:
    """Where `sma-lab tune` writes its document when no --out is given.

    A full run on the kit's plants (paper, rig, a rig file of sma_lab/data/rigs) regenerates the
    package's stored tuning, sma_lab/data/tuning/<plant>.json. A rig file of one's own gets its
    tuning beside it, ``<stem>.tuning.json`` (where `sma-lab compare --rig` finds it), so that no
    tuning of the package is replaced by one of another rig. A quick run (a smoke run) never
    replaces a stored tuning: ``<plant>.quick.tuning.json``, beside a rig file of one's own, else
    in the current folder.

    Parameters
    ----------
    plant : str
        'paper', 'rig' or a rig file's stem.
    quick : bool
        A --quick run.
    rig_file : str or pathlib.Path, optional
        The rig file the plant was read from.

    Returns
    -------
    pathlib.Path
        The file.
    """
    own = rig_file is not None and Path(rig_file).resolve().parent != KIT_RIGS.resolve()
    if quick:
        return (Path(rig_file).parent if own else Path(".")) / f"{plant}.quick.tuning.json"
    return beside(rig_file) if own else TUNING_DIR / f"{plant}.json"


def beside(rig_file) -> Path:
    """The tuning document of a rig file of one's own: ``<stem>.tuning.json`` in its folder.

    Parameters
    ----------
    rig_file : str or pathlib.Path
        The rig file (RigParams fields as JSON).

    Returns
    -------
    pathlib.Path
        The file (it may not exist).
    """
    rig_file = Path(rig_file)
    return rig_file.with_name(f"{rig_file.stem}.tuning.json")


def carried_over(doc: dict, setup) -> dict:
    """A plant's tuning carried over to another plant, none of it tuned there.

    The EKF-MPC's knobs (normalised weights, so they carry across rigs) and the feedforward's are
    kept as they are; the PI keeps the same multiples of its Ziegler-Nichols start, taken from the
    new plant's own relay experiment (pi_start).

    Parameters
    ----------
    doc : dict
        The tuning document (load_stored, load_tuning_file).
    setup : sma_lab.pipeline.Setup
        The plant it is carried over to.

    Returns
    -------
    dict
        A tuning document for the new plant ("carried_over_from": the source's path).
    """
    start = pi_start(setup)
    chosen = {c: dict(r["chosen"]) for c, r in doc["controllers"].items()}
    if "PID" in chosen:
        old = doc["pi_start"]
        chosen["PID"] = {"Kp": chosen["PID"]["Kp"] / old["Kp"] * start["Kp"],
                         "Ti": chosen["PID"]["Ti"] / old["Ti"] * start["Ti"]}
    src = doc.get("path", "a tuning document")
    return {"plant": None, "pi_start": {"rule": "ZN_RULES['pi']", **{k: float(v) for k, v in start.items()}},
            "controllers": {c: {"chosen": p} for c, p in chosen.items()}, "carried_over_from": src,
            "command": doc.get("command", "?"), "path": f"{src}, carried over to this plant"}


def load_tuning_file(path, params=None) -> dict:
    """A tuning document from a file (`sma-lab tune --out`), checked against the plant it is for.

    Parameters
    ----------
    path : str or pathlib.Path
        The JSON file.
    params : sma_lab.plants.rig.RigParams, optional
        The rig it must have been made for (None: paper mode).

    Returns
    -------
    dict
        The document, with "path" set to the file. ValueError naming the file otherwise: not JSON,
        not a tuning document, or made for another plant (the differing fields named).
    """
    from .io import read_json

    doc = read_json(path, "tuning file")

    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    ctl = doc.get("controllers") if isinstance(doc, dict) else None
    start = doc.get("pi_start") if isinstance(doc, dict) else None
    ok = (isinstance(ctl, dict) and ctl and isinstance(start, dict)
          and all(number(start.get(k)) and start[k] > 0 for k in ("Ku", "Pu"))
          and all(isinstance(r, dict) and isinstance(r.get("chosen"), dict)
                  and all(number(v) for v in r["chosen"].values()) for r in ctl.values()))
    if not ok:
        raise ValueError(f"{path}: not a tuning document of `sma-lab tune` (it needs 'controllers', each "
                         "with its 'chosen' numbers, and 'pi_start' with Ku and Pu > 0)")
    unknown = sorted(set(ctl) - set(CONTROLLERS))
    if unknown:
        raise ValueError(f"{path}: unknown controller(s) {', '.join(unknown)} "
                         f"(known: {', '.join(CONTROLLERS)})")
    if "PID" in ctl and not all(ctl["PID"]["chosen"].get(k, 0) > 0 for k in ("Kp", "Ti")):
        raise ValueError(f"{path}: the PID's chosen point needs Kp > 0 and Ti > 0")
    if params is None:
        if doc.get("plant") != "paper":
            raise ValueError(f"{path}: made for the plant {doc.get('plant')!r}, not for paper mode")
    else:
        got, want = doc.get("rig_params"), _params_dict(params)
        if not isinstance(got, dict):
            raise ValueError(f"{path}: made for the plant {doc.get('plant')!r}, not for a rig "
                             "(no rig_params)")
        diff = [f"{k} {got.get(k)!r} there, {v!r} here" for k, v in want.items() if got.get(k) != v]
        if diff:
            raise ValueError(f"{path}: made for another rig ({'; '.join(diff[:4])}"
                             + (f"; {len(diff) - 4} more" if len(diff) > 4 else "") + ")")
    return {**doc, "path": str(path)}


def _params_dict(params) -> dict:
    from dataclasses import fields

    return {f.name: getattr(params, f.name) for f in fields(params)}


def store(doc: dict, path) -> Path:
    """Write a tuning document as strict JSON, atomically.

    Parameters
    ----------
    doc : dict
        The document (tune()).
    path : str or pathlib.Path
        The file.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    from .io import atomic_write_text, json_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json_text(doc) + "\n", overwrite=True)
    return path


def load_stored(name: str):
    """A stored tuning of the package (sma_lab/data/tuning/<name>.json), or None.

    A --quick document (a smoke run of the protocol) is not a tuning: None for it too, so no
    caller (stored_for, stored_for_rig, the default rig's tuning carried over) runs one.

    Parameters
    ----------
    name : str
        'paper', 'rig' or a rig file's stem.

    Returns
    -------
    dict or None
        The document, with "path" added.
    """
    import json
    from importlib import resources

    f = resources.files("sma_lab") / "data" / "tuning" / f"{name}.json"
    if not f.is_file():
        return None
    doc = json.loads(f.read_text(encoding="utf-8"))
    if doc.get("quick"):
        return None
    doc["path"] = f"sma_lab/data/tuning/{name}.json"
    return doc


def stored_for(setup):
    """The stored tuning made for a set-up's plant (paper mode, or the rig with equal RigParams; not a
    --quick one), or None.

    Parameters
    ----------
    setup : sma_lab.pipeline.Setup
        The set-up.

    Returns
    -------
    dict or None
        The tuning document (load_stored).
    """
    if setup.mode == "paper":
        return load_stored("paper")
    params = getattr(setup.plant_factory(), "params", None)
    return None if params is None else stored_for_rig(params)


def stored_for_rig(params):
    """The package's stored tuning made for a rig of these RigParams (not a --quick one), or None.

    Parameters
    ----------
    params : sma_lab.plants.rig.RigParams
        The rig.

    Returns
    -------
    dict or None
        The tuning document (load_stored).
    """
    from importlib import resources

    want = _params_dict(params)
    folder = resources.files("sma_lab") / "data" / "tuning"
    if not folder.is_dir():
        return None
    for f in sorted(folder.iterdir(), key=lambda f: f.name):
        if f.name.endswith(".json") and f.name != "paper.json":
            doc = load_stored(f.name[:-5])
            if doc and doc.get("rig_params") == want:
                return doc
    return None
