"""run_sweep: a grid's points on Dask (or serially), persisted as they finish, resumed where a run
stopped; the LocalCluster; the result table.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import signal
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from .._checks import check_bool, check_int
from ..io import atomic_write_bytes, atomic_write_text
from .points import (
    _canonical,
    _error_text,
    _row_from_json,
    _stage_keys,
    _StageFailed,
    _strict,
    expand,
    run_point,
    run_stage,
)
from .registry import KINDS, TABLE_NAME, THREAD_ENV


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

    from .. import __version__

    out = {"python": platform.python_version(), "platform": platform.platform(), "sma_lab": __version__}
    for name in ("numpy", "scipy", "casadi", "filterpy", "pandas", "dask", "distributed", "pyarrow"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


# Dask's housekeeping timers, from their defaults to slower ones, where the user's Dask config
# still holds the default: {key: (Dask's default, this kit's)}. With one worker per core every
# wake-up of a worker's event loop (the profiler samples the running task's stack every 10 ms, the
# system monitor reads psutil every 0.5 s, the nanny checks each worker's memory every 0.1 s) takes
# the core from a point. Measured on the 16-point benchmark grid (sma_lab.bench.bench_sweep) per
# grid: each worker's event loop 0.45-0.72 s of CPU with Dask's values, 0.17-0.18 s with these;
# the client's (scheduler, nannies) 0.59-0.89 s, 0.33 s; about 4 % of the cluster's wall time.
# The dashboard still has all its pages; its profile is sampled 10 times a second.
QUIET_HOUSEKEEPING = {
    "distributed.worker.profile.interval": ("10ms", "100ms"),
    "distributed.admin.tick.interval": ("20ms", "200ms"),
    "distributed.admin.system-monitor.interval": ("500ms", "2s"),
    "distributed.worker.memory.monitor-interval": ("100ms", "1s"),
}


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
    config = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
    config.update({key: ours for key, (dask_default, ours) in QUIET_HOUSEKEEPING.items()
                   if str(dask.config.get(key, dask_default)) == dask_default})
    with dask.config.set(config), _children_ignore_sigint():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=dict(THREAD_ENV),
                               dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster)


@contextlib.contextmanager
def _children_ignore_sigint():
    """Start the workers with Ctrl-C ignored, which they inherit. A terminal's Ctrl-C reaches every
    process of its group, and each worker would print its own traceback (about 70 lines for two);
    so only this process takes it, and stops them (stop_cluster). The price: a Ctrl-C in the few
    seconds the cluster takes to start is not seen (a blocked signal, which would be held, is not
    kept blocked by the workers' start)."""
    if threading.current_thread() is not threading.main_thread():
        yield  # a signal's disposition can only be set from the main thread
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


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
    import io

    buf = io.BytesIO()  # the whole table in memory, then one atomic write like every other file
    table.to_parquet(buf, index=False)
    atomic_write_bytes(out / f"{TABLE_NAME}.parquet", buf.getvalue(), overwrite=True)
    written.append(f"{TABLE_NAME}.parquet")
    return written


CODE_NAME = "code.json"  # beside grid.json: the digest of the sma_lab sources that computed the points


def _code_record() -> dict:
    from .._cache import source_digest

    return {"sma_lab_source_sha256": source_digest()}


def _check_code(out: Path) -> None:
    """Refuse to resume a folder whose points another version of the package computed.

    A folder without code.json (written before the file existed) is resumed as it is.
    """
    cfile = out / CODE_NAME
    if not cfile.exists():
        return
    try:
        old = json.loads(cfile.read_text(encoding="utf-8"))["sma_lab_source_sha256"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise ValueError(f"{cfile} is not a code record of sma-lab; choose another output folder") from None
    new = _code_record()["sma_lab_source_sha256"]
    if old != new:
        raise ValueError(f"{out} holds points computed by another version of sma_lab (source digest "
                         f"{str(old)[:12]}, this one {new[:12]}): resuming would mix their results; "
                         "choose another output folder")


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
        _check_code(out)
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
            code = json.dumps(_code_record(), allow_nan=False)
            atomic_write_text(out / CODE_NAME, code + "\n", overwrite=True)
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


def _future_error(fut) -> str:
    """One line on why a future did not finish: its exception, or that it was cancelled."""
    if fut.status == "cancelled":
        return "CancelledError: the task was cancelled before it finished"
    return _error_text(fut.exception())


def _run_on_dask(client, todo: list, save) -> None:
    """Submit the stages, then the points, costliest first, one per worker thread; collect rows.

    The points are dealt out here, not by the scheduler: one in flight per worker thread, the
    costliest ready point (PointKind.cost) next whenever one finishes (longest-first list
    scheduling). Left to Dask, each worker was given two points up front (worker-saturation
    1.1, and small graphs are not queued at all), and a point that took a stage's future as an
    argument was placed on the worker holding it: a 2-worker sweep ended with one worker idle while
    the other ran its second long point, or began with all points on one worker. So a point gets
    its stages' outputs as values (small: a setup is a few kB), once they are done.

    Dealing needs a cluster of known, fixed size: a LocalCluster of this process that does not
    adapt. On any other (a scheduler's address, dask-jobqueue, an adaptive cluster) every ready
    point is submitted at once, costliest first by priority, so that the scheduler sees the whole
    backlog and an adaptive deployment scales up to it.
    """
    from distributed import LocalCluster, as_completed

    cluster = getattr(client, "cluster", None)
    dealing = isinstance(cluster, LocalCluster) and getattr(cluster, "_adaptive", None) is None

    # every key of this call is its own: the previous call's finally cancels its futures, and Dask
    # may cancel a new future submitted under a key that is still being cancelled (the same setup
    # stage is shared by every sweep of a plant), which failed whole sweeps of a tuning at random
    token = uuid.uuid4().hex[:12]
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
        # one point per thread (a killed worker's threads are not counted until it is back)
        slots = max(1, sum(client.nthreads().values())) - len(futs) if dealing else len(ready)
        ready.sort(key=lambda item: cost(item[0]), reverse=True)
        while ready and slots > 0:
            pt, outs = ready.pop(0)
            fut = client.submit(run_point, pt.kind, pt.params, *outs, key=f"point-{pt.id}@{token}",
                                pure=False, retries=2, priority=cost(pt))
            futs[fut.key] = (fut, pt)
            ac.add(fut)
            slots -= 1

    for pt in todo:
        keys, outs = _stage_keys(pt), []
        for i, key in enumerate(keys):
            if key is not None and key not in stage_futs:
                fut = client.submit(run_stage, pt.kind, i, pt.params, *outs,
                                    key=f"stage-{key[:16]}-{i}@{token}", pure=False, retries=2)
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
                             else _StageFailed(name, _future_error(fut)))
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
                           "error": _future_error(fut), "time_wall_s": math.nan,
                           "time_cpu_s": math.nan}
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


