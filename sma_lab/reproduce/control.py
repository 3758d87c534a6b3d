"""`sma-lab reproduce` section "control": Table 5 in paper mode and on the rig over seeds, the
Oracle row, and Figure 12."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..metrics import DEFAULT_BAND, DEFAULT_SMOOTH_S
from ..pipeline import compare, control_table, oracle_budget, oracle_rows, paper_setup, rig_setup
from ..viz.control import save_figure12

SEEDS_FULL, SEEDS_QUICK = 10, 2  # noise seeds 0..n-1 the Table 5 staircase is scored on


def reproduce_section(out_dir, quick: bool, compiled: bool = False) -> dict:
    """Table 5 in paper mode and on the rig over seeds, the Oracle, Figure 12 (control_figure12_paper.png,
    control_figure12_rig.png, of seed 0) and the MPC's solve times.

    Full: 40 s per level, SEEDS_FULL seeds; quick: 10 s per level, SEEDS_QUICK seeds. Paper mode
    runs Table 5's levels, the rig the same staircase scaled into its identified range. Each
    controller's row holds the mean over the seeds, "rmse_ci95" the t interval of its average
    RMSE; "Oracle" (sma_lab.control.oracle) runs on the first seeds of pipeline.oracle_budget,
    and details.<mode>.oracle gives every controller's distance to it. Controllers use the
    stored tuning of their plant when there is one (details.<mode>.tuning says which).
    mpc_solve_ms and mpc_failures pool the EKF-MPC runs of both plants and all seeds.

    Parameters
    ----------
    out_dir : str or pathlib.Path
        Where the figures go.
    quick : bool
        Shorter levels and fewer seeds for a smoke run.
    compiled : bool
        The MPCs as compiled machine code (MPCSettings.compiled; mpc_settings.compiled records it).

    Returns
    -------
    dict
        The section of results.json.
    """
    import time

    out_dir = Path(out_dir)
    step_s = 10.0 if quick else 40.0
    n_seeds = SEEDS_QUICK if quick else SEEDS_FULL
    o_settings, o_seeds = oracle_budget(quick)
    result, solve, failures, extra, scenarios = {}, [], 0, {}, {}
    for mode, setup in (("paper", paper_setup()), ("rig", rig_setup())):
        t0 = time.perf_counter()
        scenario = setup.scenario(step_s)
        res = compare(setup, scenario, seeds=list(range(n_seeds)), oracle=o_settings,
                      oracle_seeds=min(o_seeds, n_seeds), compiled=compiled)
        result[mode] = control_table(res["metrics"])
        for recs in res["records_by_seed"]:
            rec = recs["EKF-MPC"]
            solve.append(np.asarray(rec.info["solve_time_s"]) * 1e3)
            failures += int(np.sum(~np.asarray(rec.info["success"], dtype=bool)))
        tun = res["pid_tuning"]
        extra[mode] = {"model": setup.source, "pid": {"Ku": tun.Ku, "Pu_s": tun.Pu, "Kp": tun.gains.Kp,
                                                       "Ti_s": tun.gains.Ti, "kp_scale": tun.kp_scale,
                                                       "ti_scale": tun.ti_scale},
                       "tuning": res["tuning_source"],
                       "levels": list(scenario.levels),
                       "wall_s": {n: round(r.wall_s, 3) for n, r in res["records"].items()},
                       "section_wall_s": round(time.perf_counter() - t0, 1),
                       "oracle": oracle_rows(res),
                       "mpc_settings": res["mpc_settings"], "mpc_model_eps": res["mpc_model_eps"],
                       **{k: float(v) for k, v in setup.extra.items()}}
        scenarios[mode] = scenario
        save_figure12(res["records"], out_dir / f"control_figure12_{mode}.png", f"{mode} plant")
    ms = np.concatenate(solve)
    paper_scn = scenarios["paper"]
    return {**result,
            "seeds": n_seeds,
            "oracle": {"seeds": min(o_seeds, n_seeds), "settings": dict(o_settings.__dict__),
                       "note": "per step the best of a piecewise-constant input search with the true state "
                               "and the noise known, from every controller's start state and input; "
                               "never worse than any controller on a step (sma_lab.control.oracle)"},
            "mpc_solve_ms": {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)),
                             "max": float(ms.max())},
            "mpc_failures": failures,
            "scenario": {"levels": list(paper_scn.levels), "step_s": paper_scn.step_s, "Ts": paper_scn.Ts},
            "metrics": {"band": DEFAULT_BAND, "smooth_s": DEFAULT_SMOOTH_S, "signal": "true stiffness"},
            "mpc_settings": extra["paper"]["mpc_settings"],  # paper mode's; each mode's in details
            "details": extra}
