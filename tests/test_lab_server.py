"""`make lab` starts a JupyterLab server that answers on localhost, with its token on.

The test runs the Makefile's own `lab` recipe (so a broken recipe fails here), on a free port and
without a browser, polls the server until it answers, checks what it serves, and always stops the
whole process group (make and the server) afterwards.

`make test` has already set up .venv when this runs, so the set-up stamp is marked as up to date
(`make -o`): a test must not reinstall packages in the middle of a run.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAMP = ".venv/.installed"  # the Makefile's set-up stamp
START_TIMEOUT_S = 60.0
PORT_ATTEMPTS = 3  # free ports tried, should another process take one before the server binds it
FIRST_NOTEBOOK = "student/00_start_here.ipynb"  # what a student opens first


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str, timeout: float = 2.0) -> tuple[int, bytes]:
    """HTTP status and body of a GET; HTTP errors are answers too (status >= 400)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def _stop(proc: subprocess.Popen) -> None:
    """Terminate make and the server it started (one process group), then kill if it lingers."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    except ProcessLookupError:
        pass


def _log_tail(path: Path, n: int = 30) -> str:
    lines = path.read_text(errors="replace").splitlines() if path.exists() else []
    return "\n".join(lines[-n:]) or "(no output)"


def _start(port: int, token: str, tmp_path: Path, attempt: int) -> tuple[subprocess.Popen, Path]:
    """`make lab` on the port, its output in a log file of this attempt."""
    env = dict(os.environ, JUPYTER_TOKEN=token, JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"))
    log = tmp_path / f"lab-{attempt}.log"
    # Jupyter refuses to run as root unless told to (CI containers often run as root): the Makefile
    # adds --allow-root itself when run as root. No port retries: the port is free when chosen, but
    # another process (a Dask cluster of a test beside this one) can take it before the server
    # binds it, and Jupyter would then serve on the next port while this test asks the first.
    lab_args = "--no-browser --ServerApp.port_retries=0"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            ["make", "--no-print-directory", "-o", STAMP, "lab", f"PORT={port}", f"LAB_ARGS={lab_args}"],
            cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
        )
    return proc, log


@pytest.fixture(scope="module")
def lab_server(tmp_path_factory):
    """Start `make lab` on a free port with a known token; yield (base_url, token, runtime_dir)."""
    if not (ROOT / ".venv" / "bin" / "jupyter").exists():
        pytest.fail("no .venv/bin/jupyter: run `make test` (or `make setup`) first to create .venv")
    tmp_path = tmp_path_factory.mktemp("lab")
    token = secrets.token_hex(16)
    for attempt in range(PORT_ATTEMPTS):
        port = _free_port()
        proc, log = _start(port, token, tmp_path, attempt)
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + START_TIMEOUT_S
        try:
            while True:
                if proc.poll() is not None:
                    if "is already in use" in _log_tail(log) and attempt + 1 < PORT_ATTEMPTS:
                        break  # the port was taken in between: another free port
                    pytest.fail(f"`make lab` exited with status {proc.returncode} before answering:\n"
                                f"{_log_tail(log)}")
                try:
                    status, _ = _get(f"{base}/api/status?token={token}")
                    if status == 200:
                        break
                except OSError:
                    pass  # not listening yet
                if time.monotonic() > deadline:
                    pytest.fail(f"`make lab` did not answer on {base} within {START_TIMEOUT_S:.0f} s:\n"
                                f"{_log_tail(log)}")
                time.sleep(0.5)
            if proc.poll() is not None:
                continue
            yield base, token, tmp_path / "runtime"
            return
        finally:
            _stop(proc)


def test_make_lab_serves_the_first_notebook_on_localhost_with_a_token(lab_server):
    base, token, _ = lab_server
    status, body = _get(f"{base}/api/status?token={token}")
    assert status == 200
    assert "started" in json.loads(body)
    # token on: the API refuses a request without it
    status_no_token, _ = _get(f"{base}/api/status")
    assert status_no_token == 403
    # served from the repository root, so the course's first notebook is there
    status_nb, body_nb = _get(f"{base}/api/contents/{FIRST_NOTEBOOK}?content=0&token={token}")
    assert status_nb == 200, f"{FIRST_NOTEBOOK} not served (status {status_nb})"
    assert json.loads(body_nb)["type"] == "notebook"


def test_make_lab_binds_to_localhost_with_the_repository_as_root(lab_server):
    base, token, runtime = lab_server
    # the server describes itself in its runtime file
    infos = [json.loads(p.read_text()) for p in runtime.glob("jpserver-*.json")]
    assert len(infos) == 1, f"expected one running server in {runtime}, found {len(infos)}"
    info = infos[0]
    assert info["hostname"] == "127.0.0.1"
    assert info["token"] == token
    assert Path(info["root_dir"]).resolve() == ROOT
    # and it does not answer on the machine's other interfaces
    port = int(base.rsplit(":", 1)[1])
    addrs = {ai[4][0] for ai in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
    for addr in sorted(a for a in addrs if not a.startswith("127.")):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(1.0)
            assert s.connect_ex((addr, port)) != 0, f"the server answers on {addr}:{port}"
