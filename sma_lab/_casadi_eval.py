"""CasADi Functions evaluated on numpy memory of their own: no conversion, no Python inside the call.

Called from Python, a CasADi Function converts every numpy argument to a DM and every result back
(``DM.__array__``), 3-28 us apiece here: an RTI step spent more time converting its QP's matrices
than solving the QP. The conversion also calls back into Python (``casadi.DM_from_array``), where
CasADi drops a KeyboardInterrupt raised there (sma_lab._signals). ``Function.buffer()`` evaluates on
memory the caller owns; ``NumericFunction`` holds that memory as numpy arrays, copies the arguments
in, runs, and returns copies of the results.

Dense inputs only; outputs are densified once, at construction (a Jacobian's structural zeros
come back as zeros, as ``np.asarray(DM)`` gives them). One lock per function: the buffers are
shared state, and sweep workers may share a model between threads.
"""

from __future__ import annotations

import threading

import numpy as np

from ._signals import deferred_signals

_F64 = np.dtype(float)


class NumericFunction:
    """A CasADi Function (or solver) called on numbers through its own numpy buffers.

    Parameters
    ----------
    fn : casadi.Function
        The function, or a solver (nlpsol, conic: call it through sma_lab._signals.call_solver,
        which defers Ctrl-C over the call, since IPOPT polls the signal handlers and swallows what
        they raise). Every input must be dense; sparse outputs are densified.
    """

    def __init__(self, fn):
        self.fn = fn
        with deferred_signals():  # building touches numpy through CasADi's conversions
            self._build()

    def _build(self) -> None:
        import casadi as ca

        fn = self.fn
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"NumericFunction: input {fn.name_in(i)!r} of {fn.name()} is sparse")
        ev = fn
        if not all(fn.sparsity_out(i).is_dense() for i in range(fn.n_out())):
            sym = fn.sx_in() if fn.is_a("SXFunction") else fn.mx_in()
            ev = ca.Function(fn.name() + "_dense", sym, [ca.densify(o) for o in fn.call(sym)],
                             fn.name_in(), fn.name_out())
        self._ev = ev
        self._buf, self._run = ev.buffer()
        self._defaults = [float(ev.default_in(i)) for i in range(ev.n_in())]
        self._in = [np.full(ev.nnz_in(i), d) for i, d in enumerate(self._defaults)]
        self._out = [np.zeros(ev.nnz_out(i)) for i in range(ev.n_out())]
        self._shapes = [ev.size_out(i) for i in range(ev.n_out())]
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a))
        self._names_in = ev.name_in()
        self._rows_in = [ev.size1_in(i) for i in range(ev.n_in())]
        self._index = {name: i for i, name in enumerate(self._names_in)}
        self._names_out = ev.name_out()
        self._lock = threading.Lock()

    def __reduce__(self):  # the buffers are rebuilt, not pickled
        return NumericFunction, (self.fn,)

    def _set(self, i: int, value) -> None:
        a = self._in[i]
        if type(value) is np.ndarray and value.dtype is _F64 and value.ndim == 1 and value.size == a.size:
            a[:] = value  # a solver's vectors, every call: the checks below cost ~2 us an input
            return
        v = np.asarray(value, dtype=float)
        if v.size == a.size:
            a[:] = v.ravel(order="F")  # CasADi stores column by column
        elif v.size == 1:
            a[:] = float(v.reshape(()))  # a scalar for every entry, as a CasADi call allows
        elif v.size == self._rows_in[i] and v.squeeze().ndim <= 1:
            a[:] = np.tile(v.ravel(), a.size // v.size)  # one column for every column (a map's p)
        else:
            raise ValueError(f"{self.fn.name()}: input {self.fn.name_in(i)!r} needs {a.size} values, "
                             f"got {v.size}")

    def __call__(self, *args, **named):
        """Evaluate on numbers.

        Parameters
        ----------
        *args
            Inputs in order (array_like, matrices column by column as numpy shapes them).
        **named
            Inputs by name (a solver's x0, p, lbx, ...); those not given take their defaults.

        Returns
        -------
        numpy.ndarray or tuple of numpy.ndarray or dict
            Positional calls: the output (2-D, its CasADi shape), or a tuple of them. Named calls:
            a dict of the outputs by name.
        """
        with self._lock:
            for i, a in enumerate(self._in):
                if i >= len(args) and self._names_in[i] not in named:
                    a.fill(self._defaults[i])
            for i, v in enumerate(args):
                self._set(i, v)
            for name, v in named.items():
                try:
                    self._set(self._index[name], v)
                except KeyError:
                    raise ValueError(f"{self.fn.name()} has no input {name!r}") from None
            self._run()
            out = [o.reshape(s, order="F").copy() for o, s in zip(self._out, self._shapes, strict=True)]
        if named:
            return dict(zip(self._names_out, out, strict=True))
        return out[0] if len(out) == 1 else tuple(out)

    def stats(self) -> dict:
        """The last call's statistics (a solver's success, return_status, iter_count, ...).

        Returns
        -------
        dict
            What ``casadi.Function.stats()`` gives after the call (read from the buffers' memory:
            ask before another thread calls the same function).
        """
        return self._buf.stats()
