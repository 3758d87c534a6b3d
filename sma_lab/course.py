"""Teaching-kit tools: student copies of the notebooks and the static course site.

Exercise convention (every notebook ends with 2-4 exercises):

- the solution sits in a code cell between a line ``# BEGIN SOLUTION`` and a line
  ``# END SOLUTION``; a student copy replaces that block with
  ``raise NotImplementedError("Exercise N")``, keeping what stands around it;
- the cell after it starts with ``# SELF-CHECK`` and asserts on the result: it passes on the
  instructor notebook and fails on an untouched student copy;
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

BEGIN, END, CHECK = "# BEGIN SOLUTION", "# END SOLUTION", "# SELF-CHECK"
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
        stub = lambda m, n=ex.number: f'{m.group(1)}raise NotImplementedError("Exercise {n}")\n'
        cell["source"] = _BLOCK.sub(stub, _src(cell))
    nb.setdefault("metadata", {})[STUDENT_MARK] = True
    return nb


def has_solution_code(nb) -> bool:
    return any(BEGIN in _src(c) or END in _src(c) for c in nb["cells"])


def make_student(src_dir, out_dir) -> list[Path]:
    """Write student copies of every notebook of src_dir into out_dir.

    A file already in out_dir is replaced only if it is itself a student copy made here (marked
    in its metadata); anything else there is left alone and reported as an error.
    """
    import nbformat

    src_dir, out_dir = Path(src_dir), Path(out_dir)
    nbs = sorted(src_dir.glob("*.ipynb"))
    if not nbs:
        raise ValueError(f"no notebooks in {src_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path in nbs:
        target = out_dir / path.name
        if target.exists():
            old = nbformat.read(target, as_version=4)
            if not old.get("metadata", {}).get(STUDENT_MARK):
                raise FileExistsError(f"{target} exists and is not a student copy; move it away first")
        nb = student_copy(nbformat.read(path, as_version=4))
        tmp = target.with_suffix(".ipynb.tmp")
        nbformat.write(nbformat.from_dict(nb), tmp)
        tmp.replace(target)
        written.append(target)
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
            ExecutePreprocessor(timeout=timeout, kernel_name="python3").preprocess(
                nb, {"metadata": {"path": str(src_dir)}})
        body, _ = exporter.from_notebook_node(nb)
        page = out_dir / f"{path.stem}.html"
        page.write_text(body, encoding="utf-8")
        pages[page.name] = {"figures": count_figures(body), "image_outputs": count_image_outputs(nb)}
        toc.append((page.name, _title(nb, path.stem)))
        if log is not None:
            took = time.perf_counter() - t0
            log(f"[{i}/{len(paths)}] {page.name}: {pages[page.name]['figures']} figures, {took:.0f} s")
    items = "\n".join(f'  <li><a href="{html.escape(n)}">{html.escape(t)}</a></li>' for n, t in toc)
    (out_dir / "index.html").write_text(
        "<!doctype html>\n<html><head><meta charset='utf-8'><title>sma-lab course</title></head>\n"
        "<body><h1>sma-lab: controlling an SMA spring actuator</h1>\n<ol>\n"
        f"{items}\n</ol></body></html>\n", encoding="utf-8")
    return pages
