"""The Oracle: per step of a staircase, the best input sequence found with perfect knowledge.

A bound on what any controller could do on the same plant and noise realisation. For each step
of the staircase (from the sample the reference changes to the next change) and for each
controller's run:

1. the plant is replayed with that controller's inputs up to the step and deep-copied there, its
   random number generator included: the copy knows the true state and the noise to come
   (sma_lab.plants.batch);
2. a direct search over a piecewise-constant input of ``pieces`` pieces (short ones just after
   the step, where the transient needs them, growing geometrically to the end of the step,
   whose last piece is the hold) minimises the step's RMSE of the true stiffness. It starts
   from the best of every controller's own input on that step (their piece means), and every
   controller's exact input is a candidate too, so the result is never worse than the run it
   starts from; a batch pattern search (every piece up and down by a step and by 1/2, 1/4 and
   1/10 of it, with the combined move of the pieces that improved, the step halved when nothing
   improves), all candidates of an iteration simulated in one vectorised batch;
3. the Oracle's step is the best of these over the controllers' start states: never worse than
   any controller on that step (``oracle_run`` checks it). With ``all_starts=False`` only the
   start state of the controller that did best on the step is searched from (a third of the
   work, for quick runs); the bound still holds: the Oracle is never worse than that
   controller, which is better than the others.

The step metrics of the chosen input are those of sma_lab.metrics, so the Oracle is a row of the
control schema like the controllers. It is the best found, an upper bound on the true limit.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from .._checks import check_int, check_number
from ..metrics import (
    DEFAULT_BAND,
    DEFAULT_CYCLE_S,
    DEFAULT_SMOOTH_S,
    STEP_KEYS,
    input_tv,
    limit_cycle_pp,
    step_metrics,
)
from ..plants.batch import batch_simulator


@dataclass(frozen=True)
class OracleSettings:
    """The Oracle's search.

    Parameters
    ----------
    pieces : int
        Pieces of the piecewise-constant input asked for per step (>= 2); edges that round to the
        same sample merge, so a step gets fewer (piece_edges: 15 of 16 on a 40 s level at
        Ts = 0.1 s, 14 on a 10 s one).
    iters : int
        Pattern-search iterations per start state (>= 0).
    first_piece_s : float
        Length of the first piece [s] (the pieces grow geometrically from it to the step's end).
    step0 : float
        The search's first step, a fraction of the input range [-].
    tol : float
        The search stops when its step falls below this fraction of the input range [-].
    all_starts : bool
        Search from every controller's start state (True) or only from that of the controller
        best on the step.
    """

    pieces: int = 16
    iters: int = 20
    first_piece_s: float = 0.1
    step0: float = 0.25
    tol: float = 2e-3
    all_starts: bool = True

    def __post_init__(self):
        check_int("OracleSettings.pieces", self.pieces, lo=2)
        check_int("OracleSettings.iters", self.iters, lo=0)
        check_number("OracleSettings.first_piece_s", self.first_piece_s, positive=True)
        check_number("OracleSettings.step0", self.step0, positive=True)
        check_number("OracleSettings.tol", self.tol, positive=True)


def piece_edges(n: int, pieces: int, first: int = 1) -> np.ndarray:
    """Edges of geometrically growing pieces covering n samples.

    Parameters
    ----------
    n : int
        Samples of the step.
    pieces : int
        Pieces wanted (fewer when neighbouring edges round to the same sample: with first = 1,
        16 give 14 pieces on 100 samples, 15 on 400, 16 on 4000).
    first : int
        Samples of the first piece.

    Returns
    -------
    numpy.ndarray
        Strictly increasing sample indices from 0 to n (len = pieces actually used + 1).
    """
    n, pieces, first = int(n), int(pieces), max(1, int(first))
    if n < 1:
        raise ValueError(f"n must be >= 1 sample, got {n}")
    inner = np.geomspace(first, n, max(pieces, 2))[:-1] if n > first else np.array([])
    edges = np.unique(np.r_[0, np.round(inner).astype(int), n])
    return edges[(edges >= 0) & (edges <= n)]


# the moves of one pattern-search iteration: every piece by these multiples of the step, at once
_FACTORS = (1.0, 0.5, 0.25, 0.1, -1.0, -0.5, -0.25, -0.1)


def _expand(V: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.repeat(V, np.diff(edges), axis=1)


def _project(u: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.array([u[a:b].mean() for a, b in zip(edges[:-1], edges[1:], strict=True)])


def search_step(sim, target: float, starts, u_range: tuple, settings: OracleSettings, Ts: float) -> dict:
    """The best piecewise-constant input found for one step from one start state.

    Parameters
    ----------
    sim : sma_lab.plants.batch.PaperBatch or RigBatch
        The plant's future from the step's first sample (``simulate(U) -> Y``).
    target : float
        The step's level [N/m].
    starts : sequence of array_like
        Input sequences of the step (n,) [A^2] to start from (every controller's own); each is
        also a candidate as it is.
    u_range : tuple of float
        (u_min, u_max) [A^2].
    settings : OracleSettings
        The search.
    Ts : float
        Sampling period [s].

    Returns
    -------
    dict
        {"u": the input (n,) [A^2], "y": the true stiffness (n,) [N/m], "rmse" [N/m],
        "evaluations": candidates simulated, "from_start": index of the start it began from}.
    """
    n = sim.n
    lo, hi = (float(v) for v in u_range)
    span = hi - lo
    exact = np.clip(np.array([np.asarray(s, dtype=float) for s in starts]), lo, hi)
    edges = piece_edges(n, settings.pieces, int(round(settings.first_piece_s / Ts)))
    m = edges.size - 1

    def cost(U):
        Y = sim.simulate(U)
        return np.sqrt(np.mean((Y - target) ** 2, axis=1)), Y

    proj = np.array([_project(u, edges) for u in exact])
    U0 = np.vstack([exact, _expand(proj, edges)])
    c0, Y0 = cost(U0)
    evals = U0.shape[0]
    i0 = int(np.argmin(c0))
    best_u, best_y, best_c = U0[i0].copy(), Y0[i0].copy(), float(c0[i0])
    k = len(exact)
    j = int(np.argmin(c0[k:]))
    v, cv = proj[j].copy(), float(c0[k + j])
    step = settings.step0 * span
    eye = np.eye(m)
    combo = None
    for _ in range(settings.iters):
        if step < settings.tol * span:
            break
        moves = np.vstack([v + f * step * eye for f in _FACTORS])
        if combo is not None:
            moves = np.vstack([moves, combo])
        moves = np.clip(moves, lo, hi)
        c, _ = cost(_expand(moves, edges))
        evals += moves.shape[0]
        i = int(np.argmin(c))
        if c[i] < cv - 1e-12:
            # the combined move of every piece that improved on its own, tried next iteration
            nf = len(_FACTORS)
            gain = np.where(c[:nf * m] < cv, cv - c[:nf * m], 0.0).reshape(nf, m)
            delta = np.asarray(_FACTORS)[gain.argmax(axis=0)] * step * (gain.max(axis=0) > 0)
            v_old = v
            v, cv = moves[i].copy(), float(c[i])
            combo = np.clip(v_old + delta, lo, hi)[None, :]
        else:
            step *= 0.5
            combo = None
    if cv < best_c:
        U = _expand(v[None, :], edges)
        c, Y = cost(U)
        evals += 1
        if float(c[0]) < best_c:
            best_u, best_y, best_c = U[0], Y[0], float(c[0])
    return {"u": best_u, "y": best_y, "rmse": best_c, "evaluations": int(evals), "from_start": j}


def _replay_copies(plant, u: np.ndarray, starts: np.ndarray) -> list:
    """Deep copies of a plant at the sample indices ``starts`` when driven by the inputs u."""
    plant.reset()
    out, k = [], 0
    for a in starts:
        while k < a:
            plant.step(float(u[k]))
            k += 1
        out.append(copy.deepcopy(plant))
    return out


def oracle_run(plant_factory, records: dict, settings: OracleSettings | None = None,
               band: float = DEFAULT_BAND, smooth_s: float = DEFAULT_SMOOTH_S,
               cycle_s: float = DEFAULT_CYCLE_S) -> dict:
    """The Oracle on one plant and seed, against the controllers' runs on it (module docstring).

    Parameters
    ----------
    plant_factory : callable
        plant_factory() -> a fresh plant, the one every record ran on (same seed).
    records : dict
        {name: sma_lab.loop.LoopRecord} of the controllers on that plant and staircase.
    settings : OracleSettings, optional
        The search.
    band, smooth_s, cycle_s : float
        The step metrics' settling band [-], averaging window [s] and limit-cycle tail [s]
        (sma_lab.metrics).

    Returns
    -------
    dict
        steps_summary-like {"steps": [...], "average": {...}} with per step also "start_from"
        (whose start state the best came from), "evaluations" and the input "u"; and
        "evaluations" in all.

    Raises
    ------
    ValueError
        If records holds no run.
    RuntimeError
        If replaying a controller's inputs on a copy of the plant does not reproduce its run.
    AssertionError
        If the Oracle is worse than a controller on a step (it cannot be, by construction).
    """
    settings = OracleSettings() if settings is None else settings
    if not records:
        raise ValueError("records must hold at least one controller's run")
    names = list(records)
    rec0 = records[names[0]]
    t, y_ref = rec0.t, rec0.y_ref
    Ts = float(t[1] - t[0])
    starts = np.nonzero(np.diff(y_ref))[0] + 1
    ends = np.r_[starts[1:], t.size]
    plant = plant_factory()
    u_range = (plant.limits.u_min, plant.limits.u_max)
    copies = {nm: _replay_copies(plant_factory(), records[nm].u, starts) for nm in names}
    steps, total = [], 0
    for j, (a, b) in enumerate(zip(starts, ends, strict=True)):
        cand = [np.asarray(records[nm].u[a:b], dtype=float) for nm in names]
        own = {o: float(np.sqrt(np.mean((records[o].y_true[a:b] - y_ref[a]) ** 2))) for o in names}
        best = None
        for nm in (names if settings.all_starts else [min(names, key=own.get)]):
            pl = copies[nm][j]
            if abs(pl.true_state().y - records[nm].y_true[a]) > 1e-6:
                raise RuntimeError(f"replaying {nm}'s inputs does not reproduce its run (plant not "
                                   "deterministic given its seed and inputs)")
            res = search_step(batch_simulator(pl, b - a), float(y_ref[a]), cand, u_range, settings, Ts)
            total += res["evaluations"]
            if best is None or res["rmse"] < best[1]["rmse"]:
                best = (nm, res)
        nm, res = best
        for other in names:
            assert res["rmse"] <= own[other] + 1e-9, \
                f"Oracle worse than {other} on step {j}: {res['rmse']} > {own[other]}"
        s = step_metrics(t[a:b], res["y"], y_ref[a - 1], y_ref[a], band, smooth_s)
        s["limit_cycle_pp"] = limit_cycle_pp(t[a:b], res["y"], smooth_s, cycle_s)
        s["input_tv"] = input_tv(res["u"], records[nm].u[a - 1])
        s.update(start_from=nm, evaluations=res["evaluations"], u=res["u"])
        steps.append(s)
    keys = [k for k in STEP_KEYS if k in steps[0]]
    return {"steps": steps, "average": {k: float(np.mean([s[k] for s in steps])) for k in keys},
            "evaluations": int(total)}
