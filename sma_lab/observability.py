"""When can the hidden operator states be estimated? Observability along a trajectory.

Two views, both of the linearisation of the 12-state model (sma_lab.models.statespace) along a trajectory
x_k = [T_k, w_k]:

- the paper's Appendix A, operators only, temperature treated as a known input: Phi_k =
  diag(lambda_k) (lambda_i = d w_i(k+1)/d w_i(k), the "stiffness retention rate"), H_w = p and

      O_w(k) = [p; p Phi_k; p Phi_{k+1} Phi_k; ...]    (n rows for an n-step window)

  Row m, column i is p_i * prod_{j<m} lambda_{i,k+j}: operator i is told apart from operator j
  only if their lambda sequences differ inside the window;
- the full system, measurement z = H x (T and y), Jacobians F_k of sma_lab.models.statespace:

      O(k) = [H; H F_k; H F_{k+1} F_k; ...]            (2 rows per step)

For either, the singular values over time give the numerical rank (singular values above
rtol times the largest) and the condition number. A rank drop means the outputs over the window
cannot separate some directions of the state at the window's start. Whether that hurts the filter
depends on whether those directions survive: ``forgotten`` measures how much of the unobservable
subspace is still present at the window's last measurement (|Phi(k+N-1, k) V_null| for a window of N
measurement times: ~0 when the operators are saturated and the lost directions are wiped out, ~1
when they are elastic and the error persists). An empirical Gramian (finite perturbations of the
nonlinear model) is the check that does not linearise. rank_table puts many input cases side by
side, one RankSummary (min, median and max rank, median forgotten) per case and measure.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .models.statespace import StateSpaceModel
from .plants.paper import PaperPlant


# --- trajectories ----------------------------------------------------------------------------------
def trajectory(model: StateSpaceModel, u, x0=None) -> np.ndarray:
    """Noise-free states x[k] (N, nx) for inputs u[k] (N,) [A^2]; x[k+1] = f(x[k]) + B u[k].

    The model's own trajectory (sma_lab.plants.paper.PaperPlant without noise); x0 defaults to
    model.initial_state() (T0 = 20 degC, virgin operators)."""
    return PaperPlant(model, noise=None, x0=x0).simulate(u).x


def hold_input(model: StateSpaceModel, T) -> float:
    """The constant input u = I^2 [A^2] that holds the temperature at T [degC] (thermal steady
    state); negative when T is below ambient (not reachable by heating)."""
    th = model.thermal
    return ((1.0 - th.a_c) * float(T) - th.c_c) / th.b_c


def sine_input(N: int, Ts: float, mean: float, amplitude: float, period: float,
               u_max: float = 1.0) -> np.ndarray:
    """u = mean + amplitude sin(2 pi t / period), clipped to [0, u_max] A^2 (default the paper's
    1 A supply)."""
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period must be a finite number > 0 s, got {period!r}")
    if N < 1:
        raise ValueError(f"N must be >= 1, got {N!r}")
    t = np.arange(N) * Ts
    return np.clip(mean + amplitude * np.sin(2 * np.pi * t / period), 0.0, u_max)


def jacobians(model: StateSpaceModel, x) -> np.ndarray:
    """F_k = df/dx at every state of a trajectory, shape (N, nx, nx)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != model.nx:
        raise ValueError(f"trajectory x must have shape (N, {model.nx}), got {x.shape}")
    return np.stack([model.jacobian(xk) for xk in x])


def retention_rates(F) -> np.ndarray:
    """lambda_{i,k} = F_k[i, i] for the operators, shape (N, n): 0 saturated, 1 elastic."""
    F = np.asarray(F)
    return np.diagonal(F, axis1=1, axis2=2)[:, 1:].copy()


# --- observability matrices ------------------------------------------------------------------------
def operator_observability_matrix(lam, p) -> np.ndarray:
    """Appendix A's O_w for a window: lam (M-1, n) retention rates lambda_{k..}, p (n,).

    Returns the (M, n) matrix with rows p * prod_{j<m} lam[j], m = 0..M-1, where M = len(lam)+1
    (pass n-1 rows of lam for the paper's n-step window)."""
    lam = np.asarray(lam, dtype=float)
    p = np.asarray(p, dtype=float)
    if lam.ndim != 2 or lam.shape[1] != p.size:
        raise ValueError(f"lam must have shape (M, {p.size}), got {lam.shape}")
    prods = np.vstack([np.ones(p.size), np.cumprod(lam, axis=0)])
    return prods * p


