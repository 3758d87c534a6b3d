"""Teaching-kit tools: student copies of the notebooks and the static course site.

Exercise convention (every notebook ends with 2-4 exercises):

- the solution sits in a code cell between a line ``# BEGIN SOLUTION`` and a line
  ``# END SOLUTION``; a student copy replaces that block with ``# YOUR CODE HERE`` and
  ``raise NotImplementedError("Exercise N")``, keeping what stands around it;
- the cell after it starts with ``# SELF-CHECK`` and checks the result without containing it
  (``sma_lab.selfcheck.check`` against hashed answers, or assertions on properties): it prints
  ``Exercise N passed`` on the instructor notebook and fails on an untouched student copy;
- the Exercises section (from the markdown heading "## Exercises" on) runs on its own after the
  notebook's first code cell (the imports), so a student can work on it without re-running the
  whole lesson, and the tests can check it quickly both ways.
"""

from __future__ import annotations

import copy
import html
import re
from dataclasses import dataclass
from pathlib import Path

from .io import atomic_write_bytes, atomic_write_text, read_json

BEGIN, END, CHECK = "# BEGIN SOLUTION", "# END SOLUTION", "# SELF-CHECK"
STUB_MARK = "# YOUR CODE HERE"
STUDENT_MARK = "sma_lab_student_copy"
_BLOCK = re.compile(r"^([ \t]*)# BEGIN SOLUTION[^\n]*\n.*?^[ \t]*# END SOLUTION[^\n]*(\n|$)",
                    re.MULTILINE | re.DOTALL)


def _src(cell) -> str:
    s = cell.get("source", "")
    return "".join(s) if isinstance(s, list) else s


@dataclass(frozen=True)
class Exercise:
    number: int
    solution_cell: int  # index of the cell holding the solution block
    check_cell: int | None  # index of its SELF-CHECK cell


def exercises(nb) -> list[Exercise]:
    """The exercises of a notebook, in order; ValueError for unbalanced markers."""
    found = []
    cells = nb["cells"]
    for i, cell in enumerate(cells):
        src = _src(cell)
        if cell["cell_type"] != "code" or BEGIN not in src:
            continue
        if src.count(BEGIN) != src.count(END):
            raise ValueError(f"cell {i}: every '{BEGIN}' needs a matching '{END}'")
        check = next((j for j in range(i + 1, len(cells)) if cells[j]["cell_type"] == "code"), None)
        if check is not None and not _src(cells[check]).lstrip().startswith(CHECK):
            check = None
        found.append(Exercise(len(found) + 1, i, check))
    return found


def exercise_section(nb):
    """A notebook of the first code cell plus everything from the "## Exercises" heading on."""
    cells = nb["cells"]
    start = next((i for i, c in enumerate(cells) if c["cell_type"] == "markdown"
                  and any(ln.strip().lower().startswith("## exercises") for ln in _src(c).splitlines())),
                 None)
    if start is None:
        raise ValueError("the notebook has no '## Exercises' section")
    first = next(i for i, c in enumerate(cells) if c["cell_type"] == "code")
    part = copy.deepcopy(nb)
    part["cells"] = [cells[first]] + cells[start:]
    return part


def strip_outputs(nb):
    """A copy of the notebook without outputs or execution counts."""
    nb = copy.deepcopy(nb)
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            cell["outputs"] = []
            cell["execution_count"] = None
    return nb


def student_copy(nb):
    """The notebook with every solution block replaced by a NotImplementedError stub."""
    nb = strip_outputs(nb)
    for ex in exercises(nb):
        cell = nb["cells"][ex.solution_cell]
        stub = lambda m, n=ex.number: (f"{m.group(1)}{STUB_MARK}\n"
                                       f'{m.group(1)}raise NotImplementedError("Exercise {n}")\n')
        cell["source"] = _BLOCK.sub(stub, _src(cell))
    nb.setdefault("metadata", {})[STUDENT_MARK] = {"cells": cells_digest(nb)}
    return nb


