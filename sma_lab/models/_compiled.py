"""The time loops of GPI.simulate and of the SGPI's forward sensitivities compiled with numba, when
numba is installed (the ``fast`` extra).

A swarm's fit simulates the SGPI for every particle at every iteration: thousands of samples,
each one play step (sma_lab.models.hysteresis.play_step) on a (particles x operators) array.
In numpy each step is some fifteen array operations on a few hundred numbers, so the time goes
to numpy's per-call overhead, not to arithmetic; the compiled loop runs the same operations in
the same order on one number at a time, ten times faster, with the same results to the last
bit (tests/test_hysteresis.py compares the two). Without numba, GPI.simulate runs its numpy
loop, which stays the reference.

Why the arithmetic is identical: play_step computes smin(lo, w) = (lo + w - sqrt((lo - w)^2 +
eps^2)) / 2 and smax(hi, m) = (hi + m + sqrt((hi - m)^2 + eps^2)) / 2 elementwise, each a
correctly rounded IEEE operation; the loop below performs the same operations on the same
operands (x^2 as x * x, as numpy does for a power of 2), and numba compiles without fast-math,
so nothing is reordered or fused.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # numba is optional: GPI.simulate falls back to its numpy loop
    numba = None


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


_jit = numba.njit(cache=True, nogil=True) if numba is not None else None
_kernel = _jit(_play_loop) if numba is not None else None
_sens_kernel = _jit(_sensitivity_loop) if numba is not None else None


def available() -> bool:
    """Whether the compiled loop is in use (numba importable)."""
    return _kernel is not None


def play_loop(gf, gl, r, w, eps, states, k0: int) -> None:
    """Run the compiled loop (see _play_loop); gf, gl (K, P), r and w (P, n), states (K, P, n)."""
    smooth = eps is not None
    _kernel(np.ascontiguousarray(gf), np.ascontiguousarray(gl), np.ascontiguousarray(r),
            w, eps**2 if smooth else 0.0, smooth, states, k0)


def sensitivity_loop(lam, G) -> np.ndarray:
    """S_k for every k (K, n, m) by the compiled recursion (see _sensitivity_loop)."""
    S_all = np.empty(G.shape)
    _sens_kernel(np.ascontiguousarray(lam), np.ascontiguousarray(G), S_all)
    return S_all
