"""MPC time per step: sma_lab's IPOPT MPC vs do-mpc on the identical NLP vs rebuilding the NLP every
step, the real-time-iteration variant beside them, and the whole three-controller Table 5 run.

All MPC peers control the same noise-free paper-mode plant with exact state feedback over the same
reference staircase (20 s per Table 5 level; 10 s and four levels with --quick), so every solver
sees the same sequence of problems (Np = 15, Nc = 5, the default weights and bounds, hard output
bounds for all). Times are per controller call, measured around the call (median, p95, max in ms).
The Table 5 run adds the EKF-MPC's solve times inside the noisy loop.

The do-mpc problem is the same optimisation written in do-mpc's terms: the model is augmented with
the last input u_last (u_last+ = u), so the increment du = u - u_last can carry the weight R, the
increment bounds and the control-horizon hold (du = 0 for stages k >= Nc through a time-varying
flag). Stage cost Q (y - y_ref)^2 + R du^2 over stages 0..Np-1 plus terminal Q (y_Np - y_ref)^2:
the same optimum as sma_lab's cost (the stage-0 output term is a constant).

Compiled rows: the same controllers with the NLP's functions compiled to machine code
(MPCSettings.compiled: CasADi's C built by gcc -O1 once per machine, then loaded from the cache),
and do-mpc's own compiled NLP (do_mpc's MPC.compile_nlp, gcc -O1 as well) beside them. "met"
judges every goal on the interpreted and on the compiled rows.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from ..control.mpc import MPC, MPCProblem, MPCSettings, build_ipopt
from ..control.rti import RTIMPC
from ..loop import Scenario, solve_time_stats
from ..models.statespace import StateSpaceModel
from ..pipeline import compare, paper_setup
from ..plants.paper import PaperPlant


def _stats(ts) -> dict:
    ms = np.asarray(ts) * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "max_ms": float(ms.max()), "steps": int(ms.size)}


def _loop(model, refs, step_fn):
    """Exact-state closed loop on the noise-free model (sma_lab.plants.paper.PaperPlant without
    noise); step_fn(x, u_prev, y_ref) -> u."""
    plant = PaperPlant(model, noise=None)
    u, ts, ys = 0.0, [], []
    for r in refs:
        x = plant.true_state().x
        t0 = time.perf_counter()
        u = step_fn(x, u, r)
        ts.append(time.perf_counter() - t0)
        plant.step(u)
        ys.append(plant.true_state().y)
    ys = np.asarray(ys)
    return ts, float(np.sqrt(np.mean((ys - refs) ** 2)))


def _do_mpc_controller(model: StateSpaceModel, s: MPCSettings, compile_in: str | None = None):
    """do-mpc's controller of the same NLP; compile_in: a folder where do-mpc compiles its NLP
    (MPC.compile_nlp: gcc -O1, as sma_lab's compiled solver)."""
    import casadi as ca

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc

    cm = model.casadi()
    m = do_mpc.model.Model("discrete", "SX")
    x = m.set_variable("_x", "x", (model.nx, 1))
    u_last = m.set_variable("_x", "u_last")
    u = m.set_variable("_u", "u")
    y_ref = m.set_variable("_tvp", "y_ref")
    hold = m.set_variable("_tvp", "hold")
    m.set_rhs("x", cm.F(x, u))
    m.set_rhs("u_last", u)
    y = ca.dot(ca.DM(model.p), x[1:])
    m.set_expression("y", y)
    m.setup()
    # after setup, build the objective and constraints from the model's own symbols
    y, u, u_last = m.aux["y"], m.u["u"], m.x["u_last"]
    y_ref, hold = m.tvp["y_ref"], m.tvp["hold"]
    mpc = do_mpc.controller.MPC(m)
    mpc.settings.n_horizon = s.Np
    mpc.settings.t_step = model.thermal.Ts
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                                "ipopt.max_iter": s.max_iter, "ipopt.tol": s.tol}
    du = u - u_last
    mpc.set_objective(mterm=s.Q * (y - y_ref) ** 2, lterm=s.Q * (y - y_ref) ** 2 + s.R * du**2)
    mpc.bounds["lower", "_u", "u"] = s.u_min
    mpc.bounds["upper", "_u", "u"] = s.u_max
    mpc.set_nl_cons("du_max", du, ub=s.du_max)
    mpc.set_nl_cons("du_min", -du, ub=-s.du_min)
    mpc.set_nl_cons("hold_hi", hold * du, ub=0.0)
    mpc.set_nl_cons("hold_lo", -hold * du, ub=0.0)
    if math.isfinite(s.y_max):
        mpc.set_nl_cons("y_max", y, ub=s.y_max)
    if math.isfinite(s.y_min):
        mpc.set_nl_cons("y_min", -y, ub=-s.y_min)
    tvp = mpc.get_tvp_template()
    state = {"y_ref": 0.0}

    def tvp_fun(_t):
        for k in range(s.Np + 1):
            tvp["_tvp", k, "y_ref"] = state["y_ref"]
            tvp["_tvp", k, "hold"] = 1.0 if k >= s.Nc else 0.0
        return tvp

    mpc.set_tvp_fun(tvp_fun)
    # do-mpc checks its bounds with np.any on casadi values, which casadi 3.8 answers with a FutureWarning;
    # and it warns that rterm is not set: du's weight R is in lterm, through the state u_last (above)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"\ncasadi: a numpy function", category=FutureWarning)
        warnings.filterwarnings("ignore", message="rterm was not set", category=UserWarning)
        mpc.setup()
    if compile_in is not None:  # do-mpc generates and compiles in the working directory
        import contextlib
        import io
        import os

        import do_mpc.optimizer as opt

        if not hasattr(opt, "nlpsol"):  # compile_nlp calls nlpsol without importing it (do-mpc PR #418)
            opt.nlpsol = ca.nlpsol
        here = os.getcwd()
        try:
            os.chdir(compile_in)
            with contextlib.redirect_stdout(io.StringIO()):
                mpc.compile_nlp(overwrite=True)
        finally:
            os.chdir(here)

    def step(x_now, u_prev, r):
        state["y_ref"] = float(r)
        x0 = np.r_[x_now, u_prev].reshape(-1, 1)
        if not step.started:
            mpc.x0 = x0
            mpc.set_initial_guess()
            step.started = True
        return float(np.asarray(mpc.make_step(x0)).ravel()[0])

    step.started = False
    return step


