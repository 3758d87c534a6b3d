"""A global-best particle swarm optimiser with differential moves, vectorised over the swarm.

The objective is called once per iteration with all P positions (a (P, d) array), so with
sma_lab.identify.Objective the whole swarm is one batched hysteresis simulation.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from .._checks import check_bool, check_int, check_number


# --- the particle swarm -----------------------------------------------------------------------
@dataclass(frozen=True)
class PSOOptions:
    """Global-best PSO settings.

    n_particles >= 2, iters >= 1; inertia w (optionally falling linearly to inertia_end) and
    accelerations c1 (towards the particle's own best) and c2 (towards the swarm's best). The
    defaults w = 0.5, c1 = 2.0, c2 = 1.5, v_max = 0.15 were chosen on the rig's identification
    record (12 seeds, 6040 evaluations): with the usual constriction values (0.7298, 1.49618,
    1.49618) more runs ended in poor basins; a stronger pull to each particle's own best and a
    tighter clamp keep the swarm exploring longer. v_max: velocity clamp as a fraction of each
    bound's width, in (0, 1]. boundary: 'reflect' (mirror the position, reverse the velocity) or
    'clip' (stop at the wall, zero the velocity). Stop early when the best cost has
    not improved by a relative stall_tol for stall_iters iterations. progress: a tqdm bar.

    Differential moves (de_rate, de_f, de_cr). Each iteration a random fraction de_rate of the
    particles skips the velocity step and jumps to a differential trial around the swarm's best,
    g + de_f (p_a - p_b) with p_a, p_b two random personal bests, crossed per coordinate with
    probability de_cr against the particle's own best and clipped to the box (the DE/best/1/bin
    move of differential evolution, as in the DEPSO hybrids, Zhang & Xie 2003); the jump,
    clamped, becomes the particle's velocity. Why: the rig's cost has long, narrow, oblique
    valleys (at a fitted optimum the Gauss-Newton Hessian, in units of the box widths, has a
    condition number near 2e8, its flattest directions mixing tau, c and the envelope offsets);
    a global-best swarm collapses onto the valley floor and then creeps along it with
    axis-by-axis random steps, while a difference of two personal bests points along the valley.
    On the rig's record (40 particles, seeds 100-129, not the benchmark's) the median final cost
    fell from 0.753 to 0.731 at 150 iterations and from 0.704 to 0.597 at 500. de_rate = 0 is
    the plain global-best PSO.
    """

    n_particles: int = 40
    iters: int = 150
    inertia: float = 0.5
    inertia_end: float | None = None
    c1: float = 2.0
    c2: float = 1.5
    v_max: float = 0.15
    boundary: str = "reflect"
    stall_iters: int = 30
    stall_tol: float = 1e-6
    de_rate: float = 0.2
    de_f: float = 0.5
    de_cr: float = 0.9
    progress: bool = False

    def __post_init__(self):
        for name, lo in (("n_particles", 2), ("iters", 1), ("stall_iters", 1)):
            check_int(f"PSOOptions.{name}", getattr(self, name), lo=lo)
        for name in ("inertia", "c1", "c2", "stall_tol", "inertia_end"):
            v = getattr(self, name)
            if v is None and name == "inertia_end":
                continue
            check_number(f"PSOOptions.{name}", v, nonneg=True)
        for name in ("de_rate", "de_cr"):
            check_number(f"PSOOptions.{name}", getattr(self, name), lo=0.0, hi=1.0)
        check_number("PSOOptions.de_f", self.de_f, positive=True)
        check_number("PSOOptions.v_max", self.v_max)
        if not 0 < self.v_max <= 1:
            raise ValueError(f"PSOOptions.v_max must lie in (0, 1], got {self.v_max!r}")
        if self.boundary not in ("reflect", "clip"):
            raise ValueError(f"PSOOptions.boundary must be 'reflect' or 'clip', got {self.boundary!r}")
        check_bool("PSOOptions.progress", self.progress)


@dataclass
class PSOResult:
    """x: best position, cost: its cost; history[j]: best cost after iteration j (0 = the initial
    swarm); n_evals: objective evaluations; n_iters: iterations run; stop: 'stall' or 'iters';
    wall_s: seconds;
    pbest, pbest_cost: every particle's best position (P, d) and cost (P,) at the end;
    snapshots: {iteration j: the PSOResult the same call with iters=j would have returned} for
    the iterations asked for (pso's ``snapshots``)."""

    x: np.ndarray
    cost: float
    history: np.ndarray
    n_evals: int
    n_iters: int
    stop: str
    wall_s: float
    pbest: np.ndarray | None = None
    pbest_cost: np.ndarray | None = None
    snapshots: dict | None = None


def _keep_inside(x, v, low, high, boundary):
    if boundary == "clip":
        out = (x < low) | (x > high)
        return np.clip(x, low, high), np.where(out, 0.0, v)
    over, under = x > high, x < low
    x = np.where(over, 2 * high - x, np.where(under, 2 * low - x, x))
    v = np.where(over | under, -v, v)
    return np.clip(x, low, high), v  # clip: a second wall within one step (v_max <= width)


def _differential_moves(x, x_new, v, pbest, g, vmax, low, high, o, rng):
    """Replace a random fraction de_rate of the particles' moves by DE/best/1/bin trials."""
    moved = rng.random(len(x)) < o.de_rate
    m = int(moved.sum())
    if m == 0:
        return x_new, v
    a, b = rng.integers(0, len(x), (2, m))
    trial = pbest[g] + o.de_f * (pbest[a] - pbest[b])
    trial = np.where(rng.random(trial.shape) < o.de_cr, trial, pbest[moved])
    trial = np.clip(trial, low, high)
    x_new, v = x_new.copy(), v.copy()
    v[moved] = np.clip(trial - x[moved], -vmax, vmax)  # the swarm's memory of the jump
    x_new[moved] = trial
    return x_new, v


def pso(fun, low, high, options: PSOOptions | None = None, seed=0, x0=None, snapshots=()) -> PSOResult:
    """Minimise fun over the box [low, high] with a global-best particle swarm.

    fun maps positions (P, d) to costs (P,) in one call (the swarm is evaluated as a batch).
    seed: an int or a numpy Generator; x0: optional (m, d) positions placed in the initial swarm
    (the rest is uniform in the box). snapshots: iterations j < options.iters at which to keep
    the result a run with iters=j would give (PSOResult.snapshots): one run answers "what do
    twice the iterations buy" without repeating the first half. Only with a constant inertia
    (inertia_end None): a falling inertia depends on the total, so a shorter run differs.
    """
    from tqdm.auto import tqdm

    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if low.ndim != 1 or low.shape != high.shape or not np.all(low < high):
        raise ValueError("pso: low and high must be 1-D of equal length with low < high everywhere")
    o = PSOOptions() if options is None else options
    snapshots = sorted({int(j) for j in snapshots})
    if snapshots and (snapshots[0] < 1 or snapshots[-1] >= o.iters):
        raise ValueError(f"pso: snapshots must lie in [1, {o.iters - 1}] iterations, got {snapshots}")
    if snapshots and o.inertia_end is not None:
        raise ValueError("pso: snapshots need a constant inertia (inertia_end None): a falling inertia "
                         "follows the total number of iterations")
    kept = {}
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    t0 = time.perf_counter()
    width = high - low
    vmax = o.v_max * width
    x = low + rng.random((o.n_particles, low.size)) * width
    if x0 is not None:
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))[: o.n_particles]
        x[: len(x0)] = np.clip(x0, low, high)
    v = rng.uniform(-1, 1, x.shape) * vmax
    cost = np.asarray(fun(x), dtype=float)
    pbest, pcost = x.copy(), cost.copy()
    g = int(np.argmin(pcost))
    history = [pcost[g]]
    n_evals, stall, stop = o.n_particles, 0, "iters"
    # TQDM_DISABLE (tqdm's own switch; `sma-lab site` sets it) also silences an asked-for bar, so a
    # static copy of a notebook keeps no "PSO: 0%" residue
    quiet = os.environ.get("TQDM_DISABLE", "").lower() not in ("", "0", "false")
    bar = tqdm(total=o.iters, desc="PSO", disable=quiet or not o.progress, leave=False)
    w_end = o.inertia if o.inertia_end is None else o.inertia_end
    for it in range(o.iters):
        inertia = o.inertia + (w_end - o.inertia) * it / max(o.iters - 1, 1)
        r1, r2 = rng.random(x.shape), rng.random(x.shape)
        v = inertia * v + o.c1 * r1 * (pbest - x) + o.c2 * r2 * (pbest[g] - x)
        v = np.clip(v, -vmax, vmax)
        x_new, v = _keep_inside(x + v, v, low, high, o.boundary)
        if o.de_rate > 0:
            x_new, v = _differential_moves(x, x_new, v, pbest, g, vmax, low, high, o, rng)
        x = x_new
        cost = np.asarray(fun(x), dtype=float)
        n_evals += o.n_particles
        better = cost < pcost
        pbest[better], pcost[better] = x[better], cost[better]
        best_before = history[-1]
        g = int(np.argmin(pcost))
        history.append(pcost[g])
        stall = stall + 1 if best_before - pcost[g] <= o.stall_tol * abs(best_before) else 0
        bar.update(1)
        bar.set_postfix(cost=f"{pcost[g]:.4g}", refresh=False)
        if stall >= o.stall_iters:
            stop = "stall"
            break
        if it + 1 in snapshots:
            kept[it + 1] = PSOResult(pbest[g].copy(), float(pcost[g]), np.array(history), n_evals,
                                     len(history) - 1, "iters", time.perf_counter() - t0, pbest.copy(),
                                     pcost.copy())
    bar.close()
    for j in snapshots:  # a run that stalled first: the shorter run would have stalled there too
        kept.setdefault(j, None)
    res = PSOResult(pbest[g].copy(), float(pcost[g]), np.array(history), n_evals, len(history) - 1,
                    stop, time.perf_counter() - t0, pbest, pcost)
    if snapshots:
        res.snapshots = {j: (r if r is not None else res) for j, r in kept.items()}
    return res
