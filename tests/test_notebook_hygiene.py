"""Every notebook of the course is stored clean and follows the course's conventions.

- stored without outputs or execution counts, with the python3 kernel;
- opens with a markdown "What you will learn" cell;
- ends with an "Exercises" section of at least two exercises: a code cell with a
  `# BEGIN SOLUTION` ... `# END SOLUTION` block, followed directly by a code cell whose first line
  is `# SELF-CHECK` (the student copy replaces the block, so the check must come after it).
"""

from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
BEGIN, END, CHECK = "# BEGIN SOLUTION", "# END SOLUTION", "# SELF-CHECK"


def _read(path):
    return nbformat.read(path, as_version=4)


def _lines(cell):
    return [line.strip() for line in cell.source.splitlines()]


def test_the_course_has_notebooks():
    names = {p.name for p in NOTEBOOKS}
    assert {"00_start_here.ipynb", "02_gpi_vs_sgpi.ipynb"} <= names, names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_stored_without_outputs_and_with_the_python3_kernel(path):
    nb = _read(path)
    nbformat.validate(nb)
    assert nb.metadata.get("kernelspec", {}).get("name") == "python3"
    dirty = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: cells {dirty} have outputs or execution counts (clear them)"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_opens_with_what_you_will_learn(path):
    nb = _read(path)
    head = []
    for c in nb.cells:  # the markdown cells before the first code cell (a title cell may come first)
        if c.cell_type == "code":
            break
        head.append(c)
    assert head[:2], f"{path.name} starts with a code cell"
    assert any("what you will learn" in c.source.lower() for c in head[:2]), \
        f"{path.name}: no 'What you will learn' cell at the top"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_solution_markers_are_paired(path):
    for i, c in enumerate(_read(path).cells):
        lines = _lines(c)
        if c.cell_type != "code":
            assert BEGIN not in lines and END not in lines, f"{path.name} cell {i}: markers in markdown"
            continue
        depth = 0
        for line in lines:
            if line == BEGIN:
                assert depth == 0, f"{path.name} cell {i}: nested {BEGIN}"
                depth = 1
            elif line == END:
                assert depth == 1, f"{path.name} cell {i}: {END} without {BEGIN}"
                depth = 0
        assert depth == 0, f"{path.name} cell {i}: {BEGIN} without {END}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_exercises_section_with_self_checks_after_each_solution(path):
    cells = _read(path).cells
    starts = [i for i, c in enumerate(cells) if c.cell_type == "markdown"
              and any(line.lstrip("#").strip().lower() == "exercises"
                      for line in c.source.splitlines() if line.startswith("#"))]
    assert starts, f"{path.name}: no '## Exercises' heading"
    section = cells[starts[-1]:]
    checks = [c for c in section if c.cell_type == "code" and _lines(c)[:1] == [CHECK]]
    assert len(checks) >= 2, f"{path.name}: {len(checks)} {CHECK} cells in Exercises, need >= 2"
    solutions = [i for i, c in enumerate(section) if c.cell_type == "code" and BEGIN in _lines(c)]
    assert len(solutions) >= 2, f"{path.name}: {len(solutions)} solution blocks in Exercises, need >= 2"
    for i in solutions:
        nxt = section[i + 1] if i + 1 < len(section) else None
        assert nxt is not None and nxt.cell_type == "code" and _lines(nxt)[:1] == [CHECK], \
            f"{path.name}: the solution in cell {starts[-1] + i} is not followed by a {CHECK} cell"
