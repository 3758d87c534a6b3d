"""SerialBench against the emulator on 127.0.0.1 (an ephemeral port, a thread or a subprocess):
the same readings as the in-process rig, identification then `sma-lab fit`, every fault ending with
the current commanded to 0 and a clear error (or counted, recovered retries) and no logged row
lost, the watchdog and the cut-off, every exit path, logging, open_plant and the CLI."""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sma_lab.cli import main
from sma_lab.control.ekf_mpc import EKFMPC
from sma_lab.control.pid import PIDGains, StiffnessPID
from sma_lab.estimation.ekf import NoiseSpec
from sma_lab.io import RIG_CSV_HEADER, load_rig_csv, rig_csv_text
from sma_lab.loop import Scenario, run
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.params import PAPER
from sma_lab.plants import open_plant
from sma_lab.plants.bench import BenchLinkError, BenchTrip, SerialBench, identify_bench
from sma_lab.plants.emulator import EmulatorServer, Faults, RigHardware, bench_config, parse_listen
from sma_lab.plants.identification import IdentificationProtocol, run_identification
from sma_lab.plants.paper import PaperPlant
from sma_lab.plants.protocol import (
    BenchConfig,
    BenchProtocol,
    Flag,
    SensorValues,
    build_request,
    encode_line,
)
from sma_lab.plants.rig import DEFAULT_RIG, Rig, identification_experiment

ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def emulator(**kw):
    server = EmulatorServer("127.0.0.1", 0, **kw).start()
    try:
        yield server
    finally:
        server.stop()


