"""The sweep on two worker processes against the same grid run serially, in one run.

A fixed grid of 16 closed-loop runs (EKF-MPC at Np = 8 and 15 on the paper's plant, 8 seeds, 10 s
per Table 5 level; --quick: 3 s per level) is timed in this process serially
(sma_lab.sweep.run_sweep(serial=True): no Dask) and on a 2-worker LocalCluster (one single-
threaded process per worker, BLAS/OpenMP pinned to one thread), the whole grid each time. The
machine this runs on is shared: its speed changes by up to 2x from one minute to the next (the
same serial grid took 55 s, then 23 s a minute later, its points' CPU time 45 s, then 22 s). So
the two sides alternate in rounds of serial, cluster, cluster, serial (ABBA: a linear drift within
a round falls on both sides alike), three rounds (one with --quick); the speed-up is the total
serial time over the total cluster time of all rounds, and each round's own ratio is reported
beside it, so a jump of the machine's speed shows as one round out of line. (An earlier version
timed four sub-grids of 4 points: each sub-grid then ended with one worker idle while the other
finished, a loss of a real 16-point sweep only once.) The cluster runs only for the cluster legs
of a round, so that the serial legs run as a serial sweep does, in a process with no Dask threads
in it. Each time, the cluster is started and every process warmed with a short run of each horizon
(imports, CasADi's plug-ins, numba's loops) before the clock starts; start-up and warm-up are
reported apart, being paid once per session, not per grid. Both sides go through run_sweep with an
output folder, so both pay the same persistence. The per-task overhead is the wall time per point
of a grid of points that do no work (kind "null") through the same path, serially and on the
cluster. The machine's load average before and after is recorded, and
``point_slowdown_on_workers`` (each point's own wall time on the workers over the same point's
serial time) and ``point_cpu_over_wall`` (a point's CPU time over its wall time, below 1 where its
thread waited for a core) show how much of a shortfall is contention for the cores rather than the
sweep's overhead.
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from .. import sweep

N_NULL = 200
ORDER = ("serial", "cluster", "cluster", "serial")  # ABBA: a linear drift of the machine cancels
WORKERS = 2
ROUNDS = 3  # rounds of ORDER (1 with --quick): a jump of the machine's speed weighs on one of them


def bench_grid(quick: bool = False) -> dict:
    """The benchmark's fixed grid: 16 EKF-MPC runs (2 horizons x 8 seeds) on the paper's plant.

    Parameters
    ----------
    quick : bool
        3 s per level instead of 10 s.

    Returns
    -------
    dict
        The grid.
    """
    return {"kind": "closed_loop", "fixed": {"plant": "paper", "controller": "EKF-MPC",
                                             "step_s": 3.0 if quick else 10.0},
            "vary": {"Np": [8, 15]}, "seeds": 8}


# a short run of each horizon: what a sweep's first points pay once per process (CasADi's plug-ins,
# numba's compiled loops, the first solver builds), paid before the clocks start
WARM_GRID = {"kind": "closed_loop", "fixed": {"plant": "paper", "controller": "EKF-MPC", "step_s": 1.0},
             "vary": {"Np": [8, 15]}, "seeds": 1}


def _warm(_=None):
    sweep.run_sweep(WARM_GRID, None, serial=True, progress=False, log=lambda m: None)


def run(quick: bool = False) -> dict:
    """Time the grid serially and on 2 workers.

    The cluster runs only for the cluster legs: started (and its workers warmed) before the first
    cluster leg of a round, closed before the next serial leg, so that the serial legs run in a
    process without Dask's threads, as ``sma-lab sweep --serial`` does.

    Parameters
    ----------
    quick : bool
        Shorter runs (3 s per level).

    Returns
    -------
    dict
        Times [s], the speed-up, the per-task overhead [ms] and the load averages.
    """
    import pandas as pd

    grid = bench_grid(quick)
    n = len(sweep.expand(grid))
    load_before = os.getloadavg()
    quiet = dict(progress=False, log=lambda m: None)
    null_grid = {"kind": "null", "seeds": N_NULL}
    serial_tables, cluster_tables, times, startups, warmups = [], [], [], [], []
    client = None

    def open_cluster():
        t0 = time.perf_counter()
        c = sweep.start_cluster(workers=WORKERS)
        startups.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        c.run(_warm)
        warmups.append(time.perf_counter() - t0)
        return c

    with tempfile.TemporaryDirectory() as tmp:
        _warm()
        try:
            for rnd in range(1 if quick else ROUNDS):
                for leg, side in enumerate(ORDER):
                    if side == "cluster" and client is None:
                        client = open_cluster()
                    elif side == "serial" and client is not None:
                        sweep.stop_cluster(client)
                        client = None
                    t0 = time.perf_counter()
                    table = sweep.run_sweep(grid, f"{tmp}/{side}-{rnd}-{leg}", serial=side == "serial",
                                            client=client, **quiet).table
                    (serial_tables if side == "serial" else cluster_tables).append(table)
                    times.append({"round": rnd, "side": side, "wall_s": time.perf_counter() - t0,
                                  "point_cpu_over_wall": float(table["time_cpu_s"].sum()
                                                               / table["time_wall_s"].sum())})
            if client is not None:
                sweep.stop_cluster(client)
                client = None
            t0 = time.perf_counter()
            null_serial = sweep.run_sweep(null_grid, f"{tmp}/null-serial", serial=True, **quiet)
            null_serial_s = time.perf_counter() - t0
            client = open_cluster()
            t0 = time.perf_counter()
            null_par = sweep.run_sweep(null_grid, f"{tmp}/null-cluster", client=client, **quiet)
            null_cluster_s = time.perf_counter() - t0
        finally:
            if client is not None:
                sweep.stop_cluster(client)
    serial_s, cluster_s = (sum(r["wall_s"] for r in times if r["side"] == side)
                           for side in ("serial", "cluster"))
    per_round = []
    for rnd in sorted({r["round"] for r in times}):
        s_r, c_r = (sum(r["wall_s"] for r in times if r["round"] == rnd and r["side"] == side)
                    for side in ("serial", "cluster"))
        per_round.append(round(s_r / c_r, 3))
    serial = pd.concat(serial_tables, ignore_index=True)
    par = pd.concat(cluster_tables, ignore_index=True)  # the same points in the same order
    load_after = os.getloadavg()
    cols = [c for c in serial.columns if not c.startswith("time_")]
    try:
        pd.testing.assert_frame_equal(serial[cols], par[cols], check_exact=True)
        identical = True
    except AssertionError:
        identical = False
    point_s = serial["time_wall_s"]
    # each point's own wall time on the workers against the same point run serially: above 1, the
    # workers were slowed by sharing the cores (with each other and with the machine's other load),
    # which no scheduler can hide
    slowdown = float(par["time_wall_s"].sum() / point_s.sum())
    # the same points' CPU time on the workers over serially: above 1, the same work cost more
    # instructions or cycles there (not a wait for a core, which the wall time alone shows)
    cpu_ratio = float(par["time_cpu_s"].sum() / serial["time_cpu_s"].sum())
    return {"grid": grid, "points": n, "workers": WORKERS, "quick": bool(quick),
            "serial_s": round(serial_s, 3), "cluster_s": round(cluster_s, 3),
            "speedup": round(serial_s / cluster_s, 3), "acceptance_speedup": 1.7,
            "speedup_per_round": per_round,
            "cluster_startup_s": round(float(np.median(startups)), 3),
            "worker_warmup_s": round(float(np.median(warmups)), 3), "cluster_starts": len(startups),
            "point_median_s": round(float(point_s.median()), 3),
            "point_slowdown_on_workers": round(slowdown, 3),
            "point_cpu_on_workers_over_serial": round(cpu_ratio, 3),
            "speedup_if_points_ran_as_fast_as_serially": round(serial_s / cluster_s * slowdown, 3),
            "overhead_per_task_ms": {"serial": round(null_serial_s / N_NULL * 1e3, 3),
                                     "cluster": round(null_cluster_s / N_NULL * 1e3, 3), "tasks": N_NULL,
                                     "null_rows_ok": bool((null_serial.table["status"] == "ok").all()
                                                          and (null_par.table["status"] == "ok").all())},
            "runs": [{**r, "wall_s": round(r["wall_s"], 3),
                      "point_cpu_over_wall": round(r["point_cpu_over_wall"], 3)} for r in times],
            "errors": {"serial": int((serial["status"] == "error").sum()),
                       "cluster": int((par["status"] == "error").sum())},
            "identical_rows": identical,
            "load_average_before": [round(v, 2) for v in load_before],
            "load_average_after": [round(v, 2) for v in load_after], "cores": os.cpu_count()}
