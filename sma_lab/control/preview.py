"""Paper mode's causal limit, and what each sample of foresight buys: a receding-horizon NLP on the
plant's true state, with the next ``preview`` samples of its process noise known (a diagnostic).

The true-state MPC (sma_lab.control.true_state) is the stored EKF-MPC's optimiser on the truth:
its horizon, its control horizon and its tail are the tuned controller's. The full-information
input (sma_lab.control.full_information) knows the noise of the whole level. Between the two,
this controller plans every input of a horizon of ``horizon`` samples from the true state,
re-planned every sample, with the process noise of the next ``preview`` samples added to its
prediction (zero after them: the noise's mean). With ``preview`` = 0 it is causal, the best
certainty-equivalent controller that knows the state: what no reading-fed controller can beat by
more than luck. Raising ``preview`` shows how far ahead a held level needs to see the noise.

The cost, per sample k (normalised like MPCSettings(weights='normalised')):

    sum_{i=1..H} ((y(k+i) - y_ref) / y_span)^2 + R sum_{i=0..H-1} (du(k+i) / u_span)^2

with du(k) = u(k) - u(k-1). The prediction is the plant's own step (multiple shooting), by default
with the plant's own SGPI (paper mode's MPC model is exact), warm-started from the last plan
shifted by a sample. Like the Oracle it reads what a bench cannot: the
hidden state, and with ``preview`` > 0 the noise to come. Only for a PaperPlant.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .._checks import check_int, check_number
from .._signals import call_solver, deferred_signals
from ..plants.batch import PaperBatch
from ..plants.paper import PaperPlant
from .full_information import shooting


@dataclass(frozen=True)
class PreviewSettings:
    """The receding-horizon NLP's horizon, foresight, weight and solver options.

    Parameters
    ----------
    horizon : int
        Samples planned, every one an input [samples] (>= 2: u(k) reaches y from k+2 on).
    preview : int
        Samples of process noise known ahead, 0 <= preview <= horizon [samples] (0: causal).
    R : float
        Weight on (du / u_span)^2 against ((y - y_ref) / y_span)^2 [-].
    eps : float or None
        The prediction's SGPI smoothing [operator units] (None, default: the plant's own; 0.01
        solves in about half the time and holds a little less still).
    tol : float
        IPOPT's convergence tolerance [-].
    max_iter : int
        IPOPT's iteration limit per sample.
    """

    horizon: int = 20
    preview: int = 0
    R: float = 1e-4
    eps: float | None = None
    tol: float = 1e-6
    max_iter: int = 1000

    def __post_init__(self):
        check_int("PreviewSettings.horizon", self.horizon, lo=2)
        check_int("PreviewSettings.preview", self.preview, lo=0)
        if self.preview > self.horizon:
            raise ValueError(f"PreviewSettings.preview must be <= horizon ({self.horizon}), "
                             f"got {self.preview}")
        check_number("PreviewSettings.R", self.R, positive=True)
        if self.eps is not None:
            check_number("PreviewSettings.eps", self.eps, positive=True)
        check_number("PreviewSettings.tol", self.tol, positive=True)
        check_int("PreviewSettings.max_iter", self.max_iter, lo=1)


class PreviewMPC:
    """Receding-horizon NLP on a PaperPlant's true state with ``preview`` samples of its noise known.

    Parameters
    ----------
    plant : sma_lab.plants.paper.PaperPlant
        The plant the loop runs (read through its state and, with preview > 0, its noise to come;
        never changed).
    y_span : float
        The output scale of the cost [N/m] (the identified output range, PlantLimits.y_span).
    settings : PreviewSettings, optional
        Horizon, preview, weight and solver options.
    """

    def __init__(self, plant: PaperPlant, y_span: float, settings: PreviewSettings | None = None):
        if not isinstance(plant, PaperPlant):
            raise ValueError(f"the preview MPC needs a PaperPlant (its state and noise are the model's), "
                             f"got a {type(plant).__name__}")
        self.plant, self.y_span = plant, check_number("y_span", y_span, positive=True)
        self.settings = PreviewSettings() if settings is None else settings
        p = self.settings.preview
        self.name = "causal NLP" if p == 0 else f"preview {p}"
        self._solver = self._build()
        self.reset()

    def _build(self):
        """The NLP as a casadi nlpsol with parameters [x(k), omega (H, nx), y_ref, u(k-1)]."""
        import casadi as ca

        from ..models.statespace import StateSpaceModel

        s, plant = self.settings, self.plant
        model = plant.model
        if s.eps is not None:
            model = StateSpaceModel(replace(model.preset, eps=s.eps))
        H, nx = s.horizon, model.nx
        u_span = plant.limits.u_max - plant.limits.u_min
        with deferred_signals():  # CasADi swallows a Ctrl-C met while it builds (sma_lab._signals)
            X, U = ca.MX.sym("X", nx, H + 1), ca.MX.sym("U", 1, H)
            P = ca.MX.sym("P", nx * (H + 1) + 2)
            x0, W = P[:nx], ca.reshape(P[nx:nx * (H + 1)], nx, H)
            y_ref, u_prev = P[-2], P[-1]
            defects, y = shooting(model.casadi(), X, U, W)
            g = ca.veccat(X[:, 0] - x0, defects)
            du = ca.horzcat(U[0] - u_prev, ca.diff(U, 1, 1))
            f = ca.sumsqr((y - y_ref) / self.y_span) + s.R * ca.sumsqr(du / u_span)
            solver = ca.nlpsol("preview_mpc", "ipopt", {"x": ca.veccat(X, U), "f": f, "g": g, "p": P},
                               {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": s.tol,
                                                               "max_iter": s.max_iter}})
        lim = plant.limits
        self._lbx = np.r_[np.full(nx * (H + 1), -np.inf), np.full(H, lim.u_min)]
        self._ubx = np.r_[np.full(nx * (H + 1), np.inf), np.full(H, lim.u_max)]
        self._nx = nx
        return solver

    def reset(self) -> None:
        """A cold start and u(k-1) = 0."""
        self._z, self.u_prev = None, 0.0

    def state(self) -> np.ndarray:
        """The state the plan starts from: the plant's truth.

        Returns
        -------
        numpy.ndarray
            [T degC, w_1..w_n] (nx,).
        """
        return np.asarray(self.plant.true_state().x, dtype=float)

    def _noise_ahead(self) -> np.ndarray:
        """omega (H, nx): the plant's next ``preview`` process-noise draws, zero after them."""
        s = self.settings
        W = np.zeros((s.horizon, self._nx))
        if s.preview:
            W[:s.preview] = PaperBatch(self.plant, s.preview + 1).omega
        return W

    def step(self, reading, y_ref: float):
        """One NLP from ``state()`` and the noise ahead; the input to hold for the next period.

        Parameters
        ----------
        reading : sma_lab.plants.base.Reading
            The instruments now (not used: the plan starts from ``state()``).
        y_ref : float
            Stiffness reference [N/m], held over the horizon.

        Returns
        -------
        tuple
            (u [A^2], info) with the solver's success, status and solve time [s]. A solve that
            did not converge still applies its last iterate, clipped to the supply's range.
        """
        H, nx = self.settings.horizon, self._nx
        x = self.state()
        par = np.r_[x, self._noise_ahead().ravel(), float(y_ref), self.u_prev]
        if self._z is None:
            z0 = np.r_[np.tile(x, H + 1), np.full(H, self.u_prev)]
        else:  # the last plan shifted by one sample, its first state the truth now
            X = self._z[:nx * (H + 1)].reshape(H + 1, nx)
            Uo = self._z[nx * (H + 1):]
            z0 = np.r_[x, X[2:].ravel(), X[-1], Uo[1:], Uo[-1]]
        t0 = time.perf_counter()
        sol, stats = call_solver(self._solver, x0=z0, p=par, lbx=self._lbx, ubx=self._ubx, lbg=0.0, ubg=0.0)
        dt = time.perf_counter() - t0
        self._z = np.asarray(sol["x"], dtype=float).ravel()
        lim = self.plant.limits
        u = float(np.clip(self._z[nx * (H + 1)], lim.u_min, lim.u_max))
        self.u_prev = u
        return u, {"success": bool(stats.get("success", False)),
                   "status": str(stats.get("return_status", "unknown")), "solve_time_s": dt}