def observability_matrix(F_window, H) -> np.ndarray:
    """O = [H; H F_0; H F_1 F_0; ...] for Jacobians F_window (M-1, nx, nx): shape (M ny, nx)."""
    H = np.asarray(H, dtype=float)
    blocks = [H]
    Phi = np.eye(H.shape[1])
    for F in F_window:
        Phi = F @ Phi
        blocks.append(H @ Phi)
    return np.vstack(blocks)


@dataclass(frozen=True, eq=False)
class ObservabilityProfile:
    """Observability along a trajectory, one row per window start k (K windows).

    sv: singular values (K, n_states), largest first; rank: numerical rank (K,) with the
    relative tolerance rtol; cond: sigma_max / sigma_min (K,), inf when sigma_min = 0;
    forgotten: |Phi(k+window-1, k) V_null|_2 (K,), how much of the unobservable subspace
    survives to the window's last measurement (0 when rank is full); window: measurement times
    per window."""

    k: np.ndarray
    sv: np.ndarray
    rank: np.ndarray
    cond: np.ndarray
    forgotten: np.ndarray
    window: int
    rtol: float


def _check_rtol(rtol):
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol must lie in (0, 1), got {rtol!r}")


def numerical_rank(s, rtol: float = 1e-6) -> int:
    """Number of singular values s (largest first) above rtol times the largest; 0 when all are 0.

    The one rank rule of this module: the profiles and the empirical Gramian both use it."""
    _check_rtol(rtol)
    s = np.asarray(s, dtype=float)
    if s.ndim != 1 or s.size == 0:
        raise ValueError(f"s must be a non-empty 1-D array of singular values, got shape {s.shape}")
    return int(np.sum(s > rtol * s[0])) if s[0] > 0 else 0


def _profile(mats, Phis, window, rtol, starts) -> ObservabilityProfile:
    _check_rtol(rtol)
    sv, rank, cond, forg = [], [], [], []
    for O, Phi in zip(mats, Phis, strict=True):
        _, s, Vt = np.linalg.svd(O)
        nstate = O.shape[1]
        s = np.concatenate([s, np.zeros(nstate - s.size)])  # fewer rows than states
        r = numerical_rank(s, rtol)
        sv.append(s)
        rank.append(r)
        cond.append(s[0] / s[-1] if s[-1] > 0 else np.inf)
        null = Vt[r:].T  # full_matrices SVD: Vt is (nstate, nstate)
        forg.append(float(np.linalg.norm(Phi @ null, 2)) if null.shape[1] else 0.0)
    return ObservabilityProfile(k=np.asarray(starts), sv=np.array(sv), rank=np.array(rank),
                                cond=np.array(cond), forgotten=np.array(forg), window=window,
                                rtol=rtol)


def _check_window(window, N):
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"window must be an integer >= 1 (steps), got {window!r}")
    if window > N:
        raise ValueError(f"window ({window} steps) is longer than the trajectory ({N} samples)")


def operator_observability(model: StateSpaceModel, x, window: int | None = None, rtol: float = 1e-6,
                           stride: int = 1) -> ObservabilityProfile:
    """Appendix A along a trajectory x (N, nx): O_w over windows of ``window`` rows (default n,
    the paper's n-step window), starting every ``stride`` samples."""
    F = jacobians(model, x)
    lam = retention_rates(F)
    window = model.n_ops if window is None else window
    _check_window(window, len(x))
    starts = range(0, len(x) - window + 1, stride)
    mats = [operator_observability_matrix(lam[k:k + window - 1], model.p) for k in starts]
    Phis = [np.diag(np.prod(lam[k:k + window - 1], axis=0)) for k in starts]
    return _profile(mats, Phis, window, rtol, list(starts))


def state_observability(model: StateSpaceModel, x, window: int = 12, rtol: float = 1e-6,
                        stride: int = 1) -> ObservabilityProfile:
    """The full 12-state system along x (N, nx), measurement H (T and y), windows of ``window``
    measurement times."""
    F = jacobians(model, x)
    _check_window(window, len(x))
    starts = list(range(0, len(x) - window + 1, stride))
    mats, Phis = [], []
    for k in starts:
        mats.append(observability_matrix(F[k:k + window - 1], model.H))
        Phi = np.eye(model.nx)
        for Fj in F[k:k + window - 1]:
            Phi = Fj @ Phi
        Phis.append(Phi)
    return _profile(mats, Phis, window, rtol, starts)