NO_COMPILER = {"skipped": "no C compiler (cc) on PATH"}  # a compiled row on a machine without one


def _compiled_rows(model, s: MPCSettings, refs) -> dict:
    """IPOPT and RTI with the NLP's functions as compiled machine code (MPCSettings.compiled);
    build_s: the controller's construction, the compilation included when the library was not in
    the cache yet (compiled_now)."""
    from .._casadi_compile import compiler, last_compile_s

    if compiler() is None:
        return {k: dict(NO_COMPILER) for k in ("sma_lab_ipopt_compiled", "sma_lab_rti_compiled")}
    out = {}
    for key, cls in (("sma_lab_ipopt_compiled", MPC), ("sma_lab_rti_compiled", RTIMPC)):
        before = last_compile_s()
        t0 = time.perf_counter()
        ctl = cls(model, s.with_(compiled=True))
        build = time.perf_counter() - t0
        ts, rmse = _loop(model, refs, lambda x, u, r, c=ctl: c.solve(x, u, r).u)
        out[key] = {**_stats(ts), "rmse": rmse, "build_s": build,
                    "compiled_now": last_compile_s() != before}
    return out


def _do_mpc_compiled_rows(model, s: MPCSettings, refs, out: dict) -> dict:
    """do-mpc with its NLP compiled (compile_nlp), against sma_lab's compiled IPOPT."""
    import tempfile

    from .._casadi_compile import compiler

    if compiler() is None:
        return {"do_mpc_compiled_make_step": dict(NO_COMPILER)}
    with tempfile.TemporaryDirectory(prefix="sma-lab-do-mpc-") as tmp:
        t0 = time.perf_counter()
        dm = _do_mpc_controller(model, s, compile_in=tmp)
        build = time.perf_counter() - t0
        ts, rmse = _loop(model, refs, dm)
    row = {"do_mpc_compiled_make_step": {**_stats(ts), "rmse": rmse, "build_s": build}}
    if "median_ms" in out.get("sma_lab_ipopt_compiled", {}):
        row["speedup_compiled_vs_do_mpc_compiled"] = (row["do_mpc_compiled_make_step"]["median_ms"]
                                                      / out["sma_lab_ipopt_compiled"]["median_ms"])
    return row


