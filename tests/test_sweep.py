"""sma_lab.sweep: grids, content-keyed seeds, persistence and resume, Dask (1 vs 2 workers, a killed
worker), the CLI, the analysis and the tuning table.

The runs are kept short: PID points with given gains (no tuning, milliseconds each) and a few
EKF-MPC points on 2 s levels; LocalClusters of one or two worker processes.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sma_lab import sweep
from sma_lab.cli import main

ROOT = Path(__file__).resolve().parents[1]
PID = {"plant": "paper", "controller": "PID", "Kp": 0.03, "Ti": 1.8}


def _pid_grid(seeds=4, step_s=2.0, **vary):
    return {"kind": "closed_loop", "fixed": {**PID, "step_s": step_s},
            "vary": vary or {"noise_scale": [0.5, 1.0]}, "seeds": seeds}


def _results(table):
    return table[[c for c in table.columns if not c.startswith("time_")]]


def _same(a, b):
    pd.testing.assert_frame_equal(_results(a).reset_index(drop=True), _results(b).reset_index(drop=True),
                                  check_exact=True)


QUIET = {"progress": False, "log": lambda m: None}


# --- grids and points ------------------------------------------------------------------------------
def test_expand_fills_defaults_and_drops_knobs_that_do_not_apply():
    pts = sweep.expand({"fixed": {"plant": "paper"}, "seeds": 2,
                        "vary": {"controller": ["EKF-MPC", "PID"], "Np": [8, 15]}})
    mpc = [p for p in pts if p.params["controller"] == "EKF-MPC"]
    pid = [p for p in pts if p.params["controller"] == "PID"]
    assert len(mpc) == 4 and len(pid) == 2  # the PID ignores Np: once per seed, not once per Np
    assert {p.params["Np"] for p in mpc} == {8, 15}
    assert all(p.params["Nc"] == sweep.MPC_KNOB_DEFAULTS["Nc"] for p in mpc)
    assert all("Np" not in p.params and "eps" not in p.params for p in pid)
    assert all("ident_seed" not in p.params and not any(k.startswith("rig.") for k in p.params) for p in pts)
    assert len({p.id for p in pts}) == len(pts)


def test_point_ids_are_content_hashes_independent_of_spelling():
    a = sweep.expand({"fixed": {"eps": 0.001, "Np": 15, "Q": 1}, "seeds": [3]})[0]
    b = sweep.expand({"fixed": {"Q": 1.0, "Np": np.int64(15), "eps": 1e-3}, "seeds": [3]})[0]
    c = sweep.expand({"fixed": {"eps": 0.002}, "seeds": [3]})[0]
    assert a.id == b.id != c.id
    # the default rig spelled out is the default rig
    d = sweep.expand({"fixed": {"plant": "rig", "rig.d_wire": 0.75e-3}})[0]
    e = sweep.expand({"fixed": {"plant": "rig"}})[0]
    assert d.id == e.id


def test_randomness_is_keyed_by_the_experiment_not_by_the_method():
    pts = sweep.expand({"vary": {"controller": ["EKF-MPC", "PID"], "Np": [8, 15], "noise_scale": [1.0, 2.0]},
                        "seeds": 2})
    by_env = {}
    for p in pts:
        env = (p.params["seed"], p.params["noise_scale"])
        by_env.setdefault(env, set()).add(sweep.seed_int(p.seed_sequence()))
    assert all(len(s) == 1 for s in by_env.values())  # every controller and Np meets the same noise
    assert len({next(iter(s)) for s in by_env.values()}) == len(by_env)  # seeds and noise levels differ


def test_bad_grids_are_refused_with_the_entry_named():
    with pytest.raises(ValueError, match="unknown knob 'Npp'"):
        sweep.expand({"vary": {"Npp": [1]}})
    with pytest.raises(ValueError, match="grid: Np must be an integer >= 2"):
        sweep.expand({"fixed": {"Np": 0}})
    with pytest.raises(ValueError, match="'Kp' applies to no point"):
        sweep.expand({"fixed": {"controller": "EKF-MPC", "Kp": 0.1}})
    with pytest.raises(ValueError, match="rig.d_wire.*applies to no point"):
        sweep.expand({"fixed": {"plant": "paper", "rig.d_wire": 1e-3}})
    with pytest.raises(ValueError, match="RigParams.D_coil must exceed d_wire"):
        sweep.expand({"fixed": {"plant": "rig", "rig.d_wire": 7e-3}})
    with pytest.raises(ValueError, match="vary.eps must be a non-empty list"):
        sweep.expand({"vary": {"eps": 1e-3}})
    with pytest.raises(ValueError, match="kind must be one of"):
        sweep.expand({"kind": "nope"})
    with pytest.raises(ValueError, match="seeds"):
        sweep.expand({"seeds": 0})


def test_random_samples_and_parts():
    g = {"kind": "closed_loop", "fixed": {"plant": "paper"}, "seeds": 1,
         "parts": [{"sample": {"n": 5, "seed": 1, "space": {"eps": {"log_uniform": [1e-4, 1e-1]},
                                                             "Np": {"int": [5, 20]}}}},
                   {"vary": {"controller": ["PID"]}}, {"vary": {"controller": ["PID"]}}]}
    a, b = sweep.expand(g), sweep.expand(g)
    assert [p.id for p in a] == [p.id for p in b] and len(a) == 6  # the PID part is run once
    eps = [p.params["eps"] for p in a if p.params["controller"] == "EKF-MPC"]
    assert len(set(eps)) == 5 and all(1e-4 <= e <= 1e-1 for e in eps)


# --- running: serial, errors, the kinds -----------------------------------------------------------------
def test_a_failing_point_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch):
    kind = sweep.KINDS["closed_loop"]
    real = kind.run

    def fails_at_nc_10(p, *stages, **kw):  # a point that fails only when it runs
        if p["Nc"] == 10:
            raise ValueError("the solver could not start (a failure of this point alone)")
        return real(p, *stages, **kw)

    monkeypatch.setattr(kind, "run", fails_at_nc_10)
    g = {"fixed": {"plant": "paper", "step_s": 2.0}, "vary": {"controller": ["EKF-MPC"], "Nc": [5, 10]},
         "seeds": 1}
    res = sweep.run_sweep(g, tmp_path / "s", serial=True, **QUIET)
    t = res.table.set_index("Nc")
    assert t.loc[5, "status"] == "ok" and np.isfinite(t.loc[5, "rmse"])
    assert t.loc[10, "status"] == "error" and "could not start" in t.loc[10, "error"]
    assert res.errors == 1 and res.complete
    assert json.loads((tmp_path / "s" / "sweep.json").read_text())["errors"] == 1


@pytest.mark.parametrize("grid, words", [
    ({"fixed": {"controller": "EKF-MPC", "Np": 3, "Nc": 5}}, ("Nc (5) must be <= Np (3)",)),
    ({"fixed": {"controller": "PID", "kp_scale": 2.0}, "vary": {"kp_scale": [0.5, 1.0]}},
     ("'kp_scale' both fixed and varied",)),
    ({"fixed": "x"}, ("grid.fixed must be an object of knobs", "str")),
    ({"fixed": None}, ("grid.fixed must be an object of knobs",)),
    ({"vary": [1]}, ("grid.vary must be an object of knobs", "list")),
    ({"sample": {"n": 2, "space": 5}}, ("grid.sample must be",)),
])
def test_a_grid_that_cannot_be_run_as_written_is_refused_when_loaded(grid, words):
    with pytest.raises(ValueError) as e:
        sweep.expand(grid)
    assert all(w in str(e.value) for w in words), str(e.value)


def test_ekf_and_fit_points():
    grid = {"kind": "ekf", "vary": {"q_scale": [1.0, 10.0]}, "seeds": 1}
    t = sweep.run_sweep(grid, serial=True, **QUIET).table
    assert (t["status"] == "ok").all(), t["error"].tolist()
    assert (t["T_estimated"] < t["T_measured"]).all()  # the filter beats the thermocouple
    f = sweep.run_sweep({"kind": "fit", "fixed": {"n_particles": 16, "iters": 10}, "vary": {"model": ["gpi"]},
                         "seeds": 1}, serial=True, **QUIET).table
    # a fit, if a rough one at this budget: a constant is 27.5 N/m off (the record's spread)
    assert f.loc[0, "status"] == "ok" and 0 < f.loc[0, "rmse"] < 15


def test_table_written_as_csv_and_parquet_with_grid_and_versions(tmp_path):
    res = sweep.run_sweep(_pid_grid(seeds=2), tmp_path / "s", serial=True, **QUIET)
    out = tmp_path / "s"
    assert len(list((out / "points").glob("*.json"))) == 4
    meta = json.loads((out / "sweep.json").read_text())
    run = meta["runs"][-1]
    assert run["versions"]["sma_lab"] and run["versions"]["numpy"] and meta["complete"]
    assert run["computed"] == 4 and run["scheduler"] == "serial"
    assert json.loads((out / "grid.json").read_text()) == _pid_grid(seeds=2)
    _same(sweep.load_results(out), res.table)
    csv = sweep.read_csv_exact(out / "results.csv")
    assert np.array_equal(csv["rmse"].to_numpy(), res.table["rmse"].to_numpy())  # bit for bit
    assert len(res.table) == 4 and set(res.table["status"]) == {"ok"}


def test_an_output_folder_of_another_grid_or_of_other_files_is_refused(tmp_path):
    sweep.run_sweep(_pid_grid(seeds=1), tmp_path / "s", serial=True, **QUIET)
    with pytest.raises(ValueError, match="another grid"):
        sweep.run_sweep(_pid_grid(seeds=2), tmp_path / "s", serial=True, **QUIET)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="not empty"):
        sweep.run_sweep(_pid_grid(seeds=1), tmp_path / "mine", serial=True, **QUIET)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"


def test_an_output_folder_of_another_version_of_the_code_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "s"
    sweep.run_sweep(_pid_grid(seeds=1), out, serial=True, **QUIET)
    assert (out / "code.json").is_file()
    sweep.run_sweep(_pid_grid(seeds=1), out, serial=True, **QUIET)  # the same code: resumed
    monkeypatch.setattr("sma_lab._cache.source_digest", lambda: "f" * 64)
    before = sorted(p.name for p in (out / "points").iterdir())
    with pytest.raises(ValueError, match="another version of sma_lab"):
        sweep.run_sweep(_pid_grid(seeds=1), out, serial=True, **QUIET)
    assert sorted(p.name for p in (out / "points").iterdir()) == before  # nothing touched
    (out / "code.json").unlink()  # a folder from before code.json existed: resumed as it is
    sweep.run_sweep(_pid_grid(seeds=1), out, serial=True, **QUIET)


# --- nothing lost: interruption and resume, a killed worker -------------------------------------------
def _sweep_cli_until(tmp_path, grid, workers: int, points: int, **popen):
    """`sma-lab sweep` of grid in a subprocess, returned once `points` points are saved: (proc, out)."""
    (tmp_path / "grid.json").write_text(json.dumps(grid))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sma_lab.cli", "sweep", str(tmp_path / "grid.json"), "--out", str(out),
           "--workers", str(workers), "--no-progress"]
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True, **popen)
    deadline = time.monotonic() + 240
    while len(list((out / "points").glob("*.json"))) < points:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "no point finished in time"
        time.sleep(0.05)
    return proc, out


def test_an_interrupted_sweep_reruns_only_the_missing_points(tmp_path):
    grid = _pid_grid(seeds=8, step_s=10.0)
    proc, out = _sweep_cli_until(tmp_path, grid, workers=1, points=3)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, err
    assert "interrupted" in err
    saved = {f.name: f.read_bytes() for f in (out / "points").glob("*.json")}
    total = len(sweep.expand(grid))
    assert 3 <= len(saved) < total
    assert json.loads((out / "sweep.json").read_text())["complete"] is False
    res = sweep.run_sweep(grid, out, serial=True, **QUIET)
    assert res.reused == len(saved) and res.computed == total - len(saved) and res.complete
    assert all((out / "points" / n).read_bytes() == b for n, b in saved.items())  # kept, not recomputed
    _same(res.table, sweep.run_sweep(grid, None, serial=True, **QUIET).table)
    again = sweep.run_sweep(grid, out, serial=True, **QUIET)
    assert again.computed == 0 and again.reused == total
    runs = json.loads((out / "sweep.json").read_text())["runs"]
    assert [r["computed"] for r in runs] == [len(saved), total - len(saved), 0]  # every call on record


def test_ctrl_c_to_the_terminals_group_stops_a_cluster_sweep_in_one_line(tmp_path):
    # a terminal's Ctrl-C reaches every process of its group, the Dask workers too
    proc, _ = _sweep_cli_until(tmp_path, _pid_grid(seeds=8, step_s=10.0), workers=2, points=1,
                               start_new_session=True)
    os.killpg(proc.pid, signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, err
    # the workers never see the signal (each used to print its KeyboardInterrupt); a worker's
    # heartbeat may still log a closed connection while the cluster shuts down (Dask's own race)
    assert "KeyboardInterrupt" not in err, err
    said = [ln for ln in err.splitlines() if ln.startswith("sma-lab sweep:")]
    assert len(said) == 1 and said[0].startswith("sma-lab sweep: interrupted; "), err
    assert "saved in" in said[0], err


def test_a_worker_killed_mid_sweep_loses_nothing(tmp_path):
    grid = _pid_grid(seeds=6, step_s=10.0, noise_scale=[0.5, 1.0])
    client = sweep.start_cluster(workers=2)
    killed = []

    def kill_a_busy_worker(row):
        if killed:
            return
        busy = [addr for addr, keys in client.processing().items() if keys]
        if busy:
            pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    try:
        res = sweep.run_sweep(grid, tmp_path / "s", client=client, on_row=kill_a_busy_worker, **QUIET)
    finally:
        sweep.stop_cluster(client)
    assert killed, "no worker was busy to be killed"
    assert res.complete and res.errors == 0 and len(res.table) == 12
    assert len(list((tmp_path / "s" / "points").glob("*.json"))) == 12
    _same(res.table, sweep.run_sweep(grid, None, serial=True, **QUIET).table)


def test_points_are_dealt_costliest_first_one_per_worker_thread(tmp_path):
    # Left to Dask, each worker took two points up front and points that took a stage's future went
    # to the worker holding it: a 2-worker sweep could end (or begin) with one worker idle
    grid = {"kind": "closed_loop", "fixed": PID, "vary": {"step_s": [20.0, 60.0]}, "seeds": 3}
    step_of = {f"point-{p.id}": p.params["step_s"] for p in sweep.expand(grid)}
    trim_set_here = "MALLOC_TRIM_THRESHOLD_" in os.environ  # before: Dask's nanny writes it here too
    client = sweep.start_cluster(workers=2)
    submitted, submit = [], client.submit

    def spy(fn, *args, key=None, **kw):
        fut = submit(fn, *args, key=key, **kw)
        if key.split("@")[0] in step_of:
            in_flight = sum(f.status == "pending" for f, _ in submitted)
            submitted.append((fut, step_of[key.split("@")[0]]))
            assert in_flight < 2, f"{key} submitted with {in_flight} points in flight on 2 threads"
            assert not any(isinstance(a, type(fut)) for a in args), "a point took a future argument"
        return fut

    client.submit = spy
    try:
        if not trim_set_here:  # Dask's 65536 slowed every point (start_cluster)
            assert set(client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values()) == {None}
        res = sweep.run_sweep(grid, tmp_path / "s", client=client, **QUIET)
    finally:
        sweep.stop_cluster(client)
    assert res.complete and res.errors == 0
    assert [step for _, step in submitted] == [60.0] * 3 + [20.0] * 3


def test_consecutive_sweeps_on_one_client_never_reuse_a_key(tmp_path):
    # each sweep cancels its futures when it ends; a new future under a key still being cancelled
    # came back cancelled: both points of a tuning sweep that shared the plant's setup stage with
    # the sweep before failed with 'setup: NoneType: None' at random
    fixed = {**{k: v for k, v in PID.items() if k != "Kp"}, "step_s": 10.0}
    grid = {"kind": "closed_loop", "fixed": fixed, "vary": {"Kp": [0.02, 0.03]}, "seeds": 1}
    client = sweep.start_cluster(workers=2)
    keys, submit = [], client.submit

    def spy(fn, *args, key=None, **kw):
        keys.append(key)
        return submit(fn, *args, key=key, **kw)

    client.submit = spy
    try:
        results = [sweep.run_sweep(grid, tmp_path / f"s{i}", client=client, **QUIET) for i in range(3)]
    finally:
        sweep.stop_cluster(client)
    assert all(r.complete and r.errors == 0 for r in results)
    assert any(k.startswith("stage-") for k in keys)  # the shared setup stage ran in every sweep
    assert len(keys) == len(set(keys)), "a key was submitted twice"


def test_a_cancelled_future_is_reported_as_cancelled():
    from sma_lab.sweep.run import _future_error

    class Cancelled:
        status = "cancelled"

        def exception(self):
            return None

    class Failed:
        status = "error"

        def exception(self):
            return ValueError("bad knob\nsecond line")

    assert _future_error(Cancelled()).startswith("CancelledError: the task was cancelled before it finished")
    assert _future_error(Failed()) == "ValueError: bad knob"


def test_start_cluster_slows_dasks_housekeeping_timers_unless_the_user_set_them():
    # with one worker per core each timer's wake-up takes the core from a point (start_cluster)
    import dask
    import distributed  # noqa: F401 - its defaults must be in dask.config before config.set

    def worker_config():
        import dask

        return {k: str(dask.config.get(k)) for k in sweep.QUIET_HOUSEKEEPING}

    user_key = "distributed.admin.system-monitor.interval"
    with dask.config.set({user_key: "750ms"}):  # the user's own value
        client = sweep.start_cluster(workers=1)
    try:
        (seen,) = client.run(worker_config).values()
    finally:
        sweep.stop_cluster(client)
    expected = {k: ours for k, (_, ours) in sweep.QUIET_HOUSEKEEPING.items()}
    assert seen == {**expected, user_key: "750ms"}
    assert str(dask.config.get(user_key)) == "500ms"  # this process's config is left as it was


def test_on_a_scheduler_of_unknown_size_every_ready_point_is_submitted_at_once(tmp_path):
    # an address (dask-jobqueue, Kubernetes, an adaptive cluster): the scheduler must see the whole
    # backlog to scale up to it, so nothing is held back
    grid = {"kind": "closed_loop", "fixed": PID, "vary": {"step_s": [20.0, 60.0]}, "seeds": 3}
    step_of = {f"point-{p.id}": p.params["step_s"] for p in sweep.expand(grid)}
    local = sweep.start_cluster(workers=2)
    remote = sweep.start_cluster(scheduler=local.scheduler.address)
    submitted, before_first_row, submit = [], [], remote.submit

    def spy(fn, *args, key=None, **kw):
        if key.split("@")[0] in step_of:
            submitted.append(step_of[key.split("@")[0]])
        return submit(fn, *args, key=key, **kw)

    remote.submit = spy
    try:
        res = sweep.run_sweep(grid, tmp_path / "s", client=remote,
                              on_row=lambda row: before_first_row.append(len(submitted)), **QUIET)
    finally:
        remote.close()
        sweep.stop_cluster(local)
    assert res.complete and res.errors == 0
    assert before_first_row[0] == 6 and submitted == [60.0] * 3 + [20.0] * 3


# --- reproducible regardless of workers, through the CLI -------------------------------------------------
def test_cli_one_and_two_workers_give_identical_rows(tmp_path, capsys):
    grid = {"kind": "closed_loop", "fixed": {"plant": "paper", "step_s": 1.0, "Np": 8, "Kp": 0.03, "Ti": 1.8},
            "vary": {"controller": ["EKF-MPC", "PID"]}, "seeds": 2}
    path = tmp_path / "grid.json"
    path.write_text(json.dumps(grid))
    for n in (1, 2):
        argv = ["sweep", str(path), "--out", str(tmp_path / f"w{n}"), "--workers", str(n), "--no-progress"]
        assert main(argv) == 0
    assert "Dask dashboard: http" in capsys.readouterr().err
    one, two = sweep.load_results(tmp_path / "w1"), sweep.load_results(tmp_path / "w2")
    assert len(one) == 4 and set(one["status"]) == {"ok"}
    _same(one, two)


def test_cli_example_and_bad_input(tmp_path, capsys):
    assert main(["sweep", "--example"]) == 0
    cap = capsys.readouterr()
    grid = json.loads(cap.out)
    assert 4 <= len(sweep.expand(grid)) <= 8 and "rig.<field>" in cap.err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"vary": {"Np": [0]}}))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith("sma-lab sweep: error: ")
    assert main(["sweep", str(bad)]) == 2
    assert "--out" in capsys.readouterr().err
    latin = tmp_path / "latin.json"
    latin.write_bytes(b'{"kind": "closed_loop", "description": "r\xe9glage"}')
    for path in (tmp_path, latin):  # a folder, then bytes that are not UTF-8: the file is named
        assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"sma-lab sweep: error: {path}: ") and len(err.splitlines()) == 1, err
    assert main(["sweep"]) == 2
    assert not (tmp_path / "o").exists()


# --- analysis and tuning -------------------------------------------------------------------------------
def _synthetic():
    rows = []
    for seed in range(4):
        rows.append({"controller": "PID", "plant": "paper", "noise_scale": 1.0, "step_s": 10.0, "seed": seed,
                     "kp_scale": 1.0, "status": "ok", "rmse": 3.0 + 0.1 * seed})
        for Np, off in ((8, -0.5), (15, 0.02)):
            rmse = 3.0 + 0.1 * seed + off + 0.01 * (seed % 2)
            rows.append({"controller": "EKF-MPC", "plant": "paper", "noise_scale": 1.0, "step_s": 10.0,
                         "seed": seed, "Np": Np, "status": "ok", "rmse": rmse})
    return pd.DataFrame(rows)


def test_paired_difference_pairs_seed_by_seed_and_gives_t_intervals():
    from scipy import stats

    d = sweep.paired_difference(_synthetic(), ["Np"]).set_index("Np")
    diffs = np.array([-0.5, -0.49, -0.5, -0.49])
    half = stats.t.ppf(0.975, 3) * diffs.std(ddof=1) / 2
    assert d.loc[8, "diff"] == pytest.approx(diffs.mean())
    assert d.loc[8, "ci_high"] == pytest.approx(diffs.mean() + half)
    assert d.loc[8, "a_ahead"] and not d.loc[8, "b_ahead"] and d.loc[8, "n"] == 4
    assert not d.loc[15, "a_ahead"] and d.loc[15, "b_ahead"]  # +0.02 on every seed: the PID is ahead
    s = sweep.summarize(_synthetic(), ["controller"]).set_index("controller")
    assert s.loc["PID", "mean"] == pytest.approx(3.15) and s.loc["PID", "n"] == 4


def test_tuning_table_ranks_a_controllers_settings(tmp_path):
    t = sweep.tuning_table("PID", {"kp_scale": [0.3, 1.0, 3.0]}, fixed={"plant": "paper", "step_s": 5.0,
                                                                          "Kp": 0.03, "Ti": 1.8},
                           seeds=2, serial=True, out=tmp_path / "tune", **QUIET)
    assert list(t["rank"]) == [1, 2, 3] and t["score_mean"].is_monotonic_increasing
    assert set(t["kp_scale"]) == {0.3, 1.0, 3.0} and (t["n"] == 2).all()
    assert len(t.attrs["points"]) == 6 and (tmp_path / "tune" / "results.csv").exists()
    with pytest.raises(ValueError, match="plant knob"):
        sweep.tuning_grid("PID", {"noise_scale": [1.0]})


def test_viz_draws_heatmap_and_intervals():
    from sma_lab.viz import new_figure
    from sma_lab.viz.sweep import draw_heatmap, draw_intervals

    t = _synthetic()
    fig = new_figure()
    d = sweep.paired_difference(t.assign(eps=1e-3), ["eps", "Np"])
    draw_heatmap(fig, d, "Np", "eps")
    texts = [x.get_text() for x in fig.axes[0].texts]
    assert len(texts) == 2 and any("EKF-MPC" in x for x in texts) and any("PID" in x for x in texts)
    fig = new_figure()
    draw_intervals(fig, sweep.summarize(t, ["controller", "noise_scale"]), "noise_scale")
    assert len(fig.axes[0].lines) + len(fig.axes[0].collections) >= 2


def test_a_sweep_point_runs_the_controller_the_comparison_scores():
    # the tuning protocol tunes through the sweep and `compare` scores pipeline.make_ekf_mpc: on a
    # rig both must hold the same filter (R_a from the sensors, not the identification residuals)
    from sma_lab import pipeline as pl

    setup = pl.rig_setup()
    p = sweep.expand({"fixed": {"plant": "rig", "controller": "EKF-MPC"}})[0].params
    ours, theirs = sweep.make_controller(p, setup), pl.make_ekf_mpc(setup)
    assert np.array_equal(ours.noise.R, theirs.noise.R) and np.array_equal(ours.noise.Q, theirs.noise.Q)
    assert ours.settings == theirs.settings and (ours.disturbance, ours.q_d, ours.drive) == \
        (theirs.disturbance, theirs.q_d, theirs.drive)
    assert not np.array_equal(ours.noise.R, setup.noise.R)  # the residuals' variance is not what it uses
