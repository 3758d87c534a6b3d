"""Graded, leak-free exercises: the self-check API, the otter-grader assignment, the published
student set, and the figure rule every notebook run enforces.

The grading test runs only each notebook's exercise section (its first code cell, then the
"## Exercises" section), through the autograder `sma-lab student` builds: the instructor copy
gets full marks, the untouched student copy zero.
"""

import ast
import base64
import json
import os
import re
from pathlib import Path

import matplotlib
import nbformat
import pytest
from matplotlib.figure import Figure

from sma_lab import selfcheck
from sma_lab.course import (
    STUB_MARK,
    _execute,
    _src,
    build_autograder,
    exercise_section,
    exercises,
    grade,
    notebook_prefix,
    otter_tests,
    solution_leaks,
    student_copy,
)
from sma_lab.viz import unlabelled_axes

matplotlib.use("Agg")
ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
STUDENT = ROOT / "student"
# notebooks whose exercises are reworked elsewhere (remove the entry when that lands)
PENDING = {}
# notebooks whose self-checks all compare against hidden values (sma_lab.selfcheck)
HIDDEN = {"00_start_here", "01_thermal_model", "01b_pi_lab", "02_gpi_vs_sgpi", "03_pso_identification",
          "04_observability", "05_ekf", "06_mpc_vs_pid", "07_robustness"}


def _ids(paths):
    return [p.stem for p in paths]


# --- the self-check API -------------------------------------------------------------------------
def test_check_records_then_passes_and_fails_without_revealing(tmp_path, monkeypatch, capsys):
    answers = tmp_path / "answers.json"
    monkeypatch.setenv(selfcheck.RECORD_ENV, str(answers))
    selfcheck.check("99.2", x=0.123456, n=11, flags=[True, False], shift={50: -3.2, 100: 0.0}, atol=1e-3)
    selfcheck.check("99.3", eps=2.5e-3, rtol=0.02)
    monkeypatch.delenv(selfcheck.RECORD_ENV)
    text = answers.read_text()
    assert "0.123" not in text and "2.5e-3" not in text and "0.0025" not in text  # hashes only
    monkeypatch.setenv(selfcheck.ANSWERS_ENV, str(answers))
    capsys.readouterr()
    assert selfcheck.check("99.2", x=0.1239, n=11, flags=[True, False], shift={50: -3.2004, 100: 0.0},
                           atol=1e-3)
    assert capsys.readouterr().out.strip() == "Exercise 2 passed"
    assert selfcheck.check("99.3", eps=2.52e-3, rtol=0.02)
    for bad, what in [({"x": 0.13}, "`x` is not right yet"), ({"n": 10}, "`n` is not right yet"),
                      ({"flags": [True]}, "shape (2,)"), ({"shift": {50: -3.2}}, "keys")]:
        vals = {"x": 0.1235, "n": 11, "flags": [True, False], "shift": {50: -3.2, 100: 0.0}, **bad}
        with pytest.raises(selfcheck.SelfCheckError, match=re.escape(what)) as e:
            selfcheck.check("99.2", atol=1e-3, **vals)
        assert "0.123" not in str(e.value)
        # in a notebook IPython shows this one line instead of the package's frames
        assert e.value._render_traceback_() == [f"SelfCheckError: {e.value}"]
    with pytest.raises(selfcheck.SelfCheckError) as e:  # every wrong value named, in one line
        selfcheck.check("99.2", atol=1e-3, x=0.13, n=10, flags=[True, False], shift={50: -3.2, 100: 0.0})
    assert "`x` is not right yet" in str(e.value) and "`n` is not right yet" in str(e.value)
    assert "flags" not in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(selfcheck.SelfCheckError, match="no stored answer"):
        selfcheck.check("99.9", x=1.0)
    assert not selfcheck.passed("99.3", eps=3e-3, rtol=0.02)


