"""Grids of runs on dask.distributed: Monte Carlo sweeps over the kit's knobs, laptop to cluster.

A **grid** (a JSON object, ``example_grid()``) names a point kind and the knobs it varies:

    {"kind": "closed_loop",
     "fixed": {"step_s": 10.0, "plant": "paper"},
     "vary": {"controller": ["EKF-MPC", "PID"], "Np": [8, 15]},
     "seeds": 3}

Every combination of the ``vary`` lists (a Cartesian product) times every seed is one **point**;
``"sample": {"n": N, "seed": S, "space": {knob: {"uniform" | "log_uniform": [lo, hi]} |
{"choice": [...]} | {"int": [lo, hi]}}}`` adds N random draws, each crossed with every ``vary``
combination, and ``"parts": [grid, ...]``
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
rename); a rerun with the same grid, DIR and code computes only the points missing there (a DIR
whose ``code.json`` names other sma_lab sources is refused: results of two versions never mix); a
point that raises is recorded with its error (status "error") and the sweep goes on; a worker that
dies takes no result with it (Dask reschedules its tasks on the others). At the end (and on an
interruption) the rows are consolidated, in grid order, into ``DIR/results.csv`` (and
``results.parquet`` when pyarrow is installed), with ``DIR/grid.json`` and ``DIR/sweep.json``
(counts, and per call of run_sweep: what it computed and reused, where, the dashboard link and
the versions that made those rows) beside them.

**Where it runs.** ``run_sweep(grid, out)`` starts a dask.distributed LocalCluster (one
single-threaded worker process per core, BLAS/OpenMP threads pinned to 1 so workers do not fight),
or connects to an existing scheduler (``scheduler="tcp://host:8786"``: dask-jobqueue, Kubernetes),
or takes a ``client``; ``serial=True`` runs in this process without Dask. Work shared by many
points (a rig's identification, a PID's tuning) is a task of its own, computed once per grid, not
once per point or worker, and handed to the points that need it.

Analysis: ``summarize`` (mean and t confidence interval per group), ``paired_difference`` (one
controller minus another over common random numbers, with its interval), and ``tuning_table``
(a controller's parameter grid on a given plant, scenario and seeds, ranked: what `sma-lab tune`
runs).

The package's modules: ``registry`` (knobs and kinds), ``kinds`` (the four point kinds), ``points``
(grids into points, their ids and seeds, one point's run), ``run`` (run_sweep, the cluster, the
table), ``analysis`` and ``tuning``. Their names are re-exported here.
"""

from .analysis import (  # noqa: F401
    _t_interval,
    paired_difference,
    summarize,
)
from .kinds import (  # noqa: F401
    CONTROLLER_CHOICES,
    MPC_CONTROLLERS,
    MPC_KNOB_DEFAULTS,
    _rig_params,
    make_controller,
)
from .points import (  # noqa: F401
    GRID_KEYS,
    Point,
    _digest,
    _resolve,
    example_grid,
    expand,
    load_grid,
    run_point,
    run_stage,
    seed_int,
)
from .registry import (  # noqa: F401
    KINDS,
    ROLES,
    TABLE_NAME,
    THREAD_ENV,
    Knob,
    PointKind,
    Stage,
    add_knob,
)
from .run import (  # noqa: F401
    QUIET_HOUSEKEEPING,
    SweepResult,
    load_results,
    read_csv_exact,
    run_sweep,
    start_cluster,
    stop_cluster,
    versions,
)
from .tuning import (  # noqa: F401
    default_score,
    knob_table,
    tuning_grid,
    tuning_table,
    tv_score,
)
