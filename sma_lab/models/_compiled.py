"""The time loops of GPI.simulate and of the SGPI's forward sensitivities compiled with numba, when
numba is installed (the ``fast`` extra).

A swarm's fit simulates the SGPI for every particle at every iteration: thousands of samples,
each one play step (sma_lab.models.hysteresis.play_step) on a (particles x operators) array.
In numpy each step is some fifteen array operations on a few hundred numbers, so the time goes to
numpy's per-call overhead, not to arithmetic; the compiled loop runs the same operations in the
same order on one number at a time, about 3-4 times faster for a swarm of 40 (some 90 times for a
single state), with the same results to the last bit (tests/test_hysteresis.py compares the two).
Without numba, GPI.simulate runs its numpy loop, which stays the reference.

Why the arithmetic is identical: play_step computes smin(lo, w) = (lo + w - sqrt((lo - w)^2 +
eps^2)) / 2 and smax(hi, m) = (hi + m + sqrt((hi - m)^2 + eps^2)) / 2 elementwise, each a
correctly rounded IEEE operation; the loop below performs the same operations on the same
operands (x^2 as x * x, as numpy does for a power of 2), and numba compiles without fast-math,
so nothing is reordered or fused.
"""

from __future__ import annotations

import math

import numpy as np


def _play_loop(gf, gl, r, w, eps2, smooth, states, k0):
    """states[k] = w after the play step of sample k, for k = k0..K-1 (w updated in place).

    gf, gl: envelopes (K, P); r: thresholds (P, n); w: states (P, n); eps2: eps^2 (smooth) or
    unused; states: output (K, P, n).
    """
    K, P = gf.shape
    n = r.shape[1]
    for k in range(k0, K):
        for p in range(P):
            g_f, g_l = gf[k, p], gl[k, p]
            for i in range(n):
                lo, hi, x = g_l + r[p, i], g_f - r[p, i], w[p, i]
                if smooth:
                    d = lo - x
                    m = 0.5 * (lo + x - math.sqrt(d * d + eps2))  # smin(lo, w)
                    d = hi - m
                    x = 0.5 * (hi + m + math.sqrt(d * d + eps2))  # smax(hi, m)
                else:
                    x = max(hi, min(lo, x))
                w[p, i] = x
                states[k, p, i] = x


def _sensitivity_loop(lam, G, S_all):
    """The forward-sensitivity recursion of sma_lab.identify.refine.sgpi_sensitivity:
    S_k = lambda_k * S_{k-1} + G_k (elementwise in the operator index), S_-1 = 0, into S_all.

    lam: (K, n); G: (K, n, m); S_all: output (K, n, m).
    """
    K, n, m = G.shape
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(K):
                s = lam[k, i] * s + G[k, i, j]
                S_all[k, i, j] = s


_COMPILED: list = []  # [(play kernel, sensitivity kernel) or None], filled on first use


def _kernels():
    """The compiled kernels, or None without numba. numba (and its LLVM, some 100 MB) is imported
    on the first simulation, not with the package: most commands and many kernels never simulate."""
    if not _COMPILED:
        try:
            import numba
        except ImportError:  # numba is optional: GPI.simulate falls back to its numpy loop
            _COMPILED.append(None)
        else:
            jit = numba.njit(cache=True, nogil=True)
            _COMPILED.append((jit(_play_loop), jit(_sensitivity_loop)))
    return _COMPILED[0]


def warm() -> bool:
    """Import numba and load (or compile) both kernels now, on a few numbers.

    Why: the first call imports some hundred modules and loads compiled code. A Ctrl-C or SIGTERM
    whose exception Python raises in one of the import system's callbacks (or llvmlite's ctypes
    callback) is dropped there as "Exception ignored"; the command line sends such a signal again
    (sma_lab._signals.redelivered_signals). A command that will simulate calls this before its
    long work starts, so that this work lies at its start, not in the middle (sma_lab.cli).

    Returns
    -------
    bool
        available().
    """
    kernels = _kernels()
    if kernels is not None:
        one = np.zeros((1, 1))
        kernels[0](one, one, one, one.copy(), 1e-6, True, np.empty((1, 1, 1)), 0)
        kernels[1](one, np.zeros((1, 1, 1)), np.empty((1, 1, 1)))
    return kernels is not None


def available() -> bool:
    """Whether the compiled loops are in use (numba importable).

    Returns
    -------
    bool
        True when GPI.simulate and sgpi_sensitivity run compiled.
    """
    return _kernels() is not None


def play_loop(gf, gl, r, w, eps, states, k0: int) -> None:
    """Run the compiled play-step loop (see _play_loop).

    Parameters
    ----------
    gf, gl : numpy.ndarray
        Envelopes (K, P) [operator units].
    r : numpy.ndarray
        Thresholds (P, n).
    w : numpy.ndarray
        Operator states (P, n) before sample k0, updated in place.
    eps : float or None
        Smoothing (None: the exact max/min of the GPI).
    states : numpy.ndarray
        Output (K, P, n): the states after each sample from k0 on.
    k0 : int
        First sample to step.
    """
    smooth = eps is not None
    _kernels()[0](np.ascontiguousarray(gf), np.ascontiguousarray(gl), np.ascontiguousarray(r),
                  w, eps**2 if smooth else 0.0, smooth, states, k0)


def sensitivity_loop(lam, G) -> np.ndarray:
    """The compiled forward-sensitivity recursion (see _sensitivity_loop).

    Parameters
    ----------
    lam : numpy.ndarray
        Retention rates (K, n).
    G : numpy.ndarray
        The steps' direct dependence on the parameters (K, n, m).

    Returns
    -------
    numpy.ndarray
        S_k for every k (K, n, m).
    """
    S_all = np.empty(G.shape)
    _kernels()[1](np.ascontiguousarray(lam), np.ascontiguousarray(G), S_all)
    return S_all