def test_every_check_in_the_notebooks_has_a_recorded_answer():
    table = json.loads(selfcheck.answers_path().read_text())
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for ex in exercises(nb):
            src = _src(nb.cells[ex.check_cell]) if ex.check_cell is not None else ""
            for key in re.findall(r"\bcheck\(\s*[\"']([\w.]+)[\"']", src):
                want = f"{notebook_prefix(path)}.{ex.number}"
                assert key == want, f"{path.name}: exercise {ex.number} checks with key {key}"
                assert key in table, f"{path.name}: no answer recorded for {key} (run `sma-lab answers`)"


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.stem in HIDDEN], ids=lambda p: p.stem)
def test_self_checks_compare_with_hidden_values_and_print_a_pass_line(path):
    nb = nbformat.read(path, as_version=4)
    for ex in exercises(nb):
        src = _src(nb.cells[ex.check_cell])
        # a call of selfcheck's check with the exercise's key (not a comment or a string naming it)
        calls = [n for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Call)
                 and getattr(n.func, "id", getattr(n.func, "attr", None)) == "check"
                 and n.args and isinstance(n.args[0], ast.Constant) and isinstance(n.args[0].value, str)]
        assert calls, f"{path.name} exercise {ex.number}: no selfcheck.check call"


# --- no solution in what students get --------------------------------------------------------
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_nothing_shipped_to_students_contains_a_solution(path, request):
    if path.stem in PENDING:
        request.applymarker(pytest.mark.xfail(reason=PENDING[path.stem], strict=False))
    nb = nbformat.read(path, as_version=4)
    st = student_copy(nb)
    shipped = [_src(c) for c in st.cells] + list(otter_tests(nb, path.stem).values())
    assert not solution_leaks(nb, shipped)
    stubs = [_src(st.cells[e.solution_cell]) for e in exercises(nb)]
    assert all(STUB_MARK in s and "NotImplementedError" in s for s in stubs)


def test_the_leak_finder_finds_a_leak():
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("import numpy as np"),
                nbformat.v4.new_markdown_cell("## Exercises\n**Exercise 1.** the peak"),
                nbformat.v4.new_code_cell("# BEGIN SOLUTION\nbest = find_peak(data, width=0.25)\n"
                                          "# END SOLUTION"),
                nbformat.v4.new_code_cell("# SELF-CHECK\nassert abs(best - find_peak(data, width=0.25)) < 1")]
    found = solution_leaks(nb, [_src(c) for c in student_copy(nb).cells])
    assert any("find_peak" in f for f in found) and any("0.25" in f for f in found)


# --- the published student set -----------------------------------------------------------------
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_the_committed_student_set_is_up_to_date(path):
    target = STUDENT / path.name
    assert target.exists(), f"student/{path.name} is missing: run `make student` and commit student/"
    want = student_copy(nbformat.read(path, as_version=4))
    have = nbformat.read(target, as_version=4)
    assert [(c.cell_type, c.source) for c in have.cells] == [(c.cell_type, c.source) for c in want.cells], \
        f"student/{path.name} differs from notebooks/{path.name}: run `make student` and commit student/"
    assert {p.name for p in STUDENT.glob("*.ipynb")} == {p.name for p in NOTEBOOKS}


# --- the otter-grader assignment: full marks and zero -----------------------------------------
@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids(NOTEBOOKS))
def test_autograder_gives_full_marks_to_the_instructor_and_zero_to_the_student(path, tmp_path, request):
    if path.stem in PENDING:
        request.applymarker(pytest.mark.xfail(reason=PENDING[path.stem], strict=False))
    pytest.importorskip("otter")
    nb = nbformat.read(path, as_version=4)
    n = len(exercises(nb))
    assert 2 <= n <= 4, f"{path.name}: expected 2-4 exercises, found {n}"
    zip_path = build_autograder(nb, path.stem, tmp_path / "autograder.zip")
    for who, copy, want in [("instructor", nb, float(n)), ("student", student_copy(nb), 0.0)]:
        sub = tmp_path / who / path.name
        sub.parent.mkdir()
        part = exercise_section(copy)
        nbformat.write(part, sub)
        score, possible = grade(sub, zip_path)
        assert possible == n
        assert score == want, f"{path.name}: the {who} copy scored {score} of {possible}"


