"""Hostile files and file-system errors: one line naming the file (exit 2), before the long work;
atomic writes that keep modes and leave no temp files; strict JSON; large files on purpose."""

import codecs
import contextlib
import json
import os
import stat
import subprocess
import sys
import tempfile
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sma_lab import io
from sma_lab.cli import main
from sma_lab.identify.fit import MAX_FIT_ROWS

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--particles", "4", "--iters", "2"]


def _loop(n=60):
    T = np.r_[np.linspace(30, 140, n // 2), np.linspace(140, 30, n - n // 2)]
    return T, 0.02 * (1 + np.tanh((T - 80) / 10))


def _csv_text(T, y, t=None, header=("time_s", "Temperature", "Strain"), sep=","):
    t = np.arange(T.size) * 0.1 if t is None else t
    rows = [sep.join(header)] + [sep.join(f"{v:.6g}" for v in r) for r in zip(t, T, y, strict=True)]
    return "\n".join(rows) + "\n"


def _fails(capsys, argv, *words):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"sma-lab {argv[0]}: error: "), err
    for w in words:
        assert w in err, err
    return err


@pytest.fixture
def no_fit(monkeypatch):
    """For a refusal that must come before the fit: the fit itself fails the test if it starts."""
    import sma_lab.identify

    def fit(*a, **k):
        raise AssertionError("the fit started before the input was refused")

    monkeypatch.setattr(sma_lab.identify, "fit", fit)


def _fit(path, out, *extra):
    return ["fit", str(path), "--input", "Temperature", "--output", "Strain", "--json", str(out), *SMALL,
            *extra]


# --- encodings, line ends, quotes ------------------------------------------------------------------
def test_a_bom_does_not_rename_the_first_column_nor_skip_the_time_check(tmp_path, capsys):
    T, y = _loop()
    t = np.arange(T.size) * 0.1
    t[[20, 21]] = t[[21, 20]]
    f = tmp_path / "bom.csv"
    f.write_bytes(codecs.BOM_UTF8 + _csv_text(T, y, t).encode())
    _fails(capsys, _fit(f, tmp_path / "o.json"), "time order", "row 22")
    _fails(capsys, _fit(f, tmp_path / "o.json", "--time", "time_s"), "time order")
    good = tmp_path / "bom_ok.csv"
    good.write_bytes(codecs.BOM_UTF8 + _csv_text(T, y).encode())
    assert list(io.load_table(good)) == ["time_s", "Temperature", "Strain"]


@pytest.mark.parametrize("newline", ["\r\n", "\r"])
def test_crlf_and_cr_line_ends_load(tmp_path, newline):
    T, y = _loop()
    f = tmp_path / "f.csv"
    f.write_bytes(_csv_text(T, y).replace("\n", newline).encode())
    tab = io.load_table(f)
    assert list(tab) == ["time_s", "Temperature", "Strain"] and tab["Temperature"].size == T.size
    assert tab["Strain"].tolist() == [float(f"{v:.6g}") for v in y]


def test_quoted_headers_and_fields_load(tmp_path):
    T, y = _loop()
    text = _csv_text(T, y, header=('"time_s"', '"Temperature"', '"Strain"'))
    lines = text.splitlines()
    lines[3] = ",".join(f'"{v}"' for v in lines[3].split(","))
    f = tmp_path / "q.csv"
    f.write_text("\n".join(lines) + "\n")
    tab = io.load_table(f)
    assert list(tab) == ["time_s", "Temperature", "Strain"]
    assert tab["Temperature"][2] == pytest.approx(T[2], rel=1e-5)
    ws = tmp_path / "q.txt"
    ws.write_text('"T [degC]" "strain [-]"\n1 2\n3 4\n')
    assert list(io.load_table(ws)) == ["T [degC]", "strain [-]"]


def test_latin1_file_loads_and_its_header_can_be_named(tmp_path, capsys):
    T, y = _loop()
    f = tmp_path / "latin1.csv"
    f.write_bytes(_csv_text(T, y, header=("time_s", "Temperatur °C", "Dehnung")).encode("latin-1"))
    assert list(io.load_table(f))[1] == "Temperatur °C"
    out = tmp_path / "o.json"
    assert main(["fit", str(f), "--input", "Temperatur °C", "--output", "Dehnung", "--json", str(out),
                 *SMALL]) == 0
    assert json.loads(out.read_text())["n_samples"] == T.size


@pytest.mark.parametrize("data, word", [
    (codecs.BOM_UTF16_LE + "a,b\n1,2\n".encode("utf-16-le"), "UTF-16"),
    (b"a,b\n1,\x002\n", "NUL"),
])
def test_utf16_or_nul_bytes_give_one_line_naming_the_file(tmp_path, capsys, data, word):
    f = tmp_path / "odd.csv"
    f.write_bytes(data)
    with pytest.raises(ValueError) as e:
        io.load_table(f)
    msg = str(e.value)
    assert msg.startswith(str(f)) and word in msg.replace(str(f), "") and "\n" not in msg
    _fails(capsys, ["fit", str(f), "--input", "a", "--output", "b", "--json", str(tmp_path / "o.json")],
           str(f), word)


_NAME = st.text(st.characters(codec="latin-1", exclude_characters=',"#\r\n\x00\x0b\x0c\x1c\x1d\x1e\x85'),
                min_size=1, max_size=8).map(str.strip).filter(lambda s: s and not _is_number(s))


def _is_number(s):
    try:
        float(s)
    except ValueError:
        return False
    return True


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(names=st.lists(_NAME, min_size=2, max_size=4, unique=True),
       values=st.lists(st.floats(-1e12, 1e12, allow_nan=False), min_size=1, max_size=12),
       encoding=st.sampled_from(["utf-8", "utf-8-sig", "latin-1"]),
       newline=st.sampled_from(["\n", "\r\n", "\r"]), quote=st.booleans(), careful=st.booleans())
def test_load_table_round_trips_any_header_encoding_line_end_and_quoting(tmp_path_factory, names, values,
                                                                        encoding, newline, quote, careful):
    # Latin-1 text whose bytes also spell UTF-8 ("\u00c2\x80" is the UTF-8 of "\x80") is read as
    # UTF-8, the loader's rule (tested below): such headers do not round-trip and are left out here
    header = ",".join(names)
    assume(encoding != "latin-1" or header.isascii() or not _valid_utf8(header.encode("latin-1")))
    n = len(names)
    rows = [values[i:i + n] for i in range(0, len(values) - n + 1, n)] or [[0.0] * n]
    q = (lambda s: f'"{s}"') if quote else (lambda s: s)
    lines = [",".join(q(x) for x in names)] + [",".join(q(repr(v)) for v in r) for r in rows]
    f = tmp_path_factory.mktemp("rt") / "t.csv"
    f.write_bytes(newline.join(lines).encode(encoding) + newline.encode())
    # numpy's reader and the careful line-by-line one read the same numbers
    with mock.patch.object(io, "_fast_rows", lambda *a: None) if careful else contextlib.nullcontext():
        tab = io.load_table(f)
    assert list(tab) == names
    for j, name in enumerate(names):
        assert tab[name].tolist() == [r[j] for r in rows]


def _valid_utf8(b: bytes) -> bool:
    try:
        b.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def test_a_latin1_line_that_is_also_valid_utf8_is_read_as_utf8_and_one_that_is_not_as_latin1(tmp_path):
    f = tmp_path / "t.csv"
    # "\u00c3\u00a9" in Latin-1 is the bytes C3 A9, which are also the UTF-8 of "\u00e9": no reader
    # can tell the two apart, and the loader's rule (UTF-8 first) reads UTF-8
    f.write_bytes("T_\u00c3\u00a9,y\n1,2\n".encode("latin-1"))
    assert list(io.load_table(f)) == ["T_\u00e9", "y"]
    # "\u00e9" in Latin-1 is the lone byte E9, not UTF-8: read as Latin-1
    f.write_bytes("T_\u00e9,y\n1,2\n".encode("latin-1"))
    assert list(io.load_table(f)) == ["T_\u00e9", "y"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200))
