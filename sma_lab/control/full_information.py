"""The full-information limit of a paper-mode staircase: every sample's input optimised, level by
level, with the plant's state and its noise to come known (a diagnostic, like the Oracle).

The Oracle (sma_lab.control.oracle) searches a piecewise-constant input whose pieces grow to the
end of the step, the last one a hold. On a rig, whose noise is in its sensors, a hold is what a
settled level needs. Paper mode's process noise moves the operators every sample (a random walk
inside each operator's band), and a held input lets the spring wander with them: the Oracle's
limit cycles there (several N/m) are its hold's, not what the plant allows. Here every sample's
input is a decision: per level of the staircase one NLP (CasADi + IPOPT, multiple shooting on
the model's own step with the plant's noise realisation added, the input in the supply's range)
minimises the sum of squared errors of the true stiffness over the level, its last input's
effect on the next sample included. The levels are solved in order, each from the state the
previous level's inputs left (one input sequence for the whole staircase, none of it looking past
its level's end), and each NLP starts from the controllers' input on that level that does best
from that state; if the solver ends worse than its start, the start is kept.

The result is replayed through a fresh plant (sma_lab.loop.run) and judged by the same metrics as
the controllers. Like the Oracle it is not a controller a bench can run: it reads the hidden
state and the noise to come. Beside the true-state MPC (sma_lab.control.true_state, the truth
now, not the noise to come) it separates what a causal controller cannot know from what the
plant cannot do. Only for a PaperPlant, whose state and step are the model's.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from .._checks import check_int, check_number
from .._signals import call_solver, deferred_signals, pending
from ..loop import LoopRecord, run
from ..plants.batch import PaperBatch
from ..plants.paper import PaperPlant, batch_step


@dataclass(frozen=True)
class FullInfoSettings:
    """The per-level NLP's solver options.

    Parameters
    ----------
    tol : float
        IPOPT's convergence tolerance [-].
    max_iter : int
        IPOPT's iteration limit per level and stage.
    homotopy_eps : float or None
        The SGPI smoothing of the first stage [operator units] (None: the plant's model alone).
    """

    tol: float = 1e-6
    max_iter: int = 2000
    homotopy_eps: float | None = 0.01

    def __post_init__(self):
        check_number("FullInfoSettings.tol", self.tol, positive=True)
        check_int("FullInfoSettings.max_iter", self.max_iter, lo=1)
        if self.homotopy_eps is not None:
            check_number("FullInfoSettings.homotopy_eps", self.homotopy_eps, positive=True)


class _Replay:
    """A fixed input sequence as a controller (reset / step), to replay it through sma_lab.loop.run."""

    name = "full information"

    def __init__(self, u: np.ndarray):
        self.u, self.k = np.asarray(u, dtype=float), 0

    def reset(self) -> None:
        self.k = 0

    def step(self, reading, y_ref: float):
        u = float(self.u[self.k])
        self.k += 1
        return u, {}


def _states(model, x0: np.ndarray, omega: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The states (nx, n + 1) from x0 under inputs u (n,) and process noise omega (n, nx)."""
    X = np.empty((model.nx, u.size + 1))
    X[:, 0] = x0
    for k in range(u.size):
        X[:, k + 1] = batch_step(model, X[:, k], u[k]) + omega[k]
    return X


@functools.cache
def _stop_on_signal():
    """The class of IPOPT's iteration callback (built once casadi is imported, as everywhere here)."""
    import casadi as ca

    class StopOnSignal(ca.Callback):
        """IPOPT's iteration callback: stop (a nonzero return) once a Ctrl-C or SIGTERM is held."""

        def __init__(self, nz: int, ng: int):
            ca.Callback.__init__(self)
            self.nz, self.ng = nz, ng
            self.construct("stop_on_signal", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            sizes = {"f": 1, "x": self.nz, "lam_x": self.nz, "g": self.ng, "lam_g": self.ng}
            n = sizes.get(ca.nlpsol_out(i), 0)
            return ca.Sparsity.dense(n, 1) if n else ca.Sparsity(0, 0)

        def eval(self, arg):
            return [1 if pending() else 0]

    return StopOnSignal


def shooting(cm, X, U, W):
    """Multiple shooting on a model's CasADi step, the one prediction of the paper-mode NLPs.

    Parameters
    ----------
    cm : types.SimpleNamespace
        StateSpaceModel.casadi() (its step F and output equation h).
    X : casadi.MX
        The states (nx, n + 1) [degC, operator units], X[:, 0] the present.
    U : casadi.MX
        The inputs (1, n) [A^2], u_k held from sample k to k + 1.
    W : casadi.MX or casadi.DM
        The process noise added to each step (nx, n).

    Returns
    -------
    tuple
        (defects, y): vec(X[:, 1:] - F(X[:, :-1], U) - W), zero on a feasible plan, and the
        stiffness of samples 1..n (1, n) [N/m] from the model's output equation z = H x = [T, y].
    """
    import casadi as ca

    n = U.shape[1]
    return ca.vec(X[:, 1:] - cm.F.map(n)(X[:, :-1], U) - W), cm.h.map(n)(X[:, 1:])[1, :]


def _nlp(model, x0: np.ndarray, omega: np.ndarray, y_ref: float, u0: np.ndarray, limits,
         settings: FullInfoSettings) -> tuple:
    """IPOPT on one level with ``model``'s step: (u (n,), return status, iterations).

    Multiple shooting: z = [vec(X) (nx, n + 1), u (n,)], X[:, 0] fixed to x0 by its bounds, the
    step X[:, k+1] = F(X[:, k], u_k) + omega_k as equality constraints. Built inside
    deferred_signals and solved through call_solver, so a Ctrl-C while IPOPT iterates stops the
    run instead of ending as a failed solve (sma_lab._signals); a level's solve can take half a
    minute, so the iteration callback ends it at the next iteration once a signal is held."""
    import casadi as ca

    n, nx = omega.shape[0], model.nx
    with deferred_signals():
        X, U = ca.MX.sym("X", nx, n + 1), ca.MX.sym("U", 1, n)
        g, y = shooting(model.casadi(), X, U, ca.DM(omega.T))
        f = ca.sumsqr(y - y_ref)
        stop = _stop_on_signal()(nx * (n + 1) + n, nx * n)  # referenced until the solve returns
        solver = ca.nlpsol("full_information", "ipopt", {"x": ca.veccat(X, U), "f": f, "g": g},
                           {"print_time": False, "iteration_callback": stop,
                            "ipopt": {"print_level": 0, "sb": "yes", "tol": settings.tol,
                                      "max_iter": settings.max_iter}})
    lbx = np.r_[x0, np.full(nx * n, -np.inf), np.full(n, limits.u_min)]
    ubx = np.r_[x0, np.full(nx * n, np.inf), np.full(n, limits.u_max)]
    z0 = np.r_[_states(model, x0, omega, u0).ravel(order="F"), u0]
    sol, stats = call_solver(solver, x0=z0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    # a solve that did not converge still has an iterate; the caller judges it on the plant's step
    u = np.clip(np.asarray(sol["x"], dtype=float).ravel()[nx * (n + 1):], limits.u_min, limits.u_max)
    return u, str(stats.get("return_status", "unknown")), int(stats.get("iter_count", 0))


def solve_level(batch: PaperBatch, y_ref: float, u0, settings: FullInfoSettings | None = None) -> dict:
    """The inputs of one level with its noise known: min sum of (y_k - y_ref)^2 over its samples.

    With eps = 1e-3 the SGPI is nearly as sharp as the play operator and IPOPT needs well over a
    thousand iterations on a large step; it is first solved on the model smoothed to
    ``settings.homotopy_eps`` (a few hundred), and the plant's own model is solved from there.

    Parameters
    ----------
    batch : sma_lab.plants.batch.PaperBatch
        The plant at the level's first sample, n + 1 samples long (its state x0 and its process
        noise realisation omega (n, nx) are read).
    y_ref : float
        The level [N/m].
    u0 : array_like
        The start (n,) [A^2], held from each sample to the next.
    settings : FullInfoSettings, optional
        The solver's options.

    Returns
    -------
    dict
        {"u" (n,) [A^2], "y" (n + 1,) [N/m] the true stiffness it gives (sample 0 the present),
        "sse" [(N/m)^2] of samples 1..n (sample 0 is the past's), "sse_start" of u0, "status"
        IPOPT's return status on the plant's model (or "start kept"), "iterations" (both stages)}.
    """
    from dataclasses import replace

    from ..models.statespace import StateSpaceModel

    settings = FullInfoSettings() if settings is None else settings
    model, lim, omega = batch.model, batch.limits, batch.omega
    n = omega.shape[0]
    u0 = np.clip(np.asarray(u0, dtype=float).reshape(n), lim.u_min, lim.u_max)

    def judged(u):  # on the plant's own simulator: the stiffness a replay gives, and its SSE
        y = batch.simulate(np.r_[u, 0.0])[0]
        return y, float(np.sum((y[1:] - y_ref) ** 2))

    y0, sse0 = judged(u0)
    u, iters = u0, 0
    h = settings.homotopy_eps
    if h is not None and h > model.preset.eps:
        u, _, iters = _nlp(StateSpaceModel(replace(model.preset, eps=h)), batch.x0, omega, y_ref, u0, lim,
                           settings)
    u, status, more = _nlp(model, batch.x0, omega, y_ref, u, lim, settings)
    y, s = judged(u)
    if not s <= sse0:
        u, y, s, status = u0, y0, sse0, "start kept"
    return {"u": u, "y": y, "sse": s, "sse_start": sse0, "status": status, "iterations": iters + more}


def full_information_run(plant_factory, records: dict, settings: FullInfoSettings | None = None,
                         progress: bool = False) -> dict:
    """The full-information input of a paper-mode staircase and its replay (module docstring).

    Parameters
    ----------
    plant_factory : callable
        plant_factory() -> a fresh PaperPlant, the one every record ran on (same seed).
    records : dict
        {name: sma_lab.loop.LoopRecord} of controllers on that plant and staircase: their inputs
        start each level's NLP.
    settings : FullInfoSettings, optional
        The solver's options.
    progress : bool
        A tqdm bar over the levels.

    Returns
    -------
    dict
        {"record": LoopRecord of the replay, "metrics": its steps_summary, "levels": per level
        {"start_from", "status", "iterations", "sse", "sse_start"}, "wall_s"}.

    Raises
    ------
    ValueError
        If the plant is not a PaperPlant, there are no records, or the records' levels are not
        all of one length.
    RuntimeError
        If the replay does not reproduce the NLP's stiffness (the noise was not read right).
    """
    from tqdm.auto import tqdm

    if not records:
        raise ValueError("records must hold at least one controller's run")
    plant = plant_factory()
    if not isinstance(plant, PaperPlant):
        raise ValueError(f"the full-information limit needs a PaperPlant (its state and step are the "
                         f"model's), got a {type(plant).__name__}")
    rec0 = next(iter(records.values()))
    scenario = _scenario_of(rec0)  # checked before any solve: the replay runs it
    y_ref, N, L = rec0.y_ref, rec0.t.size, scenario.samples_per_level
    starts = np.arange(0, N, L)
    ends = starts + L
    t0 = time.perf_counter()
    plant.reset()
    u_all, levels, y_pred = np.zeros(N), [], np.empty(N)
    for a, b in tqdm(list(zip(starts, ends, strict=True)), desc="levels", disable=not progress, leave=False):
        batch = PaperBatch(plant, b - a + 1)
        cand = {nm: np.asarray(r.u[a:b], dtype=float) for nm, r in records.items()}
        Y = batch.simulate(np.array([np.r_[u, 0.0] for u in cand.values()]))
        start = list(cand)[int(np.argmin(np.sum((Y[:, 1:] - y_ref[a]) ** 2, axis=1)))]
        res = solve_level(batch, float(y_ref[a]), cand[start], settings)
        u_all[a:b] = res["u"]
        y_pred[a:b] = res["y"][:-1]
        keep = ("status", "iterations", "sse", "sse_start")
        levels.append({"start_from": start, **{k: res[k] for k in keep}})
        for u in res["u"]:
            plant.step(float(u))
    rec: LoopRecord = run(_Replay(u_all), plant_factory(), scenario)
    if not np.allclose(rec.y_true, y_pred, atol=1e-6):
        raise RuntimeError("replaying the full-information input does not give the stiffness its NLP "
                           "predicted (the plant's noise was not read as it draws it)")
    return {"record": rec, "metrics": rec.metrics(), "levels": levels, "wall_s": time.perf_counter() - t0}


def _scenario_of(record: LoopRecord):
    """The Scenario a record ran (its levels, each level's length and Ts)."""
    from ..loop import Scenario

    y, t = record.y_ref, record.t
    starts = np.r_[0, np.nonzero(np.diff(y))[0] + 1]
    lengths = np.diff(np.r_[starts, y.size])
    if np.any(lengths != lengths[0]):
        raise ValueError("the records' staircase must hold every level equally long")
    Ts = float(t[1] - t[0])
    return Scenario(levels=tuple(float(v) for v in y[starts]), step_s=float(lengths[0] * Ts), Ts=Ts)