def _table5_compiled(scenario: Scenario, plain: dict) -> dict:
    """The Table 5 run again with the MPCs compiled (MPCSettings.compiled). Their libraries are
    built before the clock starts (the first time on a machine: about a minute; later loaded from
    the cache): table5_run_compiled_prepare_s. same_rmse: every controller's RMSE equals the plain
    run's."""
    from .._casadi_compile import compiler
    from ..pipeline import stored_tuning, tuned_controllers

    if compiler() is None:
        return {"table5_run_compiled_s": dict(NO_COMPILER)}
    setup = paper_setup()
    t0 = time.perf_counter()
    tuned_controllers(setup, stored_tuning(setup), compiled=True)
    prepare = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = compare(setup, scenario, compiled=True)
    wall = time.perf_counter() - t0
    same = all(res["metrics"][n]["average"]["rmse"] == plain["metrics"][n]["average"]["rmse"]
               for n in plain["metrics"])
    st = solve_time_stats(res["records"]["EKF-MPC"])
    return {"table5_run_compiled_s": wall, "table5_run_compiled_prepare_s": prepare,
            "table5_run_compiled_per_controller_s": {n: r.wall_s for n, r in res["records"].items()},
            "table5_compiled_same_rmse": same,
            "table5_ekf_mpc_solve_compiled": {"median_ms": st["median"], "p95_ms": st["p95"],
                                              "max_ms": st["max"], "failures": st["failures"]}}


