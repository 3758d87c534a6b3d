"""A real browser drives the course: JupyterLab on loopback, headless Chromium via Playwright.

Opens a notebook, runs all cells, moves a slider and checks the figure changed; saves a
screenshot under test-output/browser/ (git-ignored). Skipped with a reason on a machine without
Chromium outside CI; under CI (CI=true) a missing browser is a failure.
"""

import os
import shutil
from pathlib import Path

import pytest
from browser_support import (
    CHROMIUM_ARGS,
    WAIT_IDLE_JS,
    cell_errors,
    find_chromium,
    image_sources,
    jupyter_lab,
    move_slider,
    run_all_cells,
)

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "test-output" / "browser"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")

CASES = [
    ("01b_pi_lab", r"K_?p|Kp"),
    ("02_gpi_vs_sgpi", r"eps|ε"),
    ("06_mpc_vs_pid", r"N_?p|Np|horizon"),
]
# the browser runs only each notebook's imports and its panel's cell: nbmake runs the whole
# notebooks; the question here is whether the widget lives, and redraws, in JupyterLab
PANEL_ONLY = {"01b_pi_lab", "02_gpi_vs_sgpi", "06_mpc_vs_pid"}


def _panel_only(path: Path) -> None:
    """Keep the first code cell (the imports) and the cells that show a panel."""
    import nbformat

    nb = nbformat.read(path, as_version=4)
    code = [i for i, c in enumerate(nb.cells) if c.cell_type == "code"]
    keep = [c for i, c in enumerate(nb.cells)
            if i == code[0] or (c.cell_type == "code" and ".show(" in c.source)]
    assert len(keep) >= 2, f"{path.name}: no panel cell found"
    nb.cells = keep
    nbformat.write(nb, path)


def _browser_or_skip():
    chromium = find_chromium()
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        chromium = None
    if chromium is None:
        if IN_CI:
            pytest.fail("CI=true but Chromium or Playwright is missing (.ci/run installs Debian's chromium)")
        pytest.skip("no Chromium (Debian package 'chromium') or Playwright here: browser test skipped")
    return chromium


@pytest.mark.browser
def test_notebook_widgets_change_their_figures_in_a_real_browser(tmp_path):
    """One JupyterLab server and one Chromium for every case (each notebook in its own tab)."""
    chromium = _browser_or_skip()
    from playwright.sync_api import sync_playwright

    SHOTS.mkdir(parents=True, exist_ok=True)
    # the server works on a copy: JupyterLab autosaves, and the stored notebooks stay clean
    shutil.copytree(ROOT / "notebooks", tmp_path / "notebooks")
    for name, _ in CASES:
        assert (ROOT / "notebooks" / f"{name}.ipynb").exists(), f"notebooks/{name}.ipynb is missing"
        if name in PANEL_ONLY:
            _panel_only(tmp_path / "notebooks" / f"{name}.ipynb")
    with jupyter_lab(tmp_path) as (base, token), sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            for name, slider in CASES:
                _slider_changes_figure(browser, base, token, name, slider)
        finally:
            browser.close()


def _slider_changes_figure(browser, base, token, name, slider):
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    try:
        # a workspace per notebook: JupyterLab would otherwise reopen the previous tabs beside it
        page.goto(f"{base}/lab/workspaces/{name}/tree/notebooks/{name}.ipynb?token={token}")
        run_all_cells(page)
        assert not cell_errors(page), f"{name}: cells raised errors: {cell_errors(page)[:3]}"
        before = image_sources(page)
        assert before, f"{name}: no figure was rendered"
        move_slider(page, slider)
        page.wait_for_function(
            "(before) => { const now = [...document.querySelectorAll('.jp-OutputArea-output img')]"
            ".map(e => e.src); return now.length > 0 && now.some(s => !before.includes(s)); }",
            arg=before, timeout=60_000)
        page.wait_for_timeout(1000)  # let the last key press's redraw finish
        page.wait_for_function(WAIT_IDLE_JS, timeout=60_000)
        page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=False)
        assert image_sources(page) != before, f"{name}: the figure did not change"
    except Exception:
        try:
            page.screenshot(path=str(SHOTS / f"{name}-failure.png"))
        except Exception:
            pass
        raise
    finally:
        page.close()
