"""Ctrl-C and SIGTERM stop a run at once, with a non-zero exit, and nothing already written is replaced.

CasADi polls Python's signal handlers while IPOPT iterates and turns the KeyboardInterrupt the
default handler raises into a failed solve ("NonIpopt_Exception_Thrown"); the MPC then retried
cold and went on. ``_Swallowing`` reproduces that behaviour deterministically: a solver that
receives the signal in the middle of its call and catches what Python raises, as CasADi does.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sma_lab.control.mpc import MPC, MPCSettings
from sma_lab.control.rti import RTIMPC
from sma_lab.models.statespace import StateSpaceModel

ROOT = Path(__file__).resolve().parents[1]
MODEL = StateSpaceModel()


class _Swallowing:
    """A solver that is signalled during its call and swallows the exception, like CasADi."""

    def __init__(self, real):
        self.real, self.calls = real, 0

    def __call__(self, **kw):
        self.calls += 1
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the Python handler runs here (an interrupted sleep)
        except BaseException:  # noqa: B036 -- what CasADi's interrupt check does with it
            pass
        return self.real(**kw)

    def stats(self):
        return self.real.stats()


class _Counting:
    """A solver that counts its calls."""

    def __init__(self, real):
        self.real, self.calls = real, 0

    def __call__(self, **kw):
        self.calls += 1
        return self.real(**kw)

    def stats(self):
        return self.real.stats()


def _args():
    return MODEL.initial_state(), 0.0, 110.0


def test_ipopt_interrupt_is_raised_not_retried_cold():
    mpc = MPC(MODEL)
    mpc.solver = _Swallowing(mpc.solver)
    mpc._cold = _Counting(mpc._cold)
    with pytest.raises(KeyboardInterrupt):
        mpc.solve(*_args())
    assert mpc.solver.calls == 1 and mpc._cold.calls == 0  # stopped, not retried cold


def test_rti_interrupt_is_raised():
    rti = RTIMPC(MODEL)
    rti._qp = _Swallowing(rti._qp)
    with pytest.raises(KeyboardInterrupt):
        rti.solve(*_args())


def test_a_real_ipopt_solve_interrupted_by_another_thread_raises():
    # a solve that runs for about a second: the signal arrives while IPOPT iterates
    mpc = MPC(MODEL, MPCSettings(Np=60, Nc=20, tol=1e-14, max_iter=3000))
    entered = threading.Event()
    real = mpc.solver

    class Flag:
        def __call__(self, **kw):
            entered.set()
            return real(**kw)

        def stats(self):
            return real.stats()

    mpc.solver = Flag()

    def interrupt():
        entered.wait(10)
        time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        mpc.solve(MODEL.initial_state(), 0.0, 150.0)
    assert time.perf_counter() - t0 < 30


def test_deferred_signals_restore_the_handlers_and_deliver_sigterm_to_its_own_handler():
    from sma_lab import _signals

    seen = []

    def on_term(signum, frame):
        seen.append(signum)

    before_int = signal.getsignal(signal.SIGINT)
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        with _signals.deferred_signals():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
            assert seen == []  # held back while the block runs
        assert seen == [signal.SIGTERM]
        assert signal.getsignal(signal.SIGTERM) is on_term
        assert signal.getsignal(signal.SIGINT) is before_int
    finally:
        signal.signal(signal.SIGTERM, old)


class _InterruptingConversion:
    """casadi.DM_from_array (CasADi's callback converting a numpy argument) signalled once in its call."""

    def __init__(self, real):
        self.real, self.calls = real, 0

    def __call__(self, *a, **kw):
        self.calls += 1
        if self.calls == 1:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the KeyboardInterrupt is raised here, inside CasADi's conversion
        return self.real(*a, **kw)


def _interrupting_conversion(monkeypatch):
    import casadi

    spy = _InterruptingConversion(casadi.DM_from_array)
    monkeypatch.setattr(casadi, "DM_from_array", spy)
    return spy


def test_casadi_itself_swallows_a_ctrl_c_met_while_converting_numpy(monkeypatch):
    # why numeric calls go through numpy buffers (sma_lab._casadi_eval): a plain call returns as
    # if nothing happened (if CasADi one day stops swallowing it, this test says so)
    import casadi as ca

    x = ca.SX.sym("x", 2)
    f = ca.Function("f", [x], [2 * x])
    spy = _interrupting_conversion(monkeypatch)
    assert np.allclose(np.asarray(f(np.array([1.0, 2.0]))).ravel(), [2.0, 4.0])
    assert spy.calls >= 1


@pytest.mark.parametrize("where", ["ekf_jacobian", "mpc_plan", "mpc_solve", "rti_solve"])
def test_numeric_calls_enter_no_python_where_casadi_could_drop_a_ctrl_c(monkeypatch, where):
    # the places where sma-lab reproduce lost a Ctrl-C (1 run in ~20): the EKF's Jacobian and the
    # MPC's plan; a solve converts nothing either (its Ctrl-C is deferred by call_solver)
    from sma_lab.models.augmented import AugmentedModel
    from sma_lab.params import PAPER

    aug = AugmentedModel(PAPER)
    mpc = MPC(aug) if where.startswith("mpc") else None
    rti = RTIMPC(aug) if where == "rti_solve" else None
    x = aug.initial_state()
    aug.jacobian(x, 0.2)  # built before the spy: building converts numpy (deferred, next test)
    spy = _interrupting_conversion(monkeypatch)
    if where == "ekf_jacobian":
        aug.jacobian(x, 0.2)
    elif where == "mpc_plan":
        mpc._result(np.zeros(mpc.problem.nz), mpc._params(x, 0.0, 110.0), True, 1, 0.0, "")
    elif where == "mpc_solve":
        assert mpc.solve(x, 0.0, 110.0).success
    else:
        assert rti.solve(x, 0.0, 110.0).success
    assert spy.calls == 0


def test_a_ctrl_c_while_the_casadi_model_is_built_stops_the_build(monkeypatch):
    from sma_lab.models.augmented import AugmentedModel
    from sma_lab.params import PAPER

    spy = _interrupting_conversion(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        AugmentedModel(PAPER).casadi()
    assert spy.calls >= 1


def test_deferred_blocks_nest_and_an_ignored_signal_stays_ignored():
    from sma_lab import _signals

    old = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with pytest.raises(KeyboardInterrupt):
            with _signals.deferred_signals() as outer:
                with _signals.deferred_signals() as inner:
                    os.kill(os.getpid(), signal.SIGINT)
                    os.kill(os.getpid(), signal.SIGTERM)  # ignored: not recorded, not delivered
                    time.sleep(0.01)
                    assert inner == [signal.SIGINT]
                assert outer == [signal.SIGINT]  # handed on, not yet delivered
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGTERM, old)


def _busy(seconds):
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        pass


def test_a_ctrl_c_dropped_in_a_finalizer_is_delivered_again(monkeypatch):
    # a Ctrl-C whose KeyboardInterrupt is raised in a weakref callback (the garbage collector's
    # work, e.g. matplotlib's weak sets) is dropped by Python: seen in sma-lab reproduce as exit 0
    import weakref

    from sma_lab._signals import redelivered_signals

    class Obj:
        pass

    def finalizer(ref):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler raises here, inside the callback

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    with redelivered_signals():
        obj = Obj()
        ref = weakref.ref(obj, finalizer)
        with pytest.raises(KeyboardInterrupt):
            del obj
            _busy(5.0)
        assert ref() is None and seen == []  # delivered, not reported as ignored


def test_the_finalizer_hook_passes_other_exceptions_on_and_is_removed_after(monkeypatch):
    from sma_lab._signals import redelivered_signals

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    with redelivered_signals():
        err = ValueError("from a finalizer")
        sys.unraisablehook(type("U", (), {"exc_value": err})())
    assert [u.exc_value for u in seen] == [err]
    assert sys.unraisablehook == seen.append


def test_solves_still_work_in_a_worker_thread():
    out = {}

    def work():
        out["step"] = MPC(MODEL).solve(*_args())

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert out["step"].success


# --- the command line, end to end -------------------------------------------------------------------
def _start(argv, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    # a child of a test runner may inherit SIGINT ignored; a terminal's process has the default
    return subprocess.Popen([sys.executable, "-m", "sma_lab.cli", *argv], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for_line(proc, text, timeout=120):
    """Lines of stdout up to the first containing text (the process's progress report)."""
    lines = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    proc.kill()
    raise AssertionError(f"no line with {text!r}: {lines} {proc.stderr.read()}")


def test_sigint_during_reproduce_control_exits_130_and_keeps_results_json(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    old = {"sma_lab_version": "0", "quick": False, "control": {"mpc_failures": 7},
           "timings_s": {"control": 1.0}}
    (out / "results.json").write_text(json.dumps(old, indent=2) + "\n")
    (out / "control_figure12_paper.png").write_bytes(b"an earlier figure")
    (out / "report.html").write_text("<!doctype html><html><head><meta charset='utf-8'><title>sma-lab report"
                                     "</title></head><body>an earlier report</body></html>\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # the full section (minutes long), not --quick: on a fast host a quick section could end before
    # the signal, and the run must be stopped, not finished
    proc = _start(["reproduce", "--out", str(out), "--section", "control"], tmp_path)
    _wait_for_line(proc, "section control")
    time.sleep(8.0)  # into the closed-loop runs (PID tuning, then the EKF-MPC's solves)
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("Ctrl-C did not stop sma-lab reproduce") from None
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["sma-lab reproduce: interrupted; nothing was written"], err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no temp files either


def test_sigterm_during_fit_exits_143_and_writes_nothing(tmp_path):
    k = np.arange(5000)  # a long record: the fit runs for a minute
    T = 85 + 55 * np.sin(2 * np.pi * k / 1000)
    data = tmp_path / "long.csv"
    np.savetxt(data, np.c_[T, 0.02 * (1 + np.tanh((T - 80) / 10))], fmt="%.4f", delimiter=",",
               header="Temperature,Strain", comments="")
    out = tmp_path / "fit.json"
    proc = _start(["fit", str(data), "--input", "Temperature", "--output", "Strain", "--json", str(out)],
                  tmp_path)
    _wait_for_line(proc, "fitting")
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.rstrip().endswith("\nsma-lab fit: terminated; nothing was written"), err
    assert "Traceback" not in err
    assert [p.name for p in tmp_path.iterdir()] == ["long.csv"]


def test_interrupted_atomic_write_leaves_no_temp_file(tmp_path, monkeypatch):
    from sma_lab import io

    target = tmp_path / "keep.json"
    target.write_text("old")

    def boom(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(io.os, "fsync", boom)
    with pytest.raises(KeyboardInterrupt):
        io.atomic_write_text(target, "new", overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["keep.json"]
    assert target.read_text() == "old"


def test_a_ctrl_c_that_casadi_reports_as_a_system_error_still_exits_130(monkeypatch, tmp_path, capsys):
    # seen in sma-lab reproduce: the SIGINT landed in DM.__array__, which raised SystemError from it
    from sma_lab import cli

    def interrupted_in_a_conversion(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise SystemError("<function DM.__array__> returned a result with an exception set") from e

    def broken(args):
        raise SystemError("a real fault")

    monkeypatch.setattr(cli, "_cmd_reproduce", interrupted_in_a_conversion)
    assert cli.main(["reproduce", "--out", str(tmp_path / "r")]) == 130
    assert "sma-lab reproduce: interrupted; nothing was written" in capsys.readouterr().err
    monkeypatch.setattr(cli, "_cmd_reproduce", broken)
    with pytest.raises(SystemError, match="a real fault"):  # any other SystemError is not hidden
        cli.main(["reproduce", "--out", str(tmp_path / "r")])


def _drop_a_ctrl_c_in_a_finalizer_then_work():
    import weakref

    class Obj:
        pass

    def finalizer(ref):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler raises here, inside the callback, and Python drops it

    obj = Obj()
    ref = weakref.ref(obj, finalizer)
    del obj
    assert ref() is None
    _busy(5.0)


@pytest.mark.parametrize("where", ["warm", "command"])
def test_the_command_line_stops_on_a_ctrl_c_dropped_in_a_finalizer(monkeypatch, tmp_path, capsys, where):
    # seen in sma-lab reproduce (exit 0 after the whole run): in numba's warm-up, an import lock's
    # weakref callback and llvmlite's ctypes callback; later, matplotlib's weak sets
    from sma_lab import cli
    from sma_lab.models import _compiled

    ran = []
    monkeypatch.setattr(_compiled, "warm", _drop_a_ctrl_c_in_a_finalizer_then_work if where == "warm"
                        else lambda: None)
    monkeypatch.setattr(cli, "_cmd_reproduce", lambda args: ran.append(1) or (
        _drop_a_ctrl_c_in_a_finalizer_then_work() if where == "command" else 0))
    assert cli.main(["reproduce", "--out", str(tmp_path / "r")]) == 130
    assert capsys.readouterr().err.strip() == "sma-lab reproduce: interrupted; nothing was written"
    assert ran == ([] if where == "warm" else [1])


def test_python_m_exits_130_after_a_ctrl_c_that_left_an_eval(tmp_path):
    # CPython marks a KeyboardInterrupt leaving eval()'d code (numpy.f2py's import evaluates
    # strings) as unhandled even when main handles it; `python -m` then died by SIGINT (-2 here),
    # after printing the interrupted line, on about one Ctrl-C in eight during numba's warm-up
    (tmp_path / "interrupt_in_eval.py").write_text(
        "import sys\n"
        "from sma_lab import cli\n"
        "def interrupted_in_an_eval(args):\n"
        "    eval('(_ for _ in ()).throw(KeyboardInterrupt)')\n"
        "cli._cmd_reproduce = interrupted_in_an_eval\n"
        "if __name__ == '__main__':\n"
        "    sys.exit(cli.main(['reproduce', '--out', sys.argv[1]]))\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    proc = subprocess.run([sys.executable, "-m", "interrupt_in_eval", str(tmp_path / "r")], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == "sma-lab reproduce: interrupted; nothing was written"


def test_main_restores_the_sigterm_handler(tmp_path):
    from sma_lab.cli import main

    before = signal.getsignal(signal.SIGTERM)
    main(["reproduce", "--out", str(tmp_path / "r"), "--section", "nonsense"])
    assert signal.getsignal(signal.SIGTERM) is before


def test_sigterm_during_an_atomic_write_leaves_a_whole_file_and_no_temp_file(tmp_path):
    # a slow disk: fsync takes a second; SIGTERM arrives meanwhile, in a process without handlers
    code = ("import os, sys, time; from sma_lab import io; real = os.fsync\n"
            "def slow(fd):\n    print('writing', flush=True); time.sleep(1.0); real(fd)\n"
            "io.os.fsync = slow\n"
            "io.atomic_write_text(sys.argv[1], 'new ' * 1000, overwrite=True)\n"
            "time.sleep(30)\n")
    target = tmp_path / "a.txt"
    target.write_text("old")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", code, str(target)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().strip() == "writing"
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGTERM  # the signal's own action, once the file is whole
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]
    assert target.read_text() == "new " * 1000


def test_an_interrupted_tune_says_its_document_is_as_it_was_and_what_the_cache_keeps(monkeypatch, tmp_path,
                                                                                      capsys):
    from sma_lab import cli, io, tuning_protocol

    out, cache = tmp_path / "t.json", tmp_path / "cache"
    out.write_text("old", encoding="utf-8")

    def tune(*a, cache=None, **kw):  # a run whose sweep kept some points, interrupted before the end
        io.atomic_write_text(Path(cache) / "points.csv", "x\n", overwrite=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(tuning_protocol, "tune", tune)
    assert cli.main(["tune", "--quick", "--out", str(out), "--cache", str(cache)]) == 130
    err = capsys.readouterr().err.strip()
    assert err == (f"sma-lab tune: interrupted; {out} is as it was; the runs so far are kept in {cache} "
                   "(the same command computes only the missing ones)")
    assert out.read_text(encoding="utf-8") == "old"

    def tune_written(*a, out=None, **kw):  # interrupted after its document was put in place
        io.atomic_write_text(out, "new", overwrite=True)
        raise KeyboardInterrupt

    monkeypatch.setattr(tuning_protocol, "tune", tune_written)
    assert cli.main(["tune", "--quick", "--out", str(out)]) == 130
    assert capsys.readouterr().err.strip() == f"sma-lab tune: interrupted; {out} was written"