def test_load_table_answers_any_bytes_with_a_table_or_one_value_error_naming_the_file(tmp_path_factory, data):
    f = tmp_path_factory.mktemp("bytes") / "x.csv"
    f.write_bytes(data)
    try:
        tab = io.load_table(f)
    except ValueError as e:
        msg = str(e)
        assert msg.startswith(str(f)) and "\n" not in msg
    else:
        assert all(np.all(np.isfinite(v)) for v in tab.values())


# --- numbers that do not fit in a double's squares --------------------------------------------------
@pytest.mark.parametrize("scale, word", [(1e300, "1e+100"), (1e-300, "1e-100")])
@pytest.mark.parametrize("model", [["--model", "gpi"], ["--no-refine"], []])
def test_outputs_near_the_limits_of_double_precision_are_refused_before_the_fit(tmp_path, capsys, scale,
                                                                             word, model, no_fit):
    T, y = _loop()
    f = tmp_path / "f.csv"
    f.write_text(_csv_text(T, y * scale))
    out = tmp_path / "o.json"
    _fails(capsys, _fit(f, out, *model), str(f), "'Strain'", word)
    assert not out.exists()


def test_a_huge_input_column_is_refused_too(tmp_path, capsys):
    T, y = _loop()
    f = tmp_path / "f.csv"
    f.write_text(_csv_text(T * 1e300, y))
    _fails(capsys, _fit(f, tmp_path / "o.json"), "'Temperature'", "1e+100")