def cells_digest(nb) -> str:
    """A digest of a notebook's cells (their types and sources; not outputs or metadata).

    A student copy records its own (in metadata[STUDENT_MARK]), so that running it leaves the
    digest as it was and editing a cell changes it: make_student then knows a copy that holds
    a student's work.

    Parameters
    ----------
    nb : dict or nbformat.NotebookNode
        The notebook.

    Returns
    -------
    str
        The SHA-256 hex digest.
    """
    import hashlib
    import json

    cells = [[c.get("cell_type", ""), _src(c)] for c in nb.get("cells", [])]
    return hashlib.sha256(json.dumps(cells, allow_nan=False).encode("utf-8")).hexdigest()


def edited_copy(nb) -> bool:
    """Whether a student copy's cells were edited since make_student wrote it.

    Parameters
    ----------
    nb : dict or nbformat.NotebookNode
        A student copy (metadata[STUDENT_MARK]); a copy of an earlier version of the kit marked
        True carries no digest and counts as unedited.

    Returns
    -------
    bool
        True when a cell's type or source differs from what was written.
    """
    mark = nb.get("metadata", {}).get(STUDENT_MARK)
    return isinstance(mark, dict) and mark.get("cells") != cells_digest(nb)


def has_solution_code(nb) -> bool:
    return any(BEGIN in _src(c) or END in _src(c) for c in nb["cells"])


def make_student(src_dir, out_dir, force: bool = False) -> list[Path]:
    """Write student copies of every notebook of src_dir into out_dir.

    A file already in out_dir is replaced only if it is itself a student copy made here (marked
    in its metadata) and holds no edits (edited_copy: its outputs may differ, not its cells);
    anything else there is left alone and reported as an error, before any file is written.

    Parameters
    ----------
    src_dir : str or pathlib.Path
        The instructor notebooks.
    out_dir : str or pathlib.Path
        The student set's folder.
    force : bool
        Replace edited student copies too (never a file that is not a student copy).

    Returns
    -------
    list of pathlib.Path
        Every file written.
    """
    import nbformat

    src_dir, out_dir = Path(src_dir), Path(out_dir)
    nbs = sorted(src_dir.glob("*.ipynb"))
    if not nbs:
        raise ValueError(f"no notebooks in {src_dir}")
    edited = []
    for path in nbs:
        target = out_dir / path.name
        if target.exists():
            old = nbformat.read(target, as_version=4)
            if not old.get("metadata", {}).get(STUDENT_MARK):
                raise FileExistsError(f"{target} exists and is not a student copy; move it away first")
            if edited_copy(old):
                edited.append(target)
    if edited and not force:
        raise FileExistsError(f"{', '.join(map(str, edited))}: edited since written (a student's work?); "
                              "move it away, or pass --force to replace it")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path in nbs:
        target = out_dir / path.name
        nb = student_copy(nbformat.read(path, as_version=4))
        atomic_write_text(target, nbformat.writes(nbformat.from_dict(nb)) + "\n", overwrite=True)
        written.append(target)
    return written


def notebook_prefix(path_or_stem) -> str:
    """The exercise-key prefix of a notebook: ``02_gpi_vs_sgpi.ipynb`` -> ``"02"``.

    Parameters
    ----------
    path_or_stem : str or pathlib.Path
        The notebook's path or name.

    Returns
    -------
    str
        The part of the name before the first underscore.
    """
    return Path(path_or_stem).stem.split("_", 1)[0]


def _execute(nb, cwd, timeout: int = 600, allow_errors: bool = False, env: dict | None = None):
    """Run a notebook in a fresh python3 kernel (extra environment variables in env)."""
    import os

    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.from_dict(copy.deepcopy(nb))
    saved = {k: os.environ.get(k) for k in (env or {})}
    os.environ.update(env or {})
    try:
        NotebookClient(nb, timeout=timeout, kernel_name="python3", allow_errors=allow_errors,
                       resources={"metadata": {"path": str(cwd)}}).execute()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return nb


