"""Ctrl-C (SIGINT) and SIGTERM held back over a short block, then delivered: nothing swallows them.

Four places need it:

- **Solver calls.** CasADi polls Python's signal handlers while IPOPT iterates (its interrupt
  check calls PyErr_CheckSignals), catches the KeyboardInterrupt the default handler raises and
  reports a failed solve (return_status "NonIpopt_Exception_Thrown", with a
  "KeyboardInterruptException" warning). A loop that retries or falls back on a failed solve then
  carries on, and the Ctrl-C is lost. ``call_solver`` runs the call with both signals only
  recorded, and delivers them once the solver has returned, so the KeyboardInterrupt (or the
  process's SIGTERM action) happens in Python, right after the solve, where nothing catches it.
- **Building CasADi expressions from numpy arrays.** CasADi converts a numpy argument by calling
  back into Python (``casadi.DM_from_array``, whose bare ``except:`` turns a KeyboardInterrupt
  raised there into "not convertible"), then converts the array another way and returns as if
  nothing happened. A Ctrl-C whose handler runs inside that callback is lost (a ``sma-lab
  reproduce`` whose numeric calls converted their arguments that way ran on to the end and exited
  0 on about one Ctrl-C in twenty). Numeric calls run on numpy buffers, with no Python inside
  (sma_lab._casadi_eval); the builders of the models and controllers run inside
  ``deferred_signals``.
- **Finalizers.** A handler's KeyboardInterrupt raised while a ``__del__`` method or a weakref
  callback runs (the garbage collector runs many: matplotlib's figures, weak sets) cannot
  propagate; Python reports it to ``sys.unraisablehook`` ("Exception ignored in ...") and goes on.
  Inside ``redelivered_signals`` (the command line's whole run) that hook sends the signal again,
  so the handler runs once the finalizer has returned.
- **Atomic writes and commits.** A write through a temporary file and a rename, or the renames
  that publish a finished run, are short; SIGTERM's default action would kill the process in the
  middle and leave a temporary file behind. Inside ``deferred_signals`` it waits the few
  milliseconds until the block is done.

Only the main thread receives Python's signals; elsewhere (worker threads, where CasADi does not
poll either) the block runs unchanged. An ignored signal stays ignored. On delivery each recorded
signal is raised again with the handler in force before the block (``signal.raise_signal``), so
a program's own SIGTERM handler (the command line turns SIGTERM into an exit with status 143)
runs as usual. Blocks nest: an inner block hands what it caught to the outer one.
"""

from __future__ import annotations

# The C functions behind the signal module: its Python wrappers convert every handler to and from
# an enum (raising and catching a ValueError for each function handler), ~4 us a call here, which
# a block paid six times; these take ~1 us. A block is entered several times per control step.
import _signal
import _thread
import signal
import sys
import threading
import time

import numpy as np

DEFERRED = (signal.SIGTERM, signal.SIGINT)  # restored in this order: SIGINT's own handler last
_MAIN = threading.main_thread()


class deferred_signals:  # noqa: N801 -- used like a function: ``with deferred_signals():``
    """Hold SIGINT and SIGTERM while the block runs; deliver them, once each, when it ends.

    ``with deferred_signals() as caught:`` binds the list of the signals (int) received so far
    during the block (for information).
    """

    __slots__ = ("caught", "_previous")

    def _record(self, signum, frame):
        self.caught.append(signum)

    def __enter__(self) -> list:
        self.caught, self._previous = [], {}
        if threading.current_thread() is not _MAIN:
            return self.caught
        try:
            for s in DEFERRED:
                h = _signal.getsignal(s)
                if h is None or h == _signal.SIG_IGN:  # not Python's to handle, or ignored
                    continue
                self._previous[s] = _signal.signal(s, self._record)
        except BaseException:
            self._restore()
            raise
        return self.caught

    def __exit__(self, *exc) -> None:
        self._restore()

    def _restore(self) -> None:
        for s, h in self._previous.items():
            _signal.signal(s, h)
        self._previous = {}
        for s in dict.fromkeys(self.caught):  # once each, in arrival order
            signal.raise_signal(s)


def pending() -> bool:
    """Whether the innermost ``deferred_signals`` block in force holds a signal to deliver.

    For work inside a block that can stop early (a child process it waits for): when a Ctrl-C
    has arrived, stop, and let the block deliver it.

    Returns
    -------
    bool
        True if a held SIGINT or SIGTERM waits for the block's end (False outside any block and
        outside the main thread).
    """
    if threading.current_thread() is not _MAIN:
        return False
    for s in DEFERRED:
        owner = getattr(_signal.getsignal(s), "__self__", None)
        if isinstance(owner, deferred_signals) and owner.caught:
            return True
    return False


def _send_again(signum: int) -> None:
    time.sleep(0.001)  # let the finalizer and the hook return first
    _thread.interrupt_main(signum)  # the handler in force runs in the main thread, as for a signal


class redelivered_signals:  # noqa: N801 -- used like a function: ``with redelivered_signals():``
    """While the block runs, a signal whose exception Python had to drop is sent again.

    Parameters
    ----------
    raised : dict, optional
        Exception type -> the signal whose handler raises it. Default {KeyboardInterrupt: SIGINT};
        the command line adds its Terminated (SIGTERM).
    """

    __slots__ = ("raised", "_previous")

    def __init__(self, raised: dict | None = None):
        self.raised = {KeyboardInterrupt: signal.SIGINT} if raised is None else dict(raised)

    def _hook(self, unraisable) -> None:
        for kind, signum in self.raised.items():
            if isinstance(unraisable.exc_value, kind):
                # from another thread: sent from here, the handler would run (and raise) inside this
                # hook, where Python drops it again
                _thread.start_new_thread(_send_again, (signum,))
                return
        self._previous(unraisable)

    def __enter__(self):
        self._previous, sys.unraisablehook = sys.unraisablehook, self._hook
        return self

    def __exit__(self, *exc) -> None:
        sys.unraisablehook = self._previous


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
    with deferred_signals():
        sol = solver(**args)
        # a plain CasADi solver returns DMs: converted inside the block, since a Ctrl-C inside
        # DM.__array__ comes out as a SystemError (a NumericFunction's arrays pass unchanged)
        sol = {k: np.asarray(v) for k, v in sol.items()}
        stats = solver.stats()
    return sol, stats