def test_fit_json_is_strict_and_the_library_refuses_such_records():
    from sma_lab.identify import fit

    T, y = _loop()
    with pytest.raises(ValueError, match="y"):
        fit(T, y * 1e-300, "gpi")


# --- outputs: refused before the work, never replacing the input --------------------------------------
def test_json_naming_the_input_is_refused_even_with_force(tmp_path, capsys, monkeypatch):
    T, y = _loop()
    f = tmp_path / "data.csv"
    f.write_text(_csv_text(T, y))
    before = f.read_bytes()
    _fails(capsys, _fit(f, f, "--force"), "is the input file")
    monkeypatch.chdir(tmp_path)
    os.symlink(f, tmp_path / "alias.json")
    (tmp_path / "sub").mkdir()
    _fails(capsys, _fit("data.csv", "./sub/../alias.json", "--force"), "is the input file")
    _fails(capsys, _fit("data.csv", "data.csv", "--force"), "is the input file")
    assert f.read_bytes() == before


@pytest.mark.parametrize("bad, word", [("", "empty"), (".", "folder")])
def test_json_that_is_empty_or_a_folder_exits_2(tmp_path, capsys, monkeypatch, bad, word):
    T, y = _loop()
    f = tmp_path / "data.csv"
    f.write_text(_csv_text(T, y))
    monkeypatch.chdir(tmp_path)
    _fails(capsys, _fit(f, bad, "--force"), "--json", word)
    (tmp_path / "dir.json").mkdir()
    _fails(capsys, _fit(f, tmp_path / "dir.json", "--force"), "folder")


@pytest.mark.parametrize("argv, word", [
    (["compare", "--json", "{d}", "--force", "--quick"], "folder"),
    (["compare", "--json", "{fifo}", "--force", "--quick"], "not a regular file"),
    (["compare", "--json", "{d}/c.json", "--rig", "{d}", "--quick"], "is a folder"),
    (["rig-data", "--out", "{d}", "--force"], "folder"),
    (["rig-data", "--out", "{fifo}", "--force"], "not a regular file"),
])
def test_other_commands_refuse_bad_outputs_before_their_work(tmp_path, capsys, argv, word):
    # a named pipe of the test's own stands for a device such as /dev/null: code without the
    # check renames over it, which must never happen to a real device
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    _fails(capsys, [a.format(d=tmp_path, fifo=fifo) for a in argv], word)