def uses_selfcheck(nb) -> bool:
    """Whether a SELF-CHECK cell of the notebook calls ``sma_lab.selfcheck.check``."""
    return any(ex.check_cell is not None and re.search(r"\bcheck\(", _src(nb["cells"][ex.check_cell]))
               for ex in exercises(nb))


def record_answers(src_dir, answers, names=None, log=None, timeout: int = 900) -> list[str]:
    """Run the instructor notebooks' exercise sections and record their answers (hashed).

    Every ``sma_lab.selfcheck.check`` call writes its exercise's entry into ``answers`` (the
    entries of a notebook are replaced as a whole, once its run has gone through: an interrupted
    or failed notebook leaves the file as it was).

    Parameters
    ----------
    src_dir : str or pathlib.Path
        The instructor notebooks.
    answers : str or pathlib.Path
        The answer file (JSON), updated in place.
    names : list of str, optional
        Only these notebooks (stems or file names).
    log : callable, optional
        Told about each notebook as it runs.
    timeout : int
        Per-cell timeout [s].

    Returns
    -------
    list of str
        The notebooks recorded.
    """
    import json
    import tempfile

    import nbformat

    from .selfcheck import RECORD_ENV

    src_dir, answers = Path(src_dir), Path(answers).resolve()
    if not src_dir.is_dir():
        raise ValueError(f"{src_dir}: not a folder of notebooks")
    paths = sorted(src_dir.glob("*.ipynb"))
    if names is not None:
        missing = [n for n in names if not any(n in (p.stem, p.name) for p in paths)]
        if missing:
            raise ValueError(f"no notebook {', '.join(map(repr, missing))} in {src_dir} (there: "
                             f"{', '.join(p.stem for p in paths) or 'none'})")
        paths = [p for p in paths if p.stem in names or p.name in names]
    if not paths:
        raise ValueError(f"no notebooks in {src_dir}")
    if answers.exists():  # read before any run: a file that is not an answers table is not replaced
        try:
            table = read_json(answers, "answers table")
        except ValueError as e:
            raise ValueError(f"{e} (not an answers table); give another --out") from None
        if not isinstance(table, dict):
            raise ValueError(f"{answers}: not an answers table (a JSON object of hashed answers); give "
                             "another --out")
    done = []
    for path in paths:
        nb = nbformat.read(path, as_version=4)
        if not uses_selfcheck(nb):
            continue
        prefix = notebook_prefix(path)
        # the run records into a staged copy without this notebook's old entries; the copy replaces
        # the answer file only once the notebook has run through, so an interrupted or failed run
        # leaves the file as it was (the notebooks recorded before it included)
        table = read_json(answers, "answers table") if answers.exists() else {}
        table = {k: v for k, v in table.items() if k.rsplit(".", 1)[0] != prefix}
        with tempfile.TemporaryDirectory() as folder:
            stage = Path(folder) / answers.name
            atomic_write_text(stage, json.dumps(table, indent=1, sort_keys=True, allow_nan=False) + "\n")
            if log is not None:
                log(f"recording {path.name} ...")
            _execute(exercise_section(nb), src_dir, timeout=timeout, env={RECORD_ENV: str(stage)})
            atomic_write_bytes(answers, stage.read_bytes(), overwrite=True)
        done.append(path.name)
    return done


# --- the otter-grader assignment ------------------------------------------------------------------
_OTTER_TEST = '''"""{title}: the exercise's self-check, run on the submission's global environment."""
from otter.test_files import test_case

OK_FORMAT = False
name = {name!r}
points = {points}

SELF_CHECK = {source!r}
# this notebook's answers file as recorded when the autograder was built (salted hashes, no
# solution; base64 so that its tolerances read as no numbers): the grading machine's installed kit
# may carry other answers
ANSWERS = {answers!r}


@test_case(points={points}, hidden=False)
def test_self_check(env):
    import base64
    import os
    import tempfile

    from sma_lab.selfcheck import ANSWERS_ENV

    before = os.environ.get(ANSWERS_ENV)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "answers.json")
        with open(path, "wb") as f:
            f.write(base64.b64decode(ANSWERS))
        os.environ[ANSWERS_ENV] = path
        try:
            exec(compile(SELF_CHECK, {name!r}, "exec"), env)
        finally:
            if before is None:
                os.environ.pop(ANSWERS_ENV, None)
            else:
                os.environ[ANSWERS_ENV] = before
'''