def empirical_gramian(model: StateSpaceModel, x0, u, delta=None) -> np.ndarray:
    """Empirical observability Gramian of the nonlinear model from x0 under inputs u (M,):

        W_ij = sum_k (z_k^{+i} - z_k^{-i}) . (z_k^{+j} - z_k^{-j}) / (4 delta_i delta_j)

    where z^{+-i} is the noise-free output with x0 perturbed by +-delta_i along state i.
    delta defaults to 1e-2 degC on T and 1e-4 on each operator (well below eps = 1e-3 would
    probe the smoothing, well above it the max/min corners)."""
    x0 = model._x(x0)
    nx = model.nx
    delta = np.r_[1e-2, np.full(model.n_ops, 1e-4)] if delta is None else np.asarray(delta, float)
    if delta.shape != (nx,) or not np.all(delta > 0):
        raise ValueError(f"delta must be {nx} numbers > 0, got {delta!r}")
    dz = []
    for i in range(nx):
        e = np.zeros(nx)
        e[i] = delta[i]
        zp = trajectory(model, u, x0 + e) @ model.H.T
        zm = trajectory(model, u, x0 - e) @ model.H.T
        dz.append(((zp - zm) / (2 * delta[i])).ravel())
    D = np.array(dz)
    return D @ D.T


def gramian_rank(model: StateSpaceModel, x0, u, rtol: float = 1e-6, delta=None) -> tuple[int, np.ndarray]:
    """Numerical rank of the empirical Gramian from x0 under inputs u (M,) [A^2], and its singular
    values (nx,), largest first: (rank, sv). delta as in empirical_gramian."""
    _check_rtol(rtol)  # before the 2 nx simulations, not after
    s = np.linalg.svd(empirical_gramian(model, x0, u, delta), compute_uv=False)
    return numerical_rank(s, rtol), s


# --- rank tables: many input cases, a few measures, one line each ---------------------------------
MEASURE_KINDS = ("operator", "state")

#: label -> (kind, window [steps]): Appendix A's O_w on the paper's n = 11-step window and on a 6 s
#: window (60 steps at Ts = 0.1 s), and the full 12-state O on the same 6 s
MEASURES = {"O_w, 11 steps": ("operator", 11), "O_w, 60 steps": ("operator", 60),
            "full O, 60 steps": ("state", 60)}


@dataclass(frozen=True, eq=False)
class RankCase:
    """One input case of a rank table.

    u: inputs u[k] = I^2 [A^2] (N,); x0: initial state (None: model.initial_state(), 20 degC);
    skip: samples dropped before the first window, to leave the transient from x0 out;
    max_start: only windows that start at k < max_start samples after the skip (None: every
    window that fits). For a case whose point is its beginning: full heating saturates the
    operators only while T rises (max_start = 30 keeps the windows of the first 3 s at Ts = 0.1 s);
    later windows would measure a hot, held wire instead."""

    u: np.ndarray
    x0: np.ndarray | None = None
    skip: int = 0
    max_start: int | None = None


@dataclass(frozen=True)
class RankSummary:
    """One case under one measure, over its n_windows window starts: numerical rank min, median
    (rounded down) and max, the median of ``forgotten`` (see ObservabilityProfile) and the
    measure's full rank (n_ops for O_w, nx for O)."""

    rank_min: int
    rank_median: int
    rank_max: int
    forgotten: float
    full_rank: int
    n_windows: int

    @property
    def reaches_full_rank(self) -> bool:
        """True when at least one window has full rank."""
        return self.rank_max == self.full_rank


def _is_count(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, np.integer))


def _check_case(name, case) -> None:
    if not isinstance(case, RankCase):
        raise ValueError(f"case {name!r} must be a RankCase, got {type(case).__name__}")
    n = np.size(case.u)
    if not (_is_count(case.skip) and 0 <= case.skip < n):
        raise ValueError(f"case {name!r}: skip must be an integer in [0, {n}) samples, got {case.skip!r}")
    if case.max_start is not None and not (_is_count(case.max_start) and case.max_start >= 1):
        raise ValueError(f"case {name!r}: max_start must be None or an integer >= 1 (samples), "
                         f"got {case.max_start!r}")