def wait_for(predicate, timeout=5.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def the_bench_holds_zero(server):
    """The last connection's supply is off, and it was the host's request that turned it off."""
    hist = server.connections[-1].hardware.history
    requested = [c for c, src in hist if src == "request"]
    return server.connections[-1].current_A == 0.0 and requested and requested[-1] == 0.0


def wire_T(x: float) -> float:
    """A temperature as the protocol carries it: 2 decimals (sma_lab.plants.protocol's rounding)."""
    return int(round(x * 100)) / 100


def currents(n, seed, I_max=1.0):
    rng = np.random.default_rng(seed)
    return [round(float(v), 3) for v in rng.uniform(0.0, I_max, n)]


def assert_same_readings(bench_readings, rig_readings):
    assert len(bench_readings) == len(rig_readings)
    for r, q in zip(bench_readings, rig_readings, strict=True):
        # bit for bit: the length (laser grid 10 um, the wire's 1 um), eq. 16 of it, the current
        assert r.length_m == q.length_m and r.y_meas == q.y_meas and r.current_A == q.current_A
        # to the wire's resolution: the temperature's 2 decimals, the clock's 1 ms
        assert r.T_meas == wire_T(q.T_meas)
        assert abs(r.t - q.t) < 1e-9


def run_both(url, seed, n=60, **kw):
    Is = currents(n, seed + 100)
    with SerialBench(url, log=None, **kw) as bench:
        got = [bench.reset()] + [bench.step(I * I) for I in Is]
        stats = bench.stats
    rig = Rig(seed=seed)
    want = [rig.reset()] + [rig.step(I * I) for I in Is]
    return got, want, stats


# --- the readings --------------------------------------------------------------------------------
def test_readings_over_the_link_are_the_in_process_rigs():
    # a clean link resends nothing; the reply wait is long enough that a busy host (the emulator's
    # thread shares this process with the test, two test workers share two cores) cannot make a
    # slow reply look lost: the default 0.1 s once did, under `make test`
    with emulator(seed=7) as server:
        got, want, stats = run_both(server.url, 7, timeout_s=2.0)
    assert_same_readings(got, want)
    assert stats["resends"] == 0
    other = [Rig(seed=8).reset()]
    assert other[0].T_meas != got[0].T_meas or other[0].length_m != got[0].length_m


def test_a_lossy_garbling_link_recovers_by_counted_retries_with_the_same_readings():
    faults = Faults(drop_request=0.05, drop_reply=0.05, garble_request=0.05, garble_reply=0.05, seed=3)
    with emulator(seed=2, faults=faults) as server:
        got, want, stats = run_both(server.url, 2, timeout_s=0.05, retries=8)
        conn = server.connections[-1]
    assert_same_readings(got, want)  # a retried READ never steps the rig twice
    injected = sum(conn.dropped.values()) + sum(conn.garbled.values())
    assert injected > 5 and stats["resends"] >= 5


def test_reset_restarts_the_emulated_rig_and_its_noise():
    with emulator(seed=4) as server, SerialBench(server.url, log=None) as bench:
        a = [bench.reset()] + [bench.step(0.49) for _ in range(5)]
        b = [bench.reset()] + [bench.step(0.49) for _ in range(5)]
    assert a == b


def test_the_handshake_gives_limits_period_and_eq16_geometry():
    params = DEFAULT_RIG.with_(I_max=0.9, m_load=0.3, l_s0=0.025)
    with emulator(params=params, Ts=0.05, T_max=95.0, watchdog_ms=700) as server:
        with SerialBench(server.url, log=None) as bench:
            assert bench.Ts == 0.05 and bench.lockstep and not bench.pace
            assert bench.limits.u_max == pytest.approx(0.81) and bench.ident.T_max_degC == 95.0
            assert bench.F_load_N == pytest.approx(params.F_load, rel=1e-10)
            assert bench.l_s0_m == pytest.approx(0.025, rel=1e-12)
            assert bench.ident.watchdog_ms == 700 and not bench.has_truth
            st = bench.true_state()
            assert math.isnan(st.T) and math.isnan(st.y)
        with pytest.raises(ValueError, match="lockstep emulator runs at its own period"):
            SerialBench(server.url, Ts=0.1, log=None)
        with pytest.raises(ValueError, match="above the bench's own limit"):
            SerialBench(server.url, I_max=1.0, log=None)


# --- identification, then sma-lab fit ---------------------------------------------------------------
def test_identification_over_the_link_then_fit_is_the_in_process_fit(tmp_path, capsys):
    out = tmp_path / "bench_id.csv"
    with emulator(seed=0) as server:
        assert main(["identify-bench", "--port", server.url, "--out", str(out), "--A-f", "80",
                     "--ambient", "20"]) == 0
        assert the_bench_holds_zero(server)
    assert "fit it: sma-lab fit" in capsys.readouterr().out
    rec = identification_experiment(seed=0, Ts=0.1)  # the same protocol in process, same seed
    # at the wire's resolution (temperature 0.01 degC) the two records are the same CSV rows
    wired = dataclasses.replace(rec, temperature_degC=np.array([wire_T(v) for v in rec.temperature_degC]))
    rows = lambda text: text[text.index(RIG_CSV_HEADER):].splitlines()[1:]  # noqa: E731
    link_rows = [r for r in rows(out.read_text()) if not r.startswith("#")]
    assert link_rows == rows(rig_csv_text(wired))
    assert rows(rig_csv_text(rec)) != link_rows  # the unrounded temperatures do differ
    inproc = tmp_path / "inproc.csv"
    inproc.write_text(rig_csv_text(wired))
    fits = []
    for f in (out, inproc):
        js = tmp_path / f"{f.stem}.json"
        assert main(["fit", str(f), "--input", "temperature_degC", "--output", "stiffness_N_per_m",
                     "--json", str(js), "--particles", "16", "--iters", "25"]) == 0
        fits.append(json.loads(js.read_text()))
    assert fits[0]["parameters"] == fits[1]["parameters"] and fits[0]["rmse"] == fits[1]["rmse"]


def test_identify_bench_measures_ambient_and_refuses_what_it_cannot_do(tmp_path):
    with emulator(seed=1) as server:
        with SerialBench(server.url, log=tmp_path) as bench:
            with pytest.raises(ValueError, match="above the bench's I_max"):
                identify_bench(bench, A_f=80.0, I=1.2)
            with pytest.raises(ValueError, match="cut-off"):
                identify_bench(bench, A_f=130.0)
            assert server.connections[-1].hardware.history[-1][0] == 0.0  # nothing was sent
            rec = identify_bench(bench, A_f=80.0)
        assert the_bench_holds_zero(server)
    assert rec.meta["T_amb"] == pytest.approx(20.0, abs=0.2)  # the rest phase's mean reading
    assert rec.temperature_degC[-1] <= rec.meta["T_amb"] + 1.0
    logged = load_rig_csv(rec.meta["log"])
    assert len(logged) == len(rec) and np.array_equal(logged.current_A, rec.current_A)


def test_identification_on_a_rig_with_measured_ambient():
    rig = Rig(seed=0)
    run_ = run_identification(rig, IdentificationProtocol(I=1.0, A_f=80.0))
    rest = [r[2] for r in run_.rows if r[0] <= 1.0 + 1e-9]
    assert run_.T_amb == pytest.approx(np.mean(rest)) and run_.truth is None
    with pytest.raises(ValueError, match="A_f"):
        IdentificationProtocol(I=1.0, A_f=20.5, T_amb=20.0)
    for margin in ("1", float("nan")):  # the margin is checked before the ambient check uses it
        with pytest.raises(ValueError, match="cool_margin"):
            IdentificationProtocol(I=1.0, A_f=80.0, T_amb=20.0, cool_margin=margin)
    with pytest.raises(ValueError, match="t_max"):
        run_identification(Rig(seed=0), IdentificationProtocol(I=1.0, A_f=80.0, T_amb=20.0, t_max=2.0))


# --- faults that end the run ----------------------------------------------------------------------
def test_a_disconnect_ends_with_a_clear_error_current_off_and_every_row_logged(tmp_path):
    log = tmp_path / "run.csv"
    with emulator(seed=0, faults=Faults(disconnect_after=30)) as server:
        bench = SerialBench(server.url, log=log, timeout_s=0.05, retries=1)
        bench.reset()
        n_read = 1
        with pytest.raises(BenchLinkError, match="link was lost|no valid reply") as err:
            for _ in range(100):
                bench.step(0.64)
                n_read += 1
        assert "watchdog" in str(err.value) or "current" in str(err.value)
        assert wait_for(lambda: server.connections[-1].closed is not None)
        assert server.connections[-1].current_A == 0.0
        bench.close()
    rec = load_rig_csv(log)
    assert len(rec) == n_read  # every reading the host received is in the log
    assert rec.current_A[-1] == pytest.approx(0.8)  # the setpoint after the last sample


def test_replies_too_late_end_in_no_reply_then_current_commanded_to_0(tmp_path):
    with emulator(seed=0, faults=Faults(latency_s=0.12)) as server:
        bench = SerialBench(server.url, log=tmp_path / "late.csv", timeout_s=0.3, retries=1)
        bench.reset()
        bench.step(0.49)
        bench._link.timeout_s = 0.02  # the link slows down below what the host allows
        with pytest.raises(BenchLinkError, match="no valid reply"):
            bench.step(0.49)
        assert wait_for(lambda: the_bench_holds_zero(server), timeout=10.0)
        bench.close()
    assert len(load_rig_csv(tmp_path / "late.csv")) == 2


@pytest.mark.parametrize("faults", [Faults(garble_reply=0.97, seed=1), Faults(drop_reply=0.97, seed=1)],
                         ids=["garbled", "dropped"])
def test_a_link_that_garbles_or_loses_everything_is_refused_with_the_current_off(faults):
    with emulator(seed=0, faults=faults) as server:
        with pytest.raises(BenchLinkError, match="no valid answer to ID?.*sma-lab protocol at 115200 baud"):
            SerialBench(server.url, log=None, timeout_s=0.02, retries=2)
        conn = server.connections[-1]
        assert wait_for(lambda: conn.closed is not None)
        assert conn.current_A == 0.0 and conn.protocol.flags & Flag.EMERGENCY_OFF  # the OFF got through


def test_garbled_replies_mid_run_end_with_off_and_the_rows_so_far(tmp_path):
    log = tmp_path / "garbled.csv"
    with emulator(seed=0) as server:
        bench = SerialBench(server.url, log=log, timeout_s=0.02, retries=2)
        bench.reset()
        for _ in range(3):
            bench.step(0.36)
        conn = server.connections[-1]
        real_feed = conn.protocol.feed

        def garbling_feed(data):  # from now on every reply's checksum is wrong (a bad cable)
            return [r[:-2] + ("00" if r[-2:] != "00" else "11") for r in real_feed(data)]

        conn.protocol.feed = garbling_feed
        with pytest.raises(BenchLinkError, match="no valid reply") as err:
            bench.step(0.36)
        assert "OFF" in str(err.value)  # SET 0 could not be confirmed: the emergency OFF went out
        assert wait_for(lambda: conn.current_A == 0.0 and conn.protocol.flags & Flag.EMERGENCY_OFF)
        bench.close()
    assert len(load_rig_csv(log)) == 4


# --- the bench's own safety: watchdog, over-temperature ------------------------------------------------
def test_the_watchdog_fires_when_the_host_stops_sending(tmp_path):
    with emulator(seed=0, watchdog_ms=150) as server:
        bench = SerialBench(server.url, log=tmp_path / "wd.csv")
        bench.reset()
        bench.step(0.64)
        conn = server.connections[-1]
        assert conn.current_A == 0.8
        assert wait_for(lambda: conn.wall_watchdog_trips == 1, timeout=2.0)  # the host fell silent
        assert conn.current_A == 0.0 and conn.hardware.history[-1] == (0.0, "watchdog")
        with pytest.raises(BenchTrip, match="watchdog turned the current off: no request reached it "
                                            "for more than 150 ms") as err:
            bench.step(0.64)
        assert err.value.flags & Flag.WATCHDOG
        with pytest.raises(ValueError, match="call reset"):
            bench.step(0.64)
        bench.reset()  # RST clears the trip: a new run
        assert bench.step(0.64).current_A == 0.8
        bench.close()
    rows = load_rig_csv(tmp_path / "wd.csv")
    assert len(rows) == 3 and rows.current_A[-2] == 0.0  # the trip sample logged; nothing delivered


def test_a_host_that_keeps_talking_never_trips_the_watchdog():
    with emulator(seed=0, watchdog_ms=300) as server, SerialBench(server.url, log=None) as bench:
        bench.reset()
        for _ in range(10):
            bench.step(0.64)
            time.sleep(0.05)
        assert server.connections[-1].wall_watchdog_trips == 0


def test_the_over_temperature_cut_off_ends_the_run(tmp_path):
    with emulator(seed=0, T_max=40.0) as server:
        bench = SerialBench(server.url, log=tmp_path / "hot.csv")
        bench.reset()
        with pytest.raises(BenchTrip, match="over-temperature cut-off .* above T_max = 40.00 degC") as err:
            for _ in range(50):
                bench.step(1.0)
        assert err.value.flags & Flag.OVER_TEMPERATURE
        assert server.connections[-1].current_A == 0.0
        bench.close()
    rec = load_rig_csv(tmp_path / "hot.csv")
    assert rec.temperature_degC[-1] > 40.0 and rec.current_A[-1] == 0.0


def test_periods_longer_than_the_watchdog_are_filled_with_keep_alives():
    with emulator(seed=0, Ts=0.1, watchdog_ms=300) as server:
        # as a real-time bench (firmware 1.0.0 says no clock=lockstep): the host may sample slower
        server.config = dataclasses.replace(server.config, extra=server.config.extra[1:])
        with SerialBench(server.url, Ts=0.6, log=None) as bench:
            assert bench.pace and not bench.lockstep
            bench.reset()
            for _ in range(2):
                bench.step(0.25)
            assert bench.stats["keepalives"] >= 4
        assert server.connections[-1].wall_watchdog_trips == 0  # 600 ms periods, a 300 ms watchdog


# --- refusals and every exit path -----------------------------------------------------------------
def test_currents_above_i_max_are_never_sent():
    with emulator(seed=0) as server, SerialBench(server.url, log=None) as bench:
        bench.reset()
        hist = server.connections[-1].hardware.history
        n = len(hist)
        with pytest.raises(ValueError, match="above the bench's I_max = 1.000 A: refused, nothing sent"):
            bench.set_current(1.5)
        assert len(hist) == n and server.connections[-1].current_A == 0.0
        r = bench.step(4.0)  # the Plant contract: clipped to I_max^2, like every plant
        assert r.current_A == 1.0 and max(c for c, _ in hist) == 1.0 and bench.stats["clipped"] == 1
        with pytest.raises(ValueError, match="u must be finite"):
            bench.step(math.nan)
        assert the_bench_holds_zero(server)


@pytest.mark.parametrize("how", ["close", "with", "exception", "garbage-collected", "ctrl-c"])
def test_every_exit_path_commands_the_current_to_0(how, tmp_path):
    with emulator(seed=0) as server:
        if how == "with":
            with SerialBench(server.url, log=None) as bench:
                bench.reset()
                bench.step(0.81)
        elif how == "exception":
            with pytest.raises(RuntimeError, match="user code"), SerialBench(server.url, log=None) as bench:
                bench.reset()
                bench.step(0.81)
                raise RuntimeError("user code failed")
        else:
            bench = SerialBench(server.url, log=tmp_path / "x.csv")
            bench.reset()
            bench.step(0.81)
            assert server.connections[-1].current_A == 0.9
            if how == "close":
                bench.close()
                assert bench.closed
                bench.close()  # idempotent
            elif how == "garbage-collected":
                del bench
                gc.collect()
            else:
                def interrupted(deadline):
                    raise KeyboardInterrupt

                bench.pace = True
                bench._wait_until = interrupted
                with pytest.raises(KeyboardInterrupt):
                    bench.step(0.81)
                assert the_bench_holds_zero(server)
                bench.close()
        assert wait_for(lambda: the_bench_holds_zero(server))


def test_interpreter_exit_commands_the_current_to_0():
    with emulator(seed=0) as server:
        code = ("import sys; from sma_lab.plants.bench import SerialBench\n"
                f"b = SerialBench({server.url!r}, log=None); b.reset(); b.step(0.7 ** 2)\n"
                "sys.exit(0)  # no close(): the interpreter's exit must turn the current off\n")
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=60)
        assert wait_for(lambda: server.connections[-1].closed is not None)
        hist = server.connections[-1].hardware.history
        assert (0.7, "request") in hist and the_bench_holds_zero(server)


