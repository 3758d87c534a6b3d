"""Running a filter over a whole record, and the paper's test input (Section 4).

Record convention (one for the truth, the filter and the metrics): samples k = 0..N-1 at
t_k = k Ts; ``x[k]`` is the true state, ``z[k]`` its noisy measurement, and ``u[k]`` the input
held from t_k to t_{k+1} (so u[N-1] is never used). The filter updates with z[0] from its prior
and then, for k >= 1, predicts with u[k-1] and updates with z[k].

NEES = e^T P^-1 e (e = x - x_hat) and NIS = nu^T S^-1 nu come with every run
(sma_lab.estimation.consistency for their chi-square bands).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.statespace import StateSpaceModel
from ..plants.paper import PaperPlant
from .ekf import SGPIEKF, NoiseSpec, check_covariance, default_P0


# --- excitation, truth, runner ------------------------------------------------------------------
def paper_excitation(Ts: float = 0.1, duration: float = 100.0, on: float = 50.0,
                     time_unit: str = "sample") -> np.ndarray:
    """The paper's test input u = 0.5 (sin(0.005 t) + 1) for ``on`` seconds, then 0 [A^2].

    The paper does not say what t is. time_unit='s' reads t in seconds: over 50 s the sine
    moves 0.25 rad and u creeps from 0.50 to 0.62, a step more than a sinusoid. time_unit=
    'sample' reads t as the sample index (0.05 rad/s at Ts = 0.1): u rises from 0.5 to 1 and
    falls back to 0.8. Samples k = 0..round(duration/Ts)-1.
    """
    if time_unit not in ("sample", "s"):
        raise ValueError(f"time_unit must be 'sample' or 's', got {time_unit!r}")
    for name, v in (("Ts", Ts), ("duration", duration)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    N = int(round(duration / Ts))
    k = np.arange(N)
    t = k * Ts if time_unit == "s" else k.astype(float)
    u = 0.5 * (np.sin(0.005 * t) + 1.0)
    u[k * Ts >= on - 1e-9] = 0.0
    return u


@dataclass(frozen=True, eq=False)
class Record:
    """A simulated run: t [s] (N,), u [A^2] (N,), true states x (N, nx), measurements z (N, 2),
    and the noise that made it."""

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    z: np.ndarray
    noise: NoiseSpec
    seed: int | None = None

    @property
    def T(self) -> np.ndarray:
        return self.x[:, 0]

    @property
    def w(self) -> np.ndarray:
        return self.x[:, 1:]


def simulate_truth(model: StateSpaceModel, u, noise: NoiseSpec, seed=0, x0=None) -> Record:
    """The paper-mode truth: the SGPI state-space model driven by u with process noise
    omega ~ N(0, Q) and measurement noise nu ~ N(0, R), run by sma_lab.plants.paper.PaperPlant.

    Parameters
    ----------
    model : StateSpaceModel
        The model.
    u : array_like
        Inputs u = I^2 [A^2] (N,).
    noise : NoiseSpec
        Q (nx, nx) and R (2, 2).
    seed : int or numpy.random.Generator
        The noise's seed.
    x0 : array_like, optional
        Initial state (default model.initial_state(): T0 = 20 degC, virgin operators).

    Returns
    -------
    Record
        t [s], u, x (N, nx), z (N, 2), the noise and the seed.
    """
    if not isinstance(noise, NoiseSpec):
        raise ValueError("noise must be a NoiseSpec")
    if noise.nx != model.nx:
        raise ValueError(f"noise.Q is for {noise.nx} states, the model has {model.nx}")
    traj = PaperPlant(model, noise, seed=seed, x0=x0).simulate(u)
    return Record(t=traj.t, u=traj.u, x=traj.x, z=traj.z, noise=noise,
                  seed=seed if isinstance(seed, (int, np.integer)) else None)


@dataclass(frozen=True, eq=False)
class EKFRun:
    """Filter output over a record: x_hat (N, nx), P (N, nx, nx) posterior covariances,
    innovations (N, 2), S (N, 2, 2), NEES (N,), NIS (N,) and the estimated stiffness y_hat (N,)
    [N/m]."""

    x_hat: np.ndarray
    P: np.ndarray
    innovations: np.ndarray
    S: np.ndarray
    nees: np.ndarray
    nis: np.ndarray
    y_hat: np.ndarray

    @property
    def T_hat(self) -> np.ndarray:
        return self.x_hat[:, 0]


def run_ekf(model: StateSpaceModel, record: Record, noise: NoiseSpec | None = None, x0=None,
            P0=None, filter_cls=SGPIEKF) -> EKFRun:
    """Run the EKF over a record (module docstring for the timing convention).

    noise: the filter's Q_a, R_a (default: the record's true noise, as in the paper); x0: the
    initial estimate (default the model's initial state); P0: default_P0(). NEES uses the
    record's true states.
    """
    noise = record.noise if noise is None else noise
    x0 = model.initial_state() if x0 is None else x0
    P0 = default_P0(model.n_ops) if P0 is None else P0
    kf = filter_cls(model, noise.Q, noise.R, x0, P0)
    N, nx = record.x.shape
    x_hat = np.empty((N, nx))
    P = np.empty((N, nx, nx))
    inn = np.empty((N, 2))
    S = np.empty((N, 2, 2))
    nis = np.empty(N)
    for k in range(N):
        if k > 0:
            kf.predict(record.u[k - 1])
        kf.update(record.z[k])
        x_hat[k], P[k], inn[k], S[k], nis[k] = kf.x, kf.P, kf.y, kf.S, kf.nis
    e = record.x - x_hat
    nees = np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
    return EKFRun(x_hat=x_hat, P=P, innovations=inn, S=S, nees=nees, nis=nis,
                  y_hat=x_hat[:, 1:] @ model.p)


# --- the unscented filter, for comparison ------------------------------------------------------
def run_ukf(model: StateSpaceModel, record: Record, noise: NoiseSpec | None = None, x0=None, P0=None,
            alpha: float = 1e-3, beta: float = 2.0, kappa: float = 0.0) -> EKFRun:
    """The same run with filterpy's UnscentedKalmanFilter (Merwe sigma points, 2 nx + 1 = 25 of
    them, each propagated through the nonlinear model): no Jacobian, 25 model steps per sample.
    Same conventions and outputs as run_ekf (innovations and S from the UKF's update)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    noise = record.noise if noise is None else noise
    nx = model.nx
    x0 = model.initial_state() if x0 is None else np.asarray(x0, float)
    P0 = check_covariance(default_P0(model.n_ops) if P0 is None else P0, "P0", nx)
    pts = MerweScaledSigmaPoints(nx, alpha=alpha, beta=beta, kappa=kappa)
    ukf = UnscentedKalmanFilter(dim_x=nx, dim_z=2, dt=model.thermal.Ts, points=pts,
                                fx=lambda x, dt, u=0.0: model.step(x, u), hx=lambda x: model.H @ x)
    ukf.x, ukf.P = x0.copy(), P0.copy()
    ukf.Q, ukf.R = noise.Q, noise.R
    N = record.x.shape[0]
    x_hat, P = np.empty((N, nx)), np.empty((N, nx, nx))
    inn, S, nis = np.empty((N, 2)), np.empty((N, 2, 2)), np.empty(N)
    for k in range(N):
        if k > 0:
            ukf.predict(u=float(record.u[k - 1]))
        else:
            # the UKF's update needs sigma points of the prior: make them for x0, P0
            ukf.sigmas_f = pts.sigma_points(ukf.x, ukf.P)
        ukf.update(record.z[k])
        x_hat[k], P[k], inn[k], S[k] = ukf.x, ukf.P, ukf.y, ukf.S
        nis[k] = float(ukf.y @ np.linalg.solve(ukf.S, ukf.y))
    e = record.x - x_hat
    nees = np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
    return EKFRun(x_hat=x_hat, P=P, innovations=inn, S=S, nees=nees, nis=nis, y_hat=x_hat[:, 1:] @ model.p)
