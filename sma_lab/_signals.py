"""Ctrl-C (SIGINT) and SIGTERM held back over a short block, then delivered: nothing swallows them.

Two places need it:

- **Solver calls.** CasADi polls Python's signal handlers while IPOPT iterates (its interrupt
  check calls PyErr_CheckSignals), catches the KeyboardInterrupt the default handler raises and
  reports a failed solve (return_status "NonIpopt_Exception_Thrown", with a
  "KeyboardInterruptException" warning). A loop that retries or falls back on a failed solve then
  carries on, and the Ctrl-C is lost. ``call_solver`` runs the call with both signals only
  recorded, and delivers them once the solver has returned, so the KeyboardInterrupt (or the
  process's SIGTERM action) happens in Python, right after the solve, where nothing catches it.
- **Atomic writes and commits.** A write through a temporary file and a rename, or the renames
  that publish a finished run, are short; SIGTERM's default action would kill the process in the
  middle and leave a temporary file behind. Inside ``deferred_signals`` it waits the few
  milliseconds until the block is done.

Only the main thread receives Python's signals; elsewhere (worker threads, where CasADi does not
poll either) the block runs unchanged. An ignored signal stays ignored. On delivery each recorded
signal is raised again with the handler in force before the block (``signal.raise_signal``), so
a program's own SIGTERM handler (the command line turns SIGTERM into an exit with status 143)
runs as usual.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

DEFERRED = (signal.SIGTERM, signal.SIGINT)  # restored in this order: SIGINT's own handler last


@contextmanager
def deferred_signals():
    """Hold SIGINT and SIGTERM while the block runs; deliver them, once each, when it ends.

    Yields
    ------
    list of int
        The signals received so far during the block (for information).
    """
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    caught: list[int] = []

    def record(signum, frame):
        caught.append(signum)

    previous = {}
    try:
        for s in DEFERRED:
            h = signal.getsignal(s)
            if h is signal.SIG_IGN or h is None:  # ignored, or not Python's to handle
                continue
            previous[s] = signal.signal(s, record)
        yield caught
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        for s in dict.fromkeys(caught):  # once each, in arrival order
            signal.raise_signal(s)


def call_solver(solver, **args):
    """Call a CasADi solver (nlpsol or conic) with Ctrl-C and SIGTERM deferred to its return.

    Parameters
    ----------
    solver : casadi.Function
        The solver; it is called with the keyword arguments and asked for its stats().
    **args
        Its inputs (x0, p, lbx, ubx, lbg, ubg, ... for nlpsol; h, g, a, ... for conic).

    Returns
    -------
    tuple
        (solution dict of numpy arrays, stats dict). A KeyboardInterrupt (or the SIGTERM action)
        is raised instead when a signal arrived during the call.
    """
    import numpy as np

    with deferred_signals():
        sol = solver(**args)
        # converted here too: a Ctrl-C inside DM.__array__ comes out as a SystemError, not an interrupt
        sol = {k: np.asarray(v) for k, v in sol.items()}
        stats = solver.stats()
    return sol, stats