def run(quick: bool = False) -> dict:
    model = StateSpaceModel()
    # hard output bounds (what do-mpc is given as well), the bounds of the paper-mode set-up
    # one start point, as do-mpc gets (the controller's start candidates are timed separately below)
    s = MPCSettings(soft_output=False, start_candidates=False).resolved(paper_setup().limits)
    levels = (80.0, 110.0, 150.0, 100.0) if quick else (80.0, 90.0, 110.0, 150.0, 120.0, 90.0)
    refs = Scenario(levels=levels, step_s=10.0 if quick else 20.0).reference()[1]
    out = {"settings": {"Np": s.Np, "Nc": s.Nc, "Q": s.Q, "R": s.R, "steps": int(refs.size)}}

    mpc = MPC(model, s)
    ts, rmse = _loop(model, refs, lambda x, u, r: mpc.solve(x, u, r).u)
    out["sma_lab_ipopt"] = {**_stats(ts), "rmse": rmse}
    rti = RTIMPC(model, s)
    ts, rmse = _loop(model, refs, lambda x, u, r: rti.solve(x, u, r).u)
    out["sma_lab_rti"] = {**_stats(ts), "rmse": rmse}
    sc = s.with_(start_candidates=True)  # what the pipeline's controller does per solve (MPCSettings)
    mpc_c, rti_c = MPC(model, sc), RTIMPC(model, sc)
    ts, rmse = _loop(model, refs, lambda x, u, r: mpc_c.solve(x, u, r).u)
    out["sma_lab_ipopt_start_candidates"] = {**_stats(ts), "rmse": rmse}
    ts, rmse = _loop(model, refs, lambda x, u, r: rti_c.solve(x, u, r).u)
    out["sma_lab_rti_start_candidates"] = {**_stats(ts), "rmse": rmse}
    out.update(_compiled_rows(model, s, refs))
    n_rebuild = 40 if quick else 150
    def rebuild(x, u_prev, r):  # the naive loop: build the NLP and its solver, solve cold
        pb = MPCProblem(model, s)
        sol = build_ipopt(pb, s, warm=False)(x0=np.zeros(pb.nz), p=pb.parameters(x, u_prev, r), lbx=pb.lbx,
                                             ubx=pb.ubx, lbg=pb.lbg, ubg=pb.ubg)
        return float(np.clip(u_prev + float(sol["x"][0]), s.u_min, s.u_max))

    ts, _ = _loop(model, refs[:n_rebuild], rebuild)
    out["rebuild_every_step"] = _stats(ts)
    try:
        dm = _do_mpc_controller(model, s)
        ts, rmse = _loop(model, refs, dm)
        out["do_mpc_make_step"] = {**_stats(ts), "rmse": rmse}
        out["speedup_vs_do_mpc"] = out["do_mpc_make_step"]["median_ms"] / out["sma_lab_ipopt"]["median_ms"]
        out.update(_do_mpc_compiled_rows(model, s, refs, out))
    except ImportError as e:  # do-mpc is in the bench extra
        out["do_mpc_make_step"] = {"skipped": f"do-mpc not installed ({e})"}
    out["speedup_vs_rebuild"] = out["rebuild_every_step"]["median_ms"] / out["sma_lab_ipopt"]["median_ms"]

    # the whole Table 5 run: three controllers (PID tuning included) on the paper-mode plant
    t0 = time.perf_counter()
    res = compare(paper_setup(), Scenario(step_s=10.0) if quick else Scenario())
    out["table5_run_s"] = time.perf_counter() - t0
    out["table5_run_per_controller_s"] = {n: r.wall_s for n, r in res["records"].items()}
    # the same IPOPT MPC inside the noisy loop (EKF estimate, default soft output bounds): the
    # estimate moves every sample, so IPOPT needs more iterations than on the exact-state run
    st = solve_time_stats(res["records"]["EKF-MPC"])
    out["table5_ekf_mpc_solve"] = {"median_ms": st["median"], "p95_ms": st["p95"], "max_ms": st["max"],
                                   "failures": st["failures"],
                                   "median_iterations": float(np.median(res["records"]["EKF-MPC"]
                                                                        .info["iterations"]))}
    out.update(_table5_compiled(Scenario(step_s=10.0) if quick else Scenario(), res))
    out["goals"] = {"ipopt_median_ms": 1.5, "speedup_vs_do_mpc": 3.0, "rti_median_ms": 0.3,
                    "table5_run_s": 15.0}
    out["met"] = goals_met(out)
    return out


def goals_met(out: dict) -> dict:
    """Each goal against the interpreted and the compiled rows of a run (None: the row is absent or
    was skipped)."""
    def value(row):
        v = out.get(row)
        v = v.get("median_ms") if isinstance(v, dict) else v
        return v if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    def met(row, goal, at_least=False):
        v = value(row)
        return None if v is None else bool(v >= goal if at_least else v <= goal)

    g = out["goals"]
    rows = {"ipopt_median_ms": ("sma_lab_ipopt", "sma_lab_ipopt_compiled"),
            "rti_median_ms": ("sma_lab_rti", "sma_lab_rti_compiled"),
            "speedup_vs_do_mpc": ("speedup_vs_do_mpc", "speedup_compiled_vs_do_mpc_compiled"),
            "table5_run_s": ("table5_run_s", "table5_run_compiled_s")}
    return {k: {"interpreted": met(a, g[k], k.startswith("speedup")),
                "compiled": met(b, g[k], k.startswith("speedup"))} for k, (a, b) in rows.items()}


if __name__ == "__main__":
    import sys

    from ..io import json_text

    print(json_text(run(quick="--quick" in sys.argv)), end="")
