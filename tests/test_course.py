"""Teaching kit: exercises, student copies (solutions gone, self-checks failing) and the site.

The course's own notebooks are graded both ways in tests/test_grading.py."""

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from sma_lab.course import (
    STUDENT_MARK,
    build_site,
    cells_digest,
    edited_copy,
    exercise_section,
    exercises,
    has_solution_code,
    make_student,
    student_copy,
)

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
ALL = sorted(NOTEBOOKS.glob("*.ipynb"))


def _toy():
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_markdown_cell("# Toy\n## What you will learn\n- squares"),
        nbformat.v4.new_code_cell("import math\n%matplotlib inline\nimport matplotlib.pyplot as plt"),
        nbformat.v4.new_code_cell("plt.plot([1, 2, 3]); plt.xlabel('k'); plt.ylabel('k^2'); plt.show()"),
        nbformat.v4.new_markdown_cell("## Exercises\n1. square 3"),
        nbformat.v4.new_code_cell("def sq(x):\n    # BEGIN SOLUTION\n    return x * x\n    # END SOLUTION\n"),
        nbformat.v4.new_code_cell("# SELF-CHECK\nassert sq(3) == 9"),
    ]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


def _run(nb, cwd):
    nb = nbformat.from_dict(nb)
    NotebookClient(nb, timeout=300, kernel_name="python3", allow_errors=True,
                   resources={"metadata": {"path": str(cwd)}}).execute()
    return nb


def _errors(cell):
    return [o for o in cell.get("outputs", []) if o.get("output_type") == "error"]


def test_student_copy_replaces_the_solution_and_keeps_the_rest():
    nb = _toy()
    st = student_copy(nb)
    src = st.cells[4].source
    assert "return x * x" not in src and 'raise NotImplementedError("Exercise 1")' in src
    assert src.startswith('def sq(x):\n    # YOUR CODE HERE\n    raise NotImplementedError("Exercise 1")')
    assert not has_solution_code(st) and has_solution_code(nb)
    assert st.metadata[STUDENT_MARK] == {"cells": cells_digest(st)} and not edited_copy(st)
    assert [e.check_cell for e in exercises(nb)] == [5]


def test_unbalanced_markers_are_reported():
    nb = _toy()
    nb.cells[4].source = "# BEGIN SOLUTION\nx = 1\n"
    with pytest.raises(ValueError, match="END SOLUTION"):
        exercises(nb)


def test_self_checks_pass_for_instructor_and_fail_for_student(tmp_path):
    ran = _run(exercise_section(_toy()), tmp_path)
    assert not _errors(ran.cells[-1])
    ran = _run(exercise_section(student_copy(_toy())), tmp_path)
    assert _errors(ran.cells[-1])


