"""Helpers for the real-browser tests: a JupyterLab server on loopback and headless Chromium."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage"]


def find_chromium() -> str | None:
    env = os.environ.get("SMA_LAB_CHROMIUM")
    for c in ((env,) if env else ()) + CHROMIUM_CANDIDATES:
        if c and Path(c).exists():
            return c
    return shutil.which("chromium")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# `jupyter lab`, started without the IRI grammar jsonschema would build at import (rfc3987_syntax,
# ~4 s; the server validates no IRI; tests/kernel_startup.py does the same for the kernels)
_LAB = ("import sys; sys.modules.setdefault('rfc3987_syntax', None); sys.argv[0] = 'jupyter-lab'; "
        "from jupyterlab.labapp import main; sys.exit(main())")


@contextmanager
def jupyter_lab(root: Path, timeout: float = 90.0):
    """Start JupyterLab on 127.0.0.1 with a free port and a token; yield (base_url, token)."""
    port, token = free_port(), secrets.token_hex(16)
    log = open(root / ".jupyter-test.log", "w") if os.access(root, os.W_OK) else subprocess.DEVNULL
    proc = subprocess.Popen(
        [sys.executable, "-c", _LAB, "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}",
         "--LabApp.expose_app_in_browser=True",
         f"--LabApp.workspaces_dir={root / '.lab-workspaces'}",  # no tabs left over from other runs
         *(["--allow-root"] if os.geteuid() == 0 else [])],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"JupyterLab exited early with status {proc.returncode}")
            try:
                with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"JupyterLab did not answer on {base} within {timeout:.0f} s")
            time.sleep(0.5)
        yield base, token
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5)
        if hasattr(log, "close"):
            log.close()


WAIT_IDLE_JS = """() => {
  const app = window.jupyterapp;
  if (!app) return false;
  const w = app.shell.currentWidget;
  if (!w || !w.sessionContext || !w.sessionContext.session) return false;
  const busy = w.sessionContext.session.kernel && w.sessionContext.session.kernel.status !== 'idle';
  const running = [...document.querySelectorAll('.jp-InputPrompt')].some(p => p.textContent.includes('*'));
  return !busy && !running;
}"""


def run_all_cells(page, timeout_ms: int = 240_000) -> None:
    """Run every cell of the open notebook and wait until the kernel is idle again."""
    page.wait_for_function("() => window.jupyterapp && window.jupyterapp.shell.currentWidget "
                           "&& window.jupyterapp.shell.currentWidget.sessionContext "
                           "&& window.jupyterapp.shell.currentWidget.sessionContext.session",
                           timeout=120_000)
    page.wait_for_function(WAIT_IDLE_JS, timeout=120_000)
    page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
    page.wait_for_timeout(1500)
    page.wait_for_function(WAIT_IDLE_JS, timeout=timeout_ms, polling=500)


def image_sources(page) -> list[str]:
    return page.eval_on_selector_all(".jp-OutputArea-output img", "els => els.map(e => e.src)")


def cell_errors(page) -> list[str]:
    sel = ".jp-RenderedText[data-mime-type='application/vnd.jupyter.error']"
    return page.eval_on_selector_all(sel, "els => els.map(e => e.textContent.slice(0, 300))")


def move_slider(page, label_pattern: str, presses: int = 5) -> str:
    """Focus the slider whose label matches label_pattern (regex) and press ArrowRight; returns
    the label found."""
    sliders = page.locator(".widget-slider")
    n = sliders.count()
    if n == 0:
        raise AssertionError("no slider widget rendered")
    import re

    for i in range(n):
        s = sliders.nth(i)
        label = s.locator(".widget-label").first.text_content() or ""
        if re.search(label_pattern, label):
            s.scroll_into_view_if_needed()
            handle = s.locator(".noUi-handle").first
            handle.focus()
            for _ in range(presses):
                handle.press("ArrowRight")
                page.wait_for_timeout(100)
            return label
    labels = [sliders.nth(i).locator(".widget-label").first.text_content() for i in range(n)]
    raise AssertionError(f"no slider labelled /{label_pattern}/ among {labels}")