OTTER_REQUIREMENTS = "sma-lab @ git+https://github.com/sma-lab/sma-lab\n"


def otter_tests(nb, stem: str) -> dict[str, str]:
    """The otter-grader test files of a notebook, one per exercise.

    Each test runs the exercise's SELF-CHECK cell (which holds no solution) in the graded
    notebook's environment against this notebook's entries of the answer file in use now
    (``selfcheck.answers_path()``, embedded in the test: an exercise changed and re-recorded with
    ``sma-lab answers`` is graded by its new answers wherever the kit comes from), and is worth
    one point.

    Parameters
    ----------
    nb : dict
        The instructor notebook.
    stem : str
        Its name without ``.ipynb``.

    Returns
    -------
    dict
        {file name: the test file's source}.
    """
    import base64

    from .io import json_text
    from .selfcheck import answers_path

    prefix = notebook_prefix(stem)
    path = answers_path()
    table = read_json(path, "answers table") if path.exists() else {}
    mine = {k: v for k, v in table.items() if k.rsplit(".", 1)[0] == prefix}
    answers = base64.b64encode(json_text(mine).encode("utf-8")).decode("ascii")
    tests = {}
    for ex in exercises(nb):
        if ex.check_cell is None:
            raise ValueError(f"{stem}: exercise {ex.number} has no SELF-CHECK cell")
        name = f"{prefix}_ex{ex.number}"
        tests[f"{name}.py"] = _OTTER_TEST.format(title=f"{stem}, exercise {ex.number}", name=name, points=1,
                                                 source=_src(nb["cells"][ex.check_cell]), answers=answers)
    return tests


def build_autograder(nb, stem: str, out_zip, requirements: str = OTTER_REQUIREMENTS) -> Path:
    """Write an otter-grader 7 autograder zip for one notebook (what ``otter generate`` writes).

    Upload it to Gradescope as the assignment's autograder, or grade locally with
    ``otter run -a ZIP submission.ipynb``. Needs the ``otter-grader`` package.

    Parameters
    ----------
    nb : dict
        The instructor notebook.
    stem : str
        Its name without ``.ipynb`` (names the tests).
    out_zip : str or pathlib.Path
        The zip to write.
    requirements : str
        The grading environment's requirements.txt.

    Returns
    -------
    pathlib.Path
        The zip written.
    """
    import contextlib
    import io
    import tempfile

    from otter.generate import main as otter_generate

    out_zip = Path(out_zip).resolve()
    out_zip.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tests = Path(tmp) / "tests"
        tests.mkdir()
        for fname, text in otter_tests(nb, stem).items():
            (tests / fname).write_text(text, encoding="utf-8")
        req = Path(tmp) / "requirements.txt"
        req.write_text(requirements, encoding="utf-8")
        part = Path(tmp) / out_zip.name  # built aside, then written in one atomic step
        with contextlib.redirect_stdout(io.StringIO()):
            otter_generate(tests_dir=str(tests), output_path=str(part), no_config=True,
                           requirements=str(req), no_environment=True)
        atomic_write_bytes(out_zip, part.read_bytes(), overwrite=True)
    return out_zip


def grade(submission, autograder) -> tuple[float, float]:
    """Grade a notebook with an autograder zip, locally (``otter run``).

    Parameters
    ----------
    submission : str or pathlib.Path
        The notebook to grade.
    autograder : str or pathlib.Path
        The zip from :func:`build_autograder`.

    Returns
    -------
    tuple of float
        (score, possible points).
    """
    import contextlib
    import io
    import tempfile

    from otter.run import main as otter_run

    with tempfile.TemporaryDirectory() as out, contextlib.redirect_stdout(io.StringIO()):
        res = otter_run(str(submission), autograder=str(autograder), output_dir=out, no_logo=True)
    return float(res.total), float(res.possible)