def test_an_autograders_tests_grade_by_the_answers_they_were_built_with(tmp_path, monkeypatch):
    nb = nbformat.read(ROOT / "notebooks" / "01_thermal_model.ipynb", as_version=4)
    src = otter_tests(nb, "01_thermal_model")["01_ex1.py"]
    mod = {}  # the test module, its otter decorator replaced by a plain one
    exec(compile(src.replace("from otter.test_files import test_case",
                             "test_case = lambda **kw: (lambda f: f)"), "01_ex1", "exec"), mod)
    table = json.loads(selfcheck.answers_path().read_text(encoding="utf-8"))
    embedded = json.loads(base64.b64decode(mod["ANSWERS"]))
    assert embedded == {k: v for k, v in table.items() if k.rsplit(".", 1)[0] == "01"} and "01.1" in embedded
    # a grading machine whose installed kit has none of these answers: the embedded ones decide
    monkeypatch.setenv(selfcheck.ANSWERS_ENV, str(tmp_path / "none.json"))
    with pytest.raises(selfcheck.SelfCheckError, match="`Ts_1C` is not right yet"):
        mod["test_self_check"]({"Ts_1C": -1.0})
    assert os.environ[selfcheck.ANSWERS_ENV] == str(tmp_path / "none.json")  # put back as it was


# --- the figure rule ---------------------------------------------------------------------------
def test_unlabelled_axes_finds_each_missing_label():
    fig = Figure()
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1])
    assert unlabelled_axes(fig) == ["axes 1: no x label", "axes 1: no y label"]
    ax.set(xlabel="t [s]", ylabel="T [degC]", title="ok")
    assert unlabelled_axes(fig) == []
    fig = Figure()
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.set_ylabel("T [degC]")
    bottom.set(xlabel="t [s]", ylabel="y [N/m]")
    twin = top.twinx()
    twin.plot([0, 1])
    off = fig.add_axes((0.8, 0.8, 0.1, 0.1))
    off.set_axis_off()
    assert unlabelled_axes(fig) == ["axes 3: no y label"]  # the twin's own y axis
    twin.set_ylabel("current [A]")
    im = bottom.imshow([[0, 1], [1, 0]])
    cb = fig.colorbar(im, ax=bottom)
    assert unlabelled_axes(fig) == ["axes 5: colorbar without a label"]
    cb.set_label("lambda [-]")
    assert unlabelled_axes(fig) == []


def test_a_notebook_with_an_unlabelled_figure_fails_under_the_tests(tmp_path):
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(s) for s in [
        "%matplotlib inline\nimport matplotlib.pyplot as plt",
        "fig, ax = plt.subplots()\nax.plot([1, 2])\nax.set(xlabel='t [s]', ylabel='T [degC]')\nplt.show()",
        "fig, ax = plt.subplots()\nax.plot([1, 2], label='a')\nax.set_xlabel('t [s]')\nplt.show()",
        "fig, ax = plt.subplots()\nax.plot([1, 2], label='a')\nax.set(xlabel='t', ylabel='T')\nax.legend()",
        "fig, ax = plt.subplots()\nax.plot([1, 2], label='a')\nax.set(xlabel='t', ylabel='T')\nax.legend();",
    ]]
    ran = _execute(nb, tmp_path, allow_errors=True)
    errors = [[o for o in c.outputs if o.output_type == "error"] for c in ran.cells]
    assert not errors[0] and not errors[1] and not errors[4]
    assert errors[2] and "no y label" in errors[2][0].evalue
    assert errors[3] and "matplotlib object (Legend)" in errors[3][0].evalue


def test_binder_opens_the_student_set():
    readme = (ROOT / "README.md").read_text()
    badge = re.search(r"mybinder\.org/v2/gh/[^)\s]*labpath=([^)\s&]+)", readme)
    assert badge, "README has no Binder badge with a labpath"
    target = badge.group(1).replace("%2F", "/")
    assert target.startswith("student/") and (ROOT / target).exists(), target
    assert (ROOT / "environment.yml").exists()  # what Binder builds
