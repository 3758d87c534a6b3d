"""sma_lab._casadi_compile: compiled CasADi code gives the same numbers, is built once and cached,
and a missing or failing compiler is one clear error that leaves nothing behind."""

import os
import signal
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

from sma_lab import _casadi_compile as cc
from sma_lab.control.mpc import MPC, MPCSettings
from sma_lab.control.rti import RTIMPC
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.plants.paper import PaperPlant

needs_cc = pytest.mark.skipif(cc.compiler() is None, reason="no C compiler (cc) on PATH")


def _fn(name="f_test", k=2.0):
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [ca.sin(x) * k + ca.sumsqr(x), ca.jacobian(ca.sin(x) * x[0], x)])


def _count_compiles(monkeypatch):
    calls = []
    real = cc._compile

    def spy(*a, **k):
        calls.append(a)
        return real(*a, **k)

    monkeypatch.setattr(cc, "_compile", spy)
    return calls


@needs_cc
def test_a_compiled_function_computes_the_same_numbers_and_is_built_once(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    calls = _count_compiles(monkeypatch)
    f = _fn()
    g = cc.compiled_function(f)
    x = np.array([0.3, -1.2, 2.0])
    for a, b in zip(f(x), g(x), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert g.class_name() != f.class_name()  # evaluated by the library, not CasADi's virtual machine
    cc.compiled_function(_fn())  # the same code again: loaded from the cache
    assert len(calls) == 1 and len(list((tmp_path / "compiled").glob("*.so"))) == 1
    g3 = cc.compiled_function(_fn(k=3.0))  # another function of the same name: another library
    assert len(calls) == 2 and len(list((tmp_path / "compiled").glob("*.so"))) == 2
    # both loaded in one process, each computes its own numbers (the libraries' symbols do not mix)
    np.testing.assert_array_equal(np.asarray(g3(x)[0]), np.asarray(_fn(k=3.0)(x)[0]))
    np.testing.assert_array_equal(np.asarray(g(x)[0]), np.asarray(f(x)[0]))


@needs_cc
@pytest.mark.parametrize("cls", [MPC, RTIMPC])
def test_a_compiled_mpc_takes_the_same_inputs_as_the_interpreted_one(cls, tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    calls = _count_compiles(monkeypatch)
    model = StateSpaceModel()
    s = MPCSettings(Np=3, Nc=2, R=0.5)
    runs = []
    for compiled in (False, True):
        ctl, plant, u, us = cls(model, s.with_(compiled=compiled)), PaperPlant(model, noise=None), 0.0, []
        assert bool(calls) is compiled  # the compiled controller was built from libraries, the other not
        for k in range(60):
            u = ctl.solve(plant.true_state().x, u, 90.0 if k < 30 else 130.0).u
            plant.step(u)
            us.append(u)
        runs.append(np.array(us))
    assert np.ptp(runs[0]) > 0.1  # the inputs move: the comparison has something to compare
    np.testing.assert_allclose(runs[1], runs[0], rtol=0, atol=1e-12)


def test_compiled_must_be_a_bool():
    with pytest.raises(ValueError, match="MPCSettings.compiled must be True or False"):
        MPCSettings(compiled="yes")


def test_no_compiler_is_one_clear_error(monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-here")
    assert cc.compiler() is None
    with pytest.raises(cc.CompilerError, match="C compiler, and 'no-such-compiler-here' is not on PATH"):
        cc.compiled_function(_fn())
    with pytest.raises(ValueError, match="needs a C compiler"):  # a ValueError: the command line's one line
        MPC(StateSpaceModel(), MPCSettings(Np=3, Nc=2, compiled=True))


def test_a_failing_compiler_leaves_nothing_in_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "false")  # runs, exits 1 without output
    if cc.compiler() is None:
        pytest.skip("no false(1) on PATH")
    with pytest.raises(cc.CompilerError, match="false failed on CasADi's code: exit status 1"):
        cc.compiled_function(_fn())
    left = [p.name for p in (tmp_path / "compiled").iterdir() if not p.name.endswith(".lock")]
    assert left == []


@needs_cc
def test_with_the_cache_off_nothing_is_written_to_the_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    g = cc.compiled_function(_fn("f_off"))
    assert float(g(np.zeros(3))[0][0]) == 0.0
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("compiled", [False, True])
def test_the_pipeline_compiles_the_mpc_it_runs_and_no_other(compiled, monkeypatch):
    from sma_lab import pipeline

    built = []

    def nlpsol(name, plugin, nlp, opts):  # the solver as built, the call recorded
        built.append(name)
        return ca.nlpsol(name, plugin, nlp, opts)

    monkeypatch.setattr(cc, "compiled_nlpsol", nlpsol)
    monkeypatch.setattr(cc, "compiled_function", lambda fn: fn)
    setup = pipeline.paper_setup()
    ctrls, _ = pipeline.tuned_controllers(setup, pipeline.stored_tuning(setup), compiled=compiled)
    assert ctrls["EKF-MPC"].settings.compiled is compiled
    # the stored tuning's MPC only: the default one that it replaces is not compiled for nothing
    assert built == (["mpc_warm", "mpc_cold"] if compiled else [])


INTERRUPTED_BUILD = """
from sma_lab.control.mpc import MPC, MPCSettings
from sma_lab.models.statespace import StateSpaceModel
model = StateSpaceModel()
print("building", flush=True)
MPC(model, MPCSettings(Np=3, Nc=2, compiled=True))
print("built", flush=True)
"""


def test_ctrl_c_stops_a_compilation_at_once_and_leaves_no_library(tmp_path):
    # a compiler that takes a minute, signalled alone (not its process group, as a terminal's
    # Ctrl-C would): the MPC's build holds the signal, so the wait must notice it and stop
    fake = tmp_path / "slowcc"
    fake.write_text('#!/bin/sh\n[ "$1" = --version ] && { echo slowcc 1; exit 0; }\nexec sleep 60\n')
    fake.chmod(0o755)
    env = {**os.environ, "CC": str(fake), "SMA_LAB_CACHE": str(tmp_path / "cache")}
    proc = subprocess.Popen([sys.executable, "-c", INTERRUPTED_BUILD], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "building\n"
    time.sleep(1.5)  # inside the compiler's wait by now (the problem is built in well under a second)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 10  # not the compiler's minute
    # an uncaught KeyboardInterrupt: Python ends itself by SIGINT
    assert proc.returncode == -signal.SIGINT and "KeyboardInterrupt" in err and "built" not in out, err
    assert "compilation stopped by a signal" in err
    libs = [p.name for p in (tmp_path / "cache" / "compiled").iterdir() if not p.name.endswith(".lock")]
    assert libs == []


@needs_cc
def test_two_threads_asking_for_the_same_library_compile_it_once(tmp_path, monkeypatch):
    import threading

    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    calls = _count_compiles(monkeypatch)
    out, errors = [], []

    def build():
        try:
            out.append(cc.compiled_function(_fn("f_twice")))
        except Exception as e:  # reported below
            errors.append(e)

    threads = [threading.Thread(target=build) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == [] and len(out) == 2
    assert len(calls) == 1  # the second waited on the lock, then loaded the first one's library
    x = np.array([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(np.asarray(out[0](x)[0]), np.asarray(out[1](x)[0]))


def test_the_command_line_hands_compiled_to_compare_and_reproduce(tmp_path, monkeypatch):
    from sma_lab import cli, pipeline
    from sma_lab import reproduce as rp

    seen = {}

    def summary(params, **kw):
        seen["compare"] = kw.get("compiled")
        return {"levels": [80.0], "controllers": {"EKF-MPC": {"average": {"rmse": 1.0}}}}

    def reproduce(out, **kw):
        seen["reproduce"] = kw.get("compiled")
        return {}

    monkeypatch.setattr(pipeline, "compare_summary", summary)
    monkeypatch.setattr(rp, "reproduce", reproduce)
    for flag in ([], ["--compiled"]):
        assert cli.main(["compare", "--json", str(tmp_path / "c.json"), "--force", *flag]) == 0
        assert cli.main(["reproduce", "--out", str(tmp_path / "r"), *flag]) == 0
        assert seen == {"compare": bool(flag), "reproduce": bool(flag)}