# --- what a student copy must not contain ------------------------------------------------------
_NUM = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+|\d{3,})(?![\w.])")
_ANY_NUM = re.compile(r"(?<![\w.])(\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)(?![\w])")


def _numbers(text: str, pattern=_ANY_NUM) -> set[float]:
    return {float(n) for n in pattern.findall(text)}


def _code_lines(text: str) -> set[str]:
    out = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if len(line) >= 16 and not line.startswith(("import ", "from ", "print(")):
            out.add(" ".join(line.split()))
    return out


def solution_leaks(nb, shipped_texts) -> list[str]:
    """Where text shipped to students repeats a solution: [descriptions] (empty when clean).

    A leak is a line of a solution block (code of 16 characters or more, not an import or a
    print, and not already in the lesson or the question above it) found in a shipped text, or a number of a
    solution (written with a decimal point, an exponent or three digits or more) that the lesson,
    the question and the code around the block do not show, found in a shipped text.
    """
    cells = nb["cells"]
    found = []
    flat = [" ".join(t.split()) for t in shipped_texts]
    shipped_numbers = _numbers("\n".join(shipped_texts))
    for ex in exercises(nb):
        src = _src(cells[ex.solution_cell])
        given = _BLOCK.sub("", src) + "\n".join(_src(c) for c in cells[:ex.solution_cell])
        given_flat, given_numbers = " ".join(given.split()), _numbers(given)
        for block in (m.group(0) for m in _BLOCK.finditer(src)):
            for line in sorted(ln for ln in _code_lines(block) if ln not in given_flat):
                if any(line in t for t in flat):
                    found.append(f"exercise {ex.number}: solution line {line!r} is shipped")
            for num in sorted(_numbers(block, _NUM) - given_numbers):
                if num in shipped_numbers:
                    found.append(f"exercise {ex.number}: the solution's number {num:g} is shipped")
            if ex.check_cell is not None:  # the functions the exercise asks for may be called
                own = set(re.findall(r"^[ \t]*def (\w+)", _BLOCK.sub("", src), re.MULTILINE))
                same = (_calls(block) & _calls(_src(cells[ex.check_cell]))) - own
                for name in sorted(same):
                    found.append(f"exercise {ex.number}: the self-check calls {name}, as the solution does")
    return found


_PLAIN_CALLS = {"float", "int", "bool", "str", "abs", "len", "range", "round", "min", "max", "sum", "print",
                "list", "dict", "tuple", "set", "sorted", "zip", "enumerate", "isinstance", "any", "all",
                "check", "ok", "passed", "map", "iter", "next", "repr", "type"}


def _calls(code: str) -> set[str]:
    """Dotted names of the functions a piece of code calls, numpy's and builtins left out."""
    import ast
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent("\n".join(ln for ln in code.splitlines()
                                                 if not ln.lstrip().startswith(("%", "!")))))
    except SyntaxError:
        return set()
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            parts, f = [], node.func
            while isinstance(f, ast.Attribute):
                parts.append(f.attr)
                f = f.value
            if not isinstance(f, ast.Name):
                continue
            parts.append(f.id)
            name = ".".join(reversed(parts))
            if parts[-1] in ("np", "numpy", "math") or name in _PLAIN_CALLS:
                continue
            out.add(name)
    return out