def test_a_loopback_or_no_listener_is_refused_clearly():
    with pytest.raises(BenchLinkError, match="loopback or an echoing device, not a bench"):
        SerialBench("loop://", boot_s=0.0, log=None)
    with emulator() as server:
        url = server.url
    with pytest.raises(ValueError, match=f"cannot open {re.escape(url)}"):
        SerialBench(url, log=None)
    with pytest.raises(ValueError, match="url must be"):
        SerialBench("", log=None)


def test_a_bench_that_does_not_state_its_geometry_needs_it_given():
    with emulator(seed=0) as server:
        cfg = server.config
        server.config = dataclasses.replace(cfg, extra=(("clock", "lockstep"),))  # like firmware 1.0.0
        with pytest.raises(ValueError, match="pass F_load_N and l_s0_m"):
            SerialBench(server.url, log=None)
        with SerialBench(server.url, log=None, F_load_N=2.4525, l_s0_m=0.03) as bench:
            assert bench.reset().y_meas == Rig(seed=0).reset().y_meas
        assert the_bench_holds_zero(server)


# --- logging -----------------------------------------------------------------------------------------
def test_runs_are_logged_as_they_happen_and_never_overwritten(tmp_path):
    log = tmp_path / "lab.csv"
    with emulator(seed=5) as server:
        with SerialBench(server.url, log=log) as bench:
            bench.reset()
            for _ in range(4):
                bench.step(0.25)
                assert len(log.read_text().splitlines()) > 6  # flushed row by row
            bench.reset()  # a second run: a second file
            bench.step(0.16)
            assert bench.log_path == tmp_path / "lab-2.csv"
        with pytest.raises(FileExistsError, match="never overwritten"):
            SerialBench(server.url, log=log)
        assert len(server.connections) == 1  # refused before connecting
        with SerialBench(server.url, log=tmp_path / "dir") as bench:
            bench.reset()
            bench.step(0.25)
            auto = bench.log_path
    first, second = load_rig_csv(log), load_rig_csv(tmp_path / "lab-2.csv")
    assert len(first) == 5 and len(second) == 2 and auto.parent == tmp_path / "dir"
    assert list(first.current_A) == [0.5] * 5  # held from each sample to the next (the last: until RST)
    assert any("eq. 16" in c for c in first.meta["comments"])
    assert any(c.startswith("# run ended") for c in first.meta["comments"])