def _check_measure(label, spec) -> tuple[str, int]:
    try:
        kind, window = spec
    except (TypeError, ValueError):
        raise ValueError(f"measure {label!r} must be a pair (kind, window), got {spec!r}") from None
    if kind not in MEASURE_KINDS:
        raise ValueError(f"measure {label!r}: unknown kind {kind!r}, expected one of {MEASURE_KINDS}")
    return kind, window


def _summarise(model, x, kind, window, rtol, max_start) -> RankSummary:
    if max_start is not None:
        x = x[:max_start + window - 1]  # exactly the windows that start at k < max_start
    if kind == "operator":
        prof, full = operator_observability(model, x, window=window, rtol=rtol), model.n_ops
    else:
        prof, full = state_observability(model, x, window=window, rtol=rtol), model.nx
    return RankSummary(rank_min=int(prof.rank.min()), rank_median=int(np.median(prof.rank)),
                       rank_max=int(prof.rank.max()), forgotten=float(np.median(prof.forgotten)),
                       full_rank=full, n_windows=int(prof.rank.size))


def rank_table(model: StateSpaceModel, cases: Mapping[str, RankCase], measures: Mapping | None = None,
               rtol: float = 1e-6) -> dict[str, dict[str, RankSummary]]:
    """Slide every measure's window along every case's trajectory (a window at every sample) and
    summarise the ranks: {case name: {measure label: RankSummary}}.

    measures: {label: (kind, window)}, kind 'operator' (Appendix A's O_w, window rows) or 'state'
    (the full O, window measurement times); default MEASURES. Everything is checked before the
    first simulation, so a typo does not cost a table's worth of SVDs."""
    if not cases:
        raise ValueError("cases must name at least one RankCase, got none")
    measures = MEASURES if measures is None else measures
    if not measures:
        raise ValueError("measures must name at least one (kind, window), got none")
    specs = {label: _check_measure(label, spec) for label, spec in measures.items()}
    _check_rtol(rtol)
    for name, case in cases.items():
        _check_case(name, case)
    table = {}
    for name, case in cases.items():
        x = trajectory(model, case.u, case.x0)[case.skip:]
        row = {}
        for label, (kind, window) in specs.items():
            try:
                row[label] = _summarise(model, x, kind, window, rtol, case.max_start)
            except ValueError as e:  # say which case and measure the window does not fit
                raise ValueError(f"case {name!r}, measure {label!r}: {e}") from e
        table[name] = row
    return table


def rank_table_text(table: Mapping[str, Mapping[str, RankSummary]], name_width: int = 42,
                    col_width=20) -> str:
    """The rank table as aligned text: a row per case, a column per measure with
    'min/med/max  forgotten'. name_width and col_width (one number, or one per measure) are
    minimum widths in characters; a longer name or heading widens its column, so the '|'
    separators stay aligned."""
    if not table:
        raise ValueError("table must hold at least one case, got none")
    labels = list(next(iter(table.values())))
    for name, row in table.items():
        if list(row) != labels:
            raise ValueError(f"case {name!r} has measures {list(row)}, the first case has {labels}")
    widths = [col_width] * len(labels) if _is_count(col_width) else list(col_width)
    if len(widths) != len(labels):
        raise ValueError(f"col_width needs one width per measure ({len(labels)}), got {len(widths)}")
    cells = {name: [f"{s.rank_min:2d}/{s.rank_median:2d}/{s.rank_max:2d}  {s.forgotten:7.1e}"
                    for s in row.values()] for name, row in table.items()}
    sub = "min/med/max  forg"
    widths = [max(w, len(label), len(sub), *(len(c[j]) for c in cells.values()))
              for j, (w, label) in enumerate(zip(widths, labels, strict=True))]
    nw = max(name_width, len("case"), *(len(name) for name in table))

    def line(first, parts):
        return " | ".join([f"{first:{nw}s}"] + [f"{p:>{w}s}" for p, w in zip(parts, widths, strict=True)])

    lines = [line("case", labels), line("", [sub] * len(labels))]
    lines += [line(name, c) for name, c in cells.items()]
    return "\n".join(lines)