def make_assignment(src_dir, out_dir, log=None, force: bool = False) -> list[Path]:
    """Student copies (:func:`make_student`) plus, when otter-grader is installed, one
    otter-grader autograder zip per notebook in ``out_dir/autograder``.

    Parameters
    ----------
    src_dir : str or pathlib.Path
        The instructor notebooks.
    out_dir : str or pathlib.Path
        The student set's folder (``student``).
    log : callable, optional
        Told when otter-grader is missing.
    force : bool
        Replace edited student copies too (make_student).

    Returns
    -------
    list of pathlib.Path
        Every file written.
    """
    written = make_student(src_dir, out_dir, force=force)
    try:
        import otter  # noqa: F401
    except ImportError:
        if log is not None:
            log("otter-grader is not installed: no autograder zips (pip install otter-grader)")
        return written
    import nbformat

    for path in sorted(Path(src_dir).glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        if exercises(nb):
            written.append(build_autograder(nb, path.stem, Path(out_dir) / "autograder" / f"{path.stem}.zip"))
    return written


# --- site ---------------------------------------------------------------------------------------
def _title(nb, fallback: str) -> str:
    for cell in nb["cells"]:
        if cell["cell_type"] == "markdown":
            for line in _src(cell).splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return fallback


def count_figures(html_text: str) -> int:
    """Figures embedded as images in an nbconvert HTML page (the template's own icons live in
    CSS, not in <img> tags, so they are not counted)."""
    return len(re.findall(r"<img[^>]*src=\"data:image/(?:png|jpeg|svg\+xml)", html_text))


def count_image_outputs(nb) -> int:
    """Image outputs (PNG/JPEG/SVG) of an executed notebook's code cells."""
    return sum(1 for c in nb["cells"] if c["cell_type"] == "code" for o in c.get("outputs", [])
               if any(k in o.get("data", {}) for k in ("image/png", "image/jpeg", "image/svg+xml")))


def build_site(src_dir, out_dir, execute: bool = True, timeout: int = 600, names=None, log=None) -> dict:
    """Execute the notebooks and write static HTML pages with an index (table of contents).

    Returns {page name: {"figures": images in the page, "image_outputs": image outputs of the
    executed notebook}}; the two agree when every figure made it onto the page. ``names`` limits
    the build to some notebooks; ``log`` (e.g. print) is told about each page as it is built.
    """
    import os
    import time

    import nbformat
    from nbconvert import HTMLExporter
    from nbconvert.preprocessors import ExecutePreprocessor

    src_dir, out_dir = Path(src_dir), Path(out_dir)
    paths = sorted(src_dir.glob("*.ipynb"))
    if names is not None:
        paths = [p for p in paths if p.stem in names or p.name in names]
    if not paths:
        raise ValueError(f"no notebooks to build in {src_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    exporter = HTMLExporter(template_name="lab")
    pages, toc = {}, []
    for i, path in enumerate(paths, 1):
        t0 = time.perf_counter()
        if log is not None:
            log(f"[{i}/{len(paths)}] {path.name} ...")
        nb = nbformat.read(path, as_version=4)
        if execute:
            saved = os.environ.get("TQDM_DISABLE")
            os.environ["TQDM_DISABLE"] = "1"  # no progress-bar residue ("PSO: 0%") in a static page
            try:
                ExecutePreprocessor(timeout=timeout, kernel_name="python3").preprocess(
                    nb, {"metadata": {"path": str(src_dir)}})
            finally:
                if saved is None:
                    os.environ.pop("TQDM_DISABLE", None)
                else:
                    os.environ["TQDM_DISABLE"] = saved
        # the page's <title> is the notebook's own (nbconvert's default is "Notebook")
        body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": _title(nb, path.stem)}})
        page = out_dir / f"{path.stem}.html"
        atomic_write_text(page, body, overwrite=True)
        pages[page.name] = {"figures": count_figures(body), "image_outputs": count_image_outputs(nb)}
        toc.append((page.name, _title(nb, path.stem)))
        if log is not None:
            took = time.perf_counter() - t0
            log(f"[{i}/{len(paths)}] {page.name}: {pages[page.name]['figures']} figures, {took:.0f} s")
    items = "\n".join(f'  <li><a href="{html.escape(n)}">{html.escape(t)}</a></li>' for n, t in toc)
    index = ("<!doctype html>\n<html><head><meta charset='utf-8'><title>sma-lab course</title></head>\n"
             "<body><h1>sma-lab: controlling an SMA spring actuator</h1>\n<ol>\n"
             f"{items}\n</ol></body></html>\n")
    atomic_write_text(out_dir / "index.html", index, overwrite=True)
    return pages