# --- the closed loop over the link ------------------------------------------------------------------
def test_pid_and_ekf_mpc_run_over_the_link_and_the_jitter_is_recorded():
    scenario = Scenario(levels=(90.0, 110.0), step_s=0.5, Ts=0.05)
    model = StateSpaceModel(PAPER)
    with emulator(seed=0, Ts=0.05) as server, SerialBench(server.url, log=None, pace=True) as bench:
        for ctrl in (StiffnessPID(PIDGains(0.01, Ti=5.0), 0.05, bench.limits),
                     EKFMPC(model, NoiseSpec.paper(), limits=bench.limits)):
            rec = run(ctrl, bench, scenario)
            assert rec.u.size == scenario.n_samples and np.all(np.isnan(rec.y_true))
            assert np.all((rec.u >= 0) & (rec.u <= 1.0)) and np.all(np.isfinite(rec.y_meas))
            j = bench.timing["jitter_s"]
            assert j.size == scenario.n_samples + 1 and np.all(np.isfinite(j[1:]))
            assert np.all(np.isfinite(bench.timing["slack_s"][1:]))
            stats = bench.jitter_stats()
            assert stats["steps"] == j.size - 1 and stats["p95_ms"] >= stats["median_ms"] >= 0
            assert bench.jitter_stats(on_time_only=True)["steps"] == stats["steps"] - stats["late_calls"]


