"""Test-session set-up for the unit tests and the notebook runs (nbmake) alike."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from queue import Empty

import jupyter_client.channels as _channels

_get_msg = _channels.AsyncZMQSocketChannel.get_msg


async def _get_msg_in_slices(self, timeout: float | None = None):
    """Poll the kernel's reply socket in slices of at most 1 s.

    A notebook cell that displays widgets sometimes waits for its execute_reply until the whole
    cell timeout has passed although the reply had arrived (jupyter/nbclient#312): a zmq wake-up
    is missed and a single long poll never notices. Polling again each second picks the reply up.
    The timeout seen by the caller is unchanged.
    """
    deadline = None if timeout is None else time.monotonic() + timeout
    while True:
        left = 1.0 if deadline is None else max(0.0, min(1.0, deadline - time.monotonic()))
        try:
            return await _get_msg(self, timeout=left)
        except Empty:
            if deadline is not None and time.monotonic() >= deadline:
                raise


_channels.AsyncZMQSocketChannel.get_msg = _get_msg_in_slices


# One BLAS thread per process (as `make test` sets): with two test workers and their kernels on two
# cores, OpenBLAS's spinning threads made small linear algebra 5-10x slower. Kernels inherit it;
# this process only if numpy is not imported yet.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# Ctrl-C as at a terminal: a run started in the background by a non-interactive shell inherits SIGINT
# ignored, and the interrupt tests (and the commands they start) would never see their signal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
# Every notebook kernel the tests start (nbmake, the exercise and grading tests) enforces the
# course's figure rules: a cell fails when it draws an axis without a label or leaves a matplotlib
# object as its value (sma_lab.viz.figcheck, docs/exercises.md). Kernels inherit the environment;
# tests/kernel_startup.py runs those rules and leaves one slow optional import out.
os.environ.setdefault("PYTHONSTARTUP", str(Path(__file__).resolve().parent / "tests" / "kernel_startup.py"))

