"""A controller's parameter grid on a plant, scenario and seeds, ranked: what `sma-lab tune` runs
(sma_lab.tuning_protocol).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .._checks import check_choice, check_number
from .analysis import _t_interval
from .kinds import CONTROLLER_CHOICES
from .registry import KINDS
from .run import run_sweep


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
    from ..control.tuning import OVERSHOOT_COST

    return table["rmse"] + OVERSHOOT_COST * table["overshoot_pct"]


def tv_score(tv_cost: float, u_max: float = 1.0, lc_cost: float = 0.0):
    """A tuning score that penalises the input's total variation and the limit cycles
    (sma_lab.tuning_protocol).

    score = mean step RMSE [N/m] + tv_cost x mean step input_tv / u_max + lc_cost x mean step
    limit_cycle_pp [N/m], so a total variation of one full input range per step costs tv_cost N/m
    and a hunt of 1 N/m peak-to-peak at the end of every level costs lc_cost N/m.

    Parameters
    ----------
    tv_cost : float
        The penalty [N/m per input range of total variation per step], >= 0.
    u_max : float
        The plant's input range [A^2].
    lc_cost : float
        The penalty [N/m per N/m of mean step limit-cycle amplitude], >= 0 (0: the RMSE and the
        variation only).

    Returns
    -------
    callable
        score(table) -> pandas.Series (lower is better).
    """
    tv_cost = check_number("tv_cost", tv_cost, nonneg=True)
    u_max = check_number("u_max", u_max, positive=True)
    lc_cost = check_number("lc_cost", lc_cost, nonneg=True)

    def score(table):
        s = table["rmse"] + tv_cost * table["input_tv"] / u_max
        # a zero price adds nothing, not even a NaN of a table without the column
        return s + lc_cost * table["limit_cycle_pp"] if lc_cost else s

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
    # a sweep whose every point failed has no metric columns to score: its rows keep n = 0
    table["score"] = np.where(ok, score(table.where(ok)), np.nan) if ok.any() else np.nan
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
        A header line per kind, then a line per knob (the rig's RigParams fields folded into
        one line).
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