# --- open_plant -------------------------------------------------------------------------------------
def test_open_plant_switches_between_rig_paper_emulator_and_url():
    rig = open_plant("rig", seed=3)
    assert isinstance(rig, Rig) and rig.seed == 3 and rig.Ts == 0.1
    with open_plant("paper", seed=1) as paper:  # every plant closes, so bench code runs on them
        assert isinstance(paper, PaperPlant)
    rig.close()
    with open_plant("emulator", seed=3, log=None) as plant:
        assert isinstance(plant, SerialBench)
        got = [plant.reset()] + [plant.step(0.36) for _ in range(3)]
        server = plant.emulator
    want = [rig.reset()] + [rig.step(0.36) for _ in range(3)]
    assert_same_readings(got, want)
    assert server._stop.is_set()  # closing the bench stopped its emulator
    with emulator(seed=0) as srv, open_plant(srv.url, log=None) as plant:
        assert isinstance(plant, SerialBench)
    for bad, word in (("nope", "spec must be"), ("", "spec must be")):
        with pytest.raises(ValueError, match=word):
            open_plant(bad)
    with pytest.raises(ValueError, match="no bench options"):
        open_plant("rig", log=None)


# --- the emulator's parts ------------------------------------------------------------------------------
def test_emulator_configuration_and_bad_input():
    cfg = bench_config(DEFAULT_RIG, 0.1)
    assert dict(cfg.extra) == {"clock": "lockstep", "load_N": "2.4525", "ls0_mm": "30"}
    assert cfg.I_max_A == 1.0 and cfg.min_period_ms == 100 and cfg.length_resolution_m == 1e-5
    for kw, word in (({"Ts": 0.0105}, "whole number of milliseconds"), ({"Ts": 0}, "Ts")):
        with pytest.raises(ValueError, match=word):
            EmulatorServer(**kw)
    with pytest.raises(ValueError, match="probability"):
        Faults(drop_reply=1.0)
    for n in (-1, 0):  # 0 would close only after the first line was answered: not what it says
        with pytest.raises(ValueError, match="disconnect_after"):
            Faults(disconnect_after=n)
    assert parse_listen("127.0.0.1:0") == ("127.0.0.1", 0) and parse_listen("[::1]:5000") == ("::1", 5000)
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_listen("127.0.0.1")
    with pytest.raises(ValueError, match="extra"):
        BenchConfig(extra=(("imax_A", "2"),))
    with pytest.raises(ValueError, match="without spaces"):
        BenchConfig(extra=(("note", "a b"),))