def test_make_student_never_replaces_a_file_it_did_not_write(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    nbformat.write(_toy(), src / "toy.ipynb")
    out = tmp_path / "student"
    make_student(src, out)
    make_student(src, out)  # its own copies may be refreshed
    nbformat.write(_toy(), out / "toy.ipynb")  # an instructor's file lands there
    with pytest.raises(FileExistsError, match="not a student copy"):
        make_student(src, out)
    with pytest.raises(FileExistsError, match="not a student copy"):
        make_student(src, out, force=True)


def test_make_student_keeps_a_students_work_unless_forced(tmp_path, capsys):
    from sma_lab.cli import main

    src = tmp_path / "src"
    src.mkdir()
    nbformat.write(_toy(), src / "toy.ipynb")
    nbformat.write(_toy(), src / "toy2.ipynb")
    out = tmp_path / "student"
    make_student(src, out)
    ran = nbformat.read(out / "toy.ipynb", as_version=4)  # run: outputs differ, cells do not
    ran.cells[4].outputs = [nbformat.v4.new_output("stream", text="hi\n")]
    nbformat.write(ran, out / "toy.ipynb")
    make_student(src, out)
    work = nbformat.read(out / "toy.ipynb", as_version=4)
    stub = 'raise NotImplementedError("Exercise 1")'
    work.cells[4].source = work.cells[4].source.replace(stub, "return x * x")
    nbformat.write(work, out / "toy.ipynb")
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    assert main(["student", "--src", str(src), "--out", str(out)]) == 2
    assert "toy.ipynb: edited since written" in capsys.readouterr().err
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before  # nothing written, toy2 neither
    legacy = nbformat.read(out / "toy2.ipynb", as_version=4)  # an earlier version's mark: no digest
    legacy.metadata[STUDENT_MARK] = True
    assert not edited_copy(legacy)
    assert main(["student", "--src", str(src), "--out", str(out), "--force"]) == 0
    assert "return x * x" not in nbformat.read(out / "toy.ipynb", as_version=4).cells[4].source


def test_answers_refuses_what_it_cannot_record_before_any_run(tmp_path, capsys):
    from sma_lab.cli import main

    def refused(argv, *words):
        rc = main(["answers", *argv])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and all(w in err for w in words), err

    out = tmp_path / "answers.json"
    refused(["--notebook", "nonexistent", "--out", str(out)], "no notebook 'nonexistent'", "02_gpi_vs_sgpi")
    refused(["--src", str(tmp_path / "nosrc"), "--out", str(out)], "not a folder of notebooks")
    refused(["--src", str(tmp_path), "--out", str(out)], "no notebooks in")
    assert not out.exists()
    for text in ("[1]\n", "not json\n"):
        out.write_text(text)
        refused(["--notebook", "02_gpi_vs_sgpi", "--out", str(out)], str(out), "not an answers table")
        assert out.read_text() == text


def test_site_pages_have_their_figures_and_a_toc(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    nbformat.write(_toy(), src / "toy.ipynb")
    pages = build_site(src, tmp_path / "site")
    assert pages == {"toy.html": {"figures": 1, "image_outputs": 1}}
    index = (tmp_path / "site" / "index.html").read_text()
    assert 'href="toy.html"' in index and "Toy" in index
    page = (tmp_path / "site" / "toy.html").read_text()
    assert re.search(r"<title>[^<]*Toy[^<]*</title>", page), re.findall(r"<title>.*?</title>", page)


def test_course_pages_carry_every_figure(tmp_path):
    pages = build_site(NOTEBOOKS, tmp_path / "site", names=["00_start_here"])  # a lesson with a widget
    assert set(pages) == {"00_start_here.html"}
    for name, p in pages.items():
        assert p["image_outputs"] >= 3, name  # every lesson draws, widgets included
        assert p["figures"] == p["image_outputs"], name
        page = (tmp_path / "site" / name).read_text()
        assert "&lt;matplotlib." not in page and "<matplotlib." not in page, name  # no stray reprs


def test_no_progress_bar_residue_when_tqdm_is_disabled(monkeypatch, capsys):
    # `sma-lab site` sets TQDM_DISABLE, so a static page keeps no "PSO: 0%" line
    import numpy as np

    from sma_lab import identify as idf

    def sphere(X):
        return np.sum(np.asarray(X) ** 2, axis=1)

    opts = idf.PSOOptions(n_particles=4, iters=3, progress=True)
    monkeypatch.setenv("TQDM_DISABLE", "1")
    idf.pso(sphere, [-1.0], [1.0], opts, seed=0)
    assert "PSO" not in capsys.readouterr().err
    monkeypatch.delenv("TQDM_DISABLE")
    idf.pso(sphere, [-1.0], [1.0], opts, seed=0)
    assert "PSO" in capsys.readouterr().err  # the bar is there when asked for


def test_a_self_check_run_before_its_exercise_says_so_in_one_line(tmp_path):
    """The check cell names an answer the exercise has not defined: one line naming the exercise
    and the name, not a traceback. Any other NameError keeps IPython's traceback."""
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(c) for c in (
        '# SELF-CHECK\nfrom sma_lab.selfcheck import check\n\ncheck("02.3", eps_star=eps_star, rtol=0.05)',
        "undefined_here + 1",
        "def f():\n    return nope\n",
        "# SELF-CHECK\nf()",
    )]
    ran = _run(nb, tmp_path)
    (hint,), (plain,), (inner,) = (_errors(ran.cells[i]) for i in (0, 1, 3))
    assert hint["ename"] == "NameError" and len(hint["traceback"]) == 1
    assert hint["traceback"][0].startswith("NameError: `eps_star` is not defined yet: Exercise 3 is not done")
    plain_text = {}
    for err, name in ((plain, "undefined_here"), (inner, "nope")):
        text = plain_text[name] = re.sub(r"\x1b\[[0-9;]*m", "", "\n".join(err["traceback"]))
        assert "Traceback (most recent call last)" in text and f"name '{name}' is not defined" in text
        assert "is not done" not in text
    assert "Cell In[3], line 2, in f()" in plain_text["nope"]


def test_answers_interrupted_leave_the_answer_file_as_it_was(tmp_path, monkeypatch):
    """A notebook's old entries are replaced only once its run has gone through: a Ctrl-C (or a
    failing cell) during the run leaves the answer file byte for byte, and no staged copy behind.
    It dropped that notebook's entries before the run."""
    import json as _json

    from sma_lab import course
    from sma_lab.selfcheck import RECORD_ENV

    src = tmp_path / "src"
    src.mkdir()
    nb = _toy()
    nb.cells[5].source = '# SELF-CHECK\nfrom sma_lab.selfcheck import check\n\ncheck("09.1", v=sq(3))'
    nbformat.write(nb, src / "09_toy.ipynb")
    answers = tmp_path / "answers.json"
    answers.write_text(_json.dumps({"09.1": {"old": 1}, "02.1": {"kept": 1}}, indent=1) + "\n")
    before = answers.read_bytes()

    def interrupted(nb, cwd, timeout, env):
        stage = Path(env[RECORD_ENV])
        assert stage != answers and "09.1" not in _json.loads(stage.read_text())  # staged, entries dropped
        stage.write_text(_json.dumps({"02.1": {"kept": 1}, "09.1": {"half": 1}}))
        raise KeyboardInterrupt

    monkeypatch.setattr(course, "_execute", interrupted)
    with pytest.raises(KeyboardInterrupt):
        course.record_answers(src, answers)
    assert answers.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["answers.json", "src"]

    def recorded(nb, cwd, timeout, env):
        stage = Path(env[RECORD_ENV])
        table = _json.loads(stage.read_text())
        stage.write_text(_json.dumps({**table, "09.1": {"new": 1}}))

    monkeypatch.setattr(course, "_execute", recorded)
    assert course.record_answers(src, answers) == ["09_toy.ipynb"]
    assert _json.loads(answers.read_text()) == {"02.1": {"kept": 1}, "09.1": {"new": 1}}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["answers.json", "src"]