def test_input_and_output_must_be_different_columns(tmp_path, capsys):
    T, y = _loop()
    f = tmp_path / "data.csv"
    f.write_text(_csv_text(T, y))
    out = str(tmp_path / "o.json")
    _fails(capsys, ["fit", str(f), "--input", "Strain", "--output", "Strain", "--json", out], "same column")


def test_json_under_a_file_exits_2_before_the_fit(tmp_path, capsys, no_fit):
    T, y = _loop()
    f = tmp_path / "data.csv"
    f.write_text(_csv_text(T, y))
    _fails(capsys, _fit(f, tmp_path / "data.csv" / "o.json"), "not a folder")


def _unwritable_dir(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    for cand in (d, Path("/sys")):
        try:
            fd, name = tempfile.mkstemp(dir=cand)
        except OSError:
            return cand
        os.close(fd)
        os.unlink(name)
    pytest.skip("no folder here refuses writes (running as root without a read-only mount)")


def test_a_read_only_output_folder_is_reported_before_the_fit(tmp_path, capsys, no_fit):
    T, y = _loop()
    f = tmp_path / "data.csv"
    f.write_text(_csv_text(T, y))
    ro = _unwritable_dir(tmp_path)
    err = _fails(capsys, _fit(f, ro / "o.json", "--iters", "100000"), "cannot write")
    assert str(ro) in err


def test_an_unreadable_input_exits_2_naming_it(tmp_path, capsys, monkeypatch):
    T, y = _loop()
    f = tmp_path / "data.csv"
    f.write_text(_csv_text(T, y))
    if os.geteuid() != 0:
        f.chmod(0)
    else:  # root reads anything: make open() answer as it would for another user
        import builtins

        real_open = builtins.open

        def guarded(file, *a, **k):
            if Path(file) == f:
                raise PermissionError(13, "Permission denied", str(file))
            return real_open(file, *a, **k)

        monkeypatch.setattr(builtins, "open", guarded)
    _fails(capsys, _fit(f, tmp_path / "o.json"), str(f), "permission denied")
    _fails(capsys, _fit(tmp_path, tmp_path / "o.json"), "is a folder")


# --- reproduce: its folder and an earlier results.json ----------------------------------------------
def test_reproduce_out_under_a_file_exits_2(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    _fails(capsys, ["reproduce", "--out", str(tmp_path / "f" / "r"), "--section", "model"], "not a folder")
    _fails(capsys, ["reproduce", "--out", str(tmp_path / "f"), "--section", "model"], "not a folder")


@pytest.mark.parametrize("old, word", [("{not json", "not valid JSON"), ("[1, 2]", "JSON object"),
                                       ('{"sma_lab_version": "0", "timings_s": [1]}', "timings_s"),
                                       ('{"my": "earlier results"}', "sma_lab_version")])
def test_a_corrupt_or_foreign_results_json_is_reported_before_any_section_runs(tmp_path, capsys, old, word):
    (tmp_path / "results.json").write_text(old)
    _fails(capsys, ["reproduce", "--out", str(tmp_path), "--section", "model"], "results.json", word)
    assert (tmp_path / "results.json").read_text() == old
    assert not (tmp_path / "model_operators.png").exists()


def test_a_full_run_does_not_replace_what_another_program_wrote(tmp_path, capsys):
    (tmp_path / "results.json").write_text('{"my": "earlier results"}\n')
    _fails(capsys, ["reproduce", "--out", str(tmp_path), "--quick"], "results.json", "sma_lab_version")
    (tmp_path / "results.json").unlink()
    (tmp_path / "report.html").write_text("<html>my own notes</html>")
    _fails(capsys, ["reproduce", "--out", str(tmp_path), "--quick"], "report.html", "not a report")
    assert (tmp_path / "report.html").read_text() == "<html>my own notes</html>"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]


OLD_REPORT = "<!doctype html><html><head><meta charset='utf-8'><title>sma-lab report</title></head></html>\n"


def test_an_interrupted_reproduce_replaces_nothing(tmp_path, monkeypatch):
    from sma_lab import reproduce as rp

    (tmp_path / "results.json").write_text('{"sma_lab_version": "0", "model": {"y0": 1}}\n')
    (tmp_path / "model_operators.png").write_bytes(b"old figure")
    (tmp_path / "report.html").write_text(OLD_REPORT)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = rp.SECTIONS["model"]

    def then_interrupted(out, quick):
        real(out, quick)  # draws its figure, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setitem(rp.SECTIONS, "model", then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce(tmp_path, quick=True, sections=["model"])
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    monkeypatch.setitem(rp.SECTIONS, "model", real)
    rp.reproduce(tmp_path, quick=True, sections=["model"])
    assert (tmp_path / "model_operators.png").read_bytes()[:4] == b"\x89PNG"
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["model_operators.png", "report.html", "results.json"]


def test_reproduce_artefacts_keep_their_mode_and_new_ones_follow_the_umask(tmp_path):
    from sma_lab.reproduce import reproduce

    (tmp_path / "report.html").write_text(OLD_REPORT)
    (tmp_path / "report.html").chmod(0o640)
    old = os.umask(0o022)
    try:
        reproduce(tmp_path, quick=True, sections=["model"])
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == {"report.html": 0o640, "results.json": 0o644, "model_operators.png": 0o644}


# --- atomic writes ---------------------------------------------------------------------------------
def test_atomic_write_keeps_the_targets_mode_and_new_files_follow_the_umask(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")
    p.chmod(0o644)
    io.atomic_write_text(p, "new", overwrite=True)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644 and p.read_text() == "new"
    p.chmod(0o604)
    io.atomic_write_bytes(p, b"newer", overwrite=True)
    assert stat.S_IMODE(p.stat().st_mode) == 0o604
    old = os.umask(0o027)
    try:
        q = io.atomic_write_text(tmp_path / "b.json", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(q.stat().st_mode) == 0o640


def test_a_failed_atomic_write_removes_its_temp_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    p = tmp_path / "a.txt"
    p.write_text("old")

    def fail(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(io.os, "replace", fail)
    with pytest.raises(OSError):
        io.atomic_write_text(p, "new", overwrite=True)
    assert [x.name for x in tmp_path.iterdir()] == ["a.txt"] and p.read_text() == "old"


# --- strict JSON -----------------------------------------------------------------------------------
def test_json_text_refuses_nan_and_infinity_naming_the_key():
    assert json.loads(io.json_text({"a": [1.0, {"b": 2}]})) == {"a": [1.0, {"b": 2}]}
    with pytest.raises(ValueError, match=r"a\[1\]\.b"):
        io.json_text({"a": [1.0, {"b": float("inf")}]})
    with pytest.raises(ValueError, match="rmse"):
        io.json_text({"rmse": float("nan")})


def test_every_json_the_package_writes_goes_through_json_text():
    offenders = []
    for path in sorted((ROOT / "sma_lab").rglob("*.py")):
        for no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if ("json.dump(" in line or "json.dumps(" in line) and "allow_nan=False" not in line:
                offenders.append(f"{path.relative_to(ROOT)}:{no}")
    assert offenders == []


# --- large files -----------------------------------------------------------------------------------
def test_a_million_row_file_is_decimated_with_a_message_in_bounded_memory(tmp_path):
    n = 1_000_000
    period = 20000  # one heating and cooling cycle, repeated
    T = 85 + 55 * np.sin(2 * np.pi * np.arange(period) / period)
    y = 0.02 * (1 + np.tanh((T - 80) / 10))
    block = "".join(f"{a:.3f},{b:.6f}\n" for a, b in zip(T, y, strict=True))
    f = tmp_path / "big.csv"
    f.write_text("Temperature,Strain\n" + block * (n // period))
    small = tmp_path / "small.csv"  # the same fit on a file of MAX_FIT_ROWS rows: the baseline
    small.write_text("Temperature,Strain\n" + "".join(block.splitlines(keepends=True)[:MAX_FIT_ROWS]))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # the child reports its own peak resident memory (VmHWM: this process image only, not the
    # test runner it was forked from)
    code = ("import sys; from sma_lab.cli import main; rc = main(sys.argv[1:]); "
            "print(open('/proc/self/status').read(), file=sys.stderr); sys.exit(rc)")
    if not Path("/proc/self/status").exists():
        pytest.skip("needs Linux's /proc to read the peak memory")
    peaks, stdout = {}, {}
    for name, path in (("small", small), ("big", f)):
        argv = _fit(path, tmp_path / f"{name}.json", "--model", "gpi")
        r = subprocess.run([sys.executable, "-c", code, *argv], env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        peaks[name], stdout[name] = int(r.stderr.split("VmHWM:")[1].split()[0]) / 1024, r.stdout
    step = n // MAX_FIT_ROWS
    assert f"{n} rows, more than --max-rows {MAX_FIT_ROWS}: fitting one row in {step} ({MAX_FIT_ROWS} rows)" \
        in stdout["big"]
    doc = json.loads((tmp_path / "big.json").read_text())
    assert doc["n_samples"] == MAX_FIT_ROWS and doc["rows_in_file"] == n and doc["row_step"] == step
    extra = peaks["big"] - peaks["small"]
    print(f"peak resident memory of `sma-lab fit`: {peaks['big']:.0f} MB on {n} rows, "
          f"{peaks['small']:.0f} MB on {MAX_FIT_ROWS}")
    # what the file's size costs, beside the libraries' fixed ~100-250 MB (numba's LLVM among them):
    # the million rows as two float columns are 16 MB; the unbounded fit took 7.9 GB
    assert extra < 50


def test_a_long_fit_shows_a_progress_bar_on_a_terminal():
    from sma_lab.cli import wants_progress

    assert wants_progress(False, rows=MAX_FIT_ROWS, particles=40, iters=150, tty=True)
    assert not wants_progress(False, rows=500, particles=40, iters=150, tty=True)
    assert not wants_progress(False, rows=MAX_FIT_ROWS, particles=40, iters=150, tty=False)
    assert wants_progress(True, rows=500, particles=4, iters=2, tty=False)


def test_reproduce_hands_compiled_to_the_sections_that_take_it(tmp_path, monkeypatch):
    from sma_lab import reproduce as rp

    assert rp.SECTIONS["control"].options == ("compiled",)  # the real entry names its option
    seen = {}

    def control(out, quick, **opts):
        seen["control"] = opts
        return {}

    def model(out, quick):  # takes no options: must not be handed any
        seen["model"] = True
        return {}

    control.options = ("compiled",)
    monkeypatch.setitem(rp.SECTIONS, "control", control)
    monkeypatch.setitem(rp.SECTIONS, "model", model)
    rp.reproduce(tmp_path, quick=True, sections=["model", "control"], compiled=True)
    assert seen == {"control": {"compiled": True}, "model": True}
    rp.reproduce(tmp_path, quick=True, sections=["control"])
    assert seen["control"] == {}


@pytest.mark.parametrize("argv", [
    ["tune", "--plant", "rig", "--quick", "--only", "PID"],
    ["sweep", "grid.json", "--out", "sw", "--serial"],
])
def test_a_command_whose_extra_is_missing_names_it_before_any_work(argv, tmp_path, capsys, monkeypatch):
    """Without pandas (the 'cluster' extra) tune and sweep stop in one line naming the extra,
    before any run and with nothing written (a traceback came after the first tuning round)."""
    import importlib.util

    monkeypatch.chdir(tmp_path)
    (tmp_path / "grid.json").write_text('{"fixed": {}, "vary": {}}')
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "pandas" else real(name, *a))
    assert main(argv + ["--out", str(tmp_path / "x.json")] if argv[0] == "tune" else argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"sma-lab {argv[0]}: error: needs pandas, of the kit's 'cluster' extra")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid.json"]