def test_rig_hardware_steps_once_per_new_sample_and_the_wall_watchdog_hook():
    hw = RigHardware(DEFAULT_RIG, seed=0, Ts=0.1)
    bench = BenchProtocol(bench_config(), hw)
    rig = Rig(seed=0)
    assert hw.read_sensors(0) == SensorValues(*(lambda r: (r.T_meas, r.length_m, r.current_A))(rig.reset()))
    hw.set_current(0.5)
    r = rig.step(0.25)
    assert hw.read_sensors(1) == SensorValues(r.T_meas, r.length_m, r.current_A) and hw.now_ms() == 100
    assert bench.valid_requests == 0
    bench.feed(encode_line(build_request("SET", 1, 0.5)))
    assert bench.valid_requests == 1 and bench.setpoint_A == 0.5
    bench.trip_watchdog()
    assert bench.setpoint_A == 0.0 and bench.flags & Flag.WATCHDOG


# --- the command line --------------------------------------------------------------------------------
def test_emulate_runs_as_a_subprocess_and_identify_bench_drives_it(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "sma_lab.cli", "emulate", "--listen", "127.0.0.1:0",
                             "--seed", "0"], stdout=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        url = line.split(" on ")[1].split(";")[0]
        assert url.startswith("socket://127.0.0.1:")
        out = tmp_path / "sub.csv"
        assert main(["identify-bench", "--port", url, "--out", str(out), "--A-f", "80",
                     "--ambient", "20"]) == 0
        assert len(load_rig_csv(out)) == len(identification_experiment(seed=0, Ts=0.1))
    finally:
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0 and "stopped after 1 connection" in rest


@pytest.mark.parametrize("argv, word", [
    (["emulate", "--listen", "nohost"], "HOST:PORT"),
    (["emulate", "--listen", "127.0.0.1:0", "--Ts", "0.0005"], "whole number of milliseconds"),
    (["emulate", "--listen", "127.0.0.1:0", "--drop", "1.5"], "probability"),
    (["emulate", "--listen", "127.0.0.1:0", "--disconnect-after", "0"],
     "--disconnect-after must be an integer >= 1"),
    (["identify-bench", "--port", "socket://127.0.0.1:1", "--out", "X.csv", "--A-f", "80"], "cannot open"),
    (["identify-bench", "--port", "socket://127.0.0.1:1", "--out", "X.txt", "--A-f", "80"], ".csv"),
    (["identify-bench", "--port", "socket://127.0.0.1:99999", "--out", "X.csv", "--A-f", "80"],
     "out of range"),
    (["identify-bench", "--port", "socket://127.0.0.1", "--out", "X.csv", "--A-f", "80"], "socket://HOST:PORT"),
    (["identify-bench", "--port", "socket://:5555", "--out", "X.csv", "--A-f", "80"], "socket://HOST:PORT"),
])
def test_cli_bad_input_exits_2_with_one_line(argv, word, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and word in err and err.startswith(f"sma-lab {argv[0]}: error:")


def test_an_A_f_below_the_measured_ambient_names_the_kept_log(tmp_path, capsys):
    out = tmp_path / "ib.csv"
    with emulator() as server:
        assert main(["identify-bench", "--port", server.url, "--out", str(out), "--A-f", "-5"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "measured ambient" in err, err
    assert f"kept in {out}: give another --out" in err and out.is_file()


def test_identify_bench_refuses_an_existing_log_before_connecting(tmp_path, capsys):
    out = tmp_path / "keep.csv"
    out.write_text("keep me\n")
    with emulator() as server:
        assert main(["identify-bench", "--port", server.url, "--out", str(out), "--A-f", "80"]) == 2
        assert server.connections == []
    assert out.read_text() == "keep me\n" and "never overwritten" in capsys.readouterr().err


def test_identify_bench_reports_a_trip_with_exit_1_and_keeps_the_log(tmp_path, capsys):
    with emulator(T_max=50.0) as server:
        assert main(["identify-bench", "--port", server.url, "--out", str(tmp_path / "u.csv"),
                     "--A-f", "80"]) == 2  # A_f above the cut-off: refused before any current is sent
        err = capsys.readouterr().err
        assert "cut-off" in err and not (tmp_path / "u.csv").exists()
        assert "kept in" not in err  # nothing was logged, so no log is named
        assert all(c == 0.0 for c, _ in server.connections[-1].hardware.history)
        out = tmp_path / "t.csv"
        assert main(["identify-bench", "--port", server.url, "--out", str(out), "--A-f", "49.9",
                     "--ambient", "20"]) == 1  # the thermocouple's last step overshoots T_max
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "over-temperature cut-off" in err
        assert the_bench_holds_zero(server)
    rec = load_rig_csv(out)
    assert rec.temperature_degC[-1] > 50.0 and rec.current_A[-1] == 0.0
