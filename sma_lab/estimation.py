"""The extended Kalman filter of the paper (Section 3.2), its simulation (Section 4) and checks.

    x(k+1) = f(x(k)) + B u(k) + omega(k),  omega ~ N(0, Q)      (process, 12 states)
    z(k)   = H x(k) + nu(k),               nu ~ N(0, R)         (T [degC] and y [N/m])

The filter is filterpy's ``ExtendedKalmanFilter`` with the one change the SGPI model needs:
filterpy predicts linearly (x = F x + B u), so ``predict_x`` is overridden to propagate the
nonlinear f(x) + B u and to set F to the model's Jacobian at the prior state; the covariance
step P = F P F^T + Q and the (Joseph-form) update are filterpy's own. H is constant.

Record convention (one for the truth, the filter and the metrics): samples k = 0..N-1 at
t_k = k Ts; ``x[k]`` is the true state, ``z[k]`` its noisy measurement, and ``u[k]`` the input
held from t_k to t_{k+1} (so u[N-1] is never used). The filter updates with z[0] from its prior
and then, for k >= 1, predicts with u[k-1] and updates with z[k].

Consistency: NEES = e^T P^-1 e (e = x - x_hat, 12 dof) and NIS = nu^T S^-1 nu (innovation nu,
2 dof) are chi-square distributed when the filter's model and noise are right; ``chi2_band``
gives the two-sided band for their average over several seeds.

The paper's studies built on this filter (Tables 3-4, Figures 10-11, the NEES/NIS check and the
`sma-lab reproduce` section "ekf") are in sma_lab.estimation_studies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .model import StateSpaceModel

# Q_c = diag(0.1^2, 0.01^2 x 11) (Section 4): std 0.1 degC per step on T, 0.01 on each w_i.
PAPER_Q_STD = (0.1, 0.01)
# R_c: the paper prints diag(0.25^2, 0.25^2), but its Table 3 "measured" MSEs (0.2499, 0.2409)
# are the variance of noise with std 0.5. Both readings are kept (docs/paper_notes.md section 5); the keys
# are the ones of results.json.
R_READINGS = {"R_std_0.25": 0.25, "R_std_0.5": 0.5}


# --- covariances -------------------------------------------------------------------------------
def check_covariance(M, name: str, n: int, rtol: float = 1e-9) -> np.ndarray:
    """Return M as a float (n, n) array, or raise ValueError naming ``name``.

    Rejected: wrong shape, NaN/inf, not symmetric (beyond rtol of its largest entry), or a
    negative eigenvalue (beyond rtol of the largest one): a covariance is symmetric PSD.
    """
    try:
        A = np.array(M, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric ({n}, {n}) matrix, got {M!r}") from None
    if A.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} contains NaN or inf")
    scale = max(float(np.max(np.abs(A))), 1e-300)
    if np.max(np.abs(A - A.T)) > rtol * scale:
        asym = float(np.max(np.abs(A - A.T)))
        raise ValueError(f"{name} must be symmetric (max |{name} - {name}^T| = {asym:.3g})")
    eig = np.linalg.eigvalsh(A)
    if eig[0] < -rtol * max(float(eig[-1]), 1e-300):
        raise ValueError(f"{name} must be positive semi-definite (smallest eigenvalue {eig[0]:.3g})")
    return A


def _diag_from_std(std, n: int, name: str) -> np.ndarray:
    s = np.broadcast_to(np.asarray(std, dtype=float), (n,)) if np.ndim(std) == 0 else np.asarray(std, float)
    if s.shape != (n,):
        raise ValueError(f"{name} must be a number or {n} numbers, got shape {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"{name} must be finite and >= 0, got {s}")
    return np.diag(s**2)


@dataclass(frozen=True, eq=False)
class NoiseSpec:
    """Process and measurement noise covariances: Q (nx, nx) per step and R (2, 2).

    Units: Q in degC^2 (T) and operator units^2 (w); R in degC^2 and (N/m)^2. Validated on
    construction (symmetric PSD, right shape). Build from standard deviations with
    ``from_std``, or the paper's values with ``paper(r_std)``.
    """

    Q: np.ndarray
    R: np.ndarray

    def __post_init__(self):
        shape = np.shape(self.Q)
        if len(shape) != 2 or shape[0] < 1:
            raise ValueError(f"Q must be a square (nx, nx) matrix, got shape {shape}")
        object.__setattr__(self, "Q", check_covariance(self.Q, "Q", shape[0]))
        object.__setattr__(self, "R", check_covariance(self.R, "R", 2))

    @property
    def nx(self) -> int:
        return self.Q.shape[0]

    @classmethod
    def from_std(cls, q_T: float, q_w, r_T: float, r_y: float, n_ops: int = 11) -> NoiseSpec:
        """Diagonal covariances from standard deviations: q_T [degC], q_w (one or n_ops numbers,
        operator units), r_T [degC], r_y [N/m]."""
        q = np.concatenate([[q_T], np.broadcast_to(np.asarray(q_w, float), (n_ops,))])
        return cls(_diag_from_std(q, n_ops + 1, "process noise std"),
                   _diag_from_std([r_T, r_y], 2, "measurement noise std"))

    @classmethod
    def paper(cls, r_std: float = 0.25, n_ops: int = 11) -> NoiseSpec:
        """Q_c = diag(0.1^2, 0.01^2 x n_ops) and R_c = diag(r_std^2, r_std^2) (Section 4).

        r_std = 0.25 is R_c as printed; r_std = 0.5 is the reading that Table 3 fits."""
        return cls.from_std(PAPER_Q_STD[0], PAPER_Q_STD[1], r_std, r_std, n_ops)

    @classmethod
    def paper_printed(cls) -> NoiseSpec:
        """R_c = diag(0.25^2, 0.25^2), as the paper prints it."""
        return cls.paper(R_READINGS["R_std_0.25"])

    @classmethod
    def paper_table3(cls) -> NoiseSpec:
        """R_c = diag(0.5^2, 0.5^2), the reading the paper's measured MSEs fit."""
        return cls.paper(R_READINGS["R_std_0.5"])

    def scaled(self, q: float = 1.0, r: float = 1.0) -> NoiseSpec:
        """Q scaled by q and R by r (both > 0): the filter's tuning, e.g. Table 4's Q_a = 10 Q_c."""
        for name, v in (("q", q), ("r", r)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"scale {name} must be a finite number > 0, got {v!r}")
        return NoiseSpec(self.Q * q, self.R * r)

    @property
    def q_std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.Q))

    @property
    def r_std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.R))


def default_P0(n_ops: int = 11, T_std: float = 10.0, w_std: float = 0.1) -> np.ndarray:
    """The initial covariance used unless one is given: diag(T_std^2, w_std^2 x n_ops).

    The paper only asks for P0 "sufficiently large". 10 degC on T and 0.1 on each operator
    (a sixth of the envelopes' range) let the first measurements pull a wrong guess in.
    """
    return np.diag(np.concatenate([[T_std**2], np.full(n_ops, w_std**2)]))


# --- the filter ----------------------------------------------------------------------------------
class SGPIEKF(ExtendedKalmanFilter):
    """EKF for the 12-state SGPI model on filterpy's ExtendedKalmanFilter.

    SGPIEKF(model, Q, R, x0, P0): Q (nx, nx), R (2, 2) and P0 (nx, nx) are covariances (checked:
    shape, symmetry, PSD, finite); x0 the initial estimate (nx,). Verbs: predict(u),
    update(z), step(z, u_prev) -> x_hat. Attributes: x, P (filterpy's), y_hat (estimated
    stiffness [N/m]), innovation and S (last innovation and its covariance), nis.
    """

    def __init__(self, model: StateSpaceModel, Q, R, x0, P0):
        if not isinstance(model, StateSpaceModel):
            raise ValueError("model must be a sma_lab.model.StateSpaceModel")
        nx = model.nx
        super().__init__(dim_x=nx, dim_z=2, dim_u=1)
        self.model = model
        self.Q = check_covariance(Q, "Q", nx)
        self.R = check_covariance(R, "R", 2)
        self.P = check_covariance(P0, "P0", nx)
        x0 = np.array(x0, dtype=float)
        if x0.shape != (nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {nx} finite numbers, got shape {x0.shape}")
        self.x = x0
        self.B = model.B.reshape(nx, 1)
        self.H = model.H  # constant: z = [T, sum p_i w_i]
        self._H = lambda _x: model.H
        self._Hx = lambda x: model.H @ x
        self.y = np.zeros(2)
        self.nis = float("nan")

    @classmethod
    def from_noise(cls, model: StateSpaceModel, noise: NoiseSpec, x0=None, P0=None) -> SGPIEKF:
        """The filter tuned to a NoiseSpec; x0 defaults to the model's initial state, P0 to
        default_P0()."""
        x0 = model.initial_state() if x0 is None else x0
        P0 = default_P0(model.n_ops) if P0 is None else P0
        return cls(model, noise.Q, noise.R, x0, P0)

    def predict_x(self, u=0.0):
        """Nonlinear prediction x = f(x) + B u, with F = df/dx at the prior x (for P)."""
        self.F = self.model.jacobian(self.x)
        self.x = self.model.step(self.x, u)

    def predict(self, u=0.0):
        """Time update with the input u = I^2 [A^2] held over the last sample."""
        u = float(u)
        if not np.isfinite(u):
            raise ValueError(f"input u must be finite, got {u!r}")
        super().predict(u)

    def update(self, z):
        """Measurement update with z = [T, y] (degC, N/m)."""
        z = np.asarray(z, dtype=float)
        if z.shape != (2,) or not np.all(np.isfinite(z)):
            raise ValueError(f"measurement z must be two finite numbers [T, y], got {z!r}")
        super().update(z, self._H, self._Hx)
        self.nis = float(self.y @ self.SI @ self.y)

    def step(self, z, u_prev) -> np.ndarray:
        """Predict with u_prev (applied over the last sample), update with z; returns x_hat."""
        self.predict(u_prev)
        self.update(z)
        return self.x.copy()

    @property
    def innovation(self) -> np.ndarray:
        """Last innovation z - H x_prior [degC, N/m] (filterpy calls it ``y``)."""
        return self.y

    @property
    def y_hat(self) -> float:
        """Estimated stiffness sum p_i w_i [N/m]."""
        return self.model.output(self.x)


# --- excitation, truth, runner -------------------------------------------------------------------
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
    """The paper-mode plant: the SGPI state-space model driven by u with process noise
    omega ~ N(0, Q) and measurement noise nu ~ N(0, R). seed: int or numpy Generator.
    x0 defaults to model.initial_state() (T0 = 20 degC, virgin operators)."""
    if not isinstance(noise, NoiseSpec):
        raise ValueError("noise must be a NoiseSpec")
    if noise.nx != model.nx:
        raise ValueError(f"noise.Q is for {noise.nx} states, the model has {model.nx}")
    u = np.asarray(u, dtype=float)
    if u.ndim != 1 or u.size < 1 or not np.all(np.isfinite(u)):
        raise ValueError(f"u must be a non-empty 1-D array of finite inputs, got shape {u.shape}")
    rng = np.random.default_rng(seed)
    N, nx = u.size, model.nx
    x = np.empty((N, nx))
    x[0] = model.initial_state() if x0 is None else model._x(x0)
    # draw all noise up front (factorised once): same seed, same numbers
    Lq = covariance_factor(noise.Q)
    Lr = covariance_factor(noise.R)
    omega = rng.standard_normal((N, nx)) @ Lq.T
    nu = rng.standard_normal((N, 2)) @ Lr.T
    for k in range(N - 1):
        x[k + 1] = model.step(x[k], u[k]) + omega[k]
    z = x @ model.H.T + nu
    return Record(t=np.arange(N) * model.thermal.Ts, u=u, x=x, z=z, noise=noise,
                  seed=seed if isinstance(seed, (int, np.integer)) else None)


def covariance_factor(C):
    """A matrix L with L L^T = C for a PSD C (eigen-factor: works when C is singular)."""
    vals, vecs = np.linalg.eigh(C)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))


@dataclass(frozen=True, eq=False)
class EKFRun:
    """Filter output over a record: x_hat (N, nx), P (N, nx, nx) posterior covariances,
    innovations (N, 2), S (N, 2, 2), NEES (N,) and NIS (N,)."""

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


# --- metrics -----------------------------------------------------------------------------------
def mse_table(model: StateSpaceModel, record: Record, run: EKFRun) -> dict:
    """Table 3/4 metrics of one run, time-averaged over all samples:
    T_measured, T_estimated [degC^2], y_measured, y_estimated [(N/m)^2] and w_norm = mean of
    ||w_hat - w||^2 (operator units^2)."""
    y = record.x[:, 1:] @ model.p
    return {
        "T_measured": float(np.mean((record.z[:, 0] - record.T) ** 2)),
        "T_estimated": float(np.mean((run.T_hat - record.T) ** 2)),
        "y_measured": float(np.mean((record.z[:, 1] - y) ** 2)),
        "y_estimated": float(np.mean((run.y_hat - y) ** 2)),
        "w_norm": float(np.mean(np.sum((run.x_hat[:, 1:] - record.w) ** 2, axis=1))),
    }


def scalar_steady_state(a: float, q: float, r: float) -> float:
    """Steady-state posterior variance of the scalar Kalman filter x+ = a x + w (var q), z = x + v
    (var r): the temperature channel alone, ignoring what y says about T. q >= 0, r > 0."""
    from scipy.linalg import solve_discrete_are

    if not (np.isfinite(a) and np.isfinite(q) and np.isfinite(r)) or q < 0 or r <= 0:
        raise ValueError(f"need finite a, q >= 0 and r > 0, got {a!r}, {q!r}, {r!r}")
    prior = float(solve_discrete_are(np.array([[a]]), np.array([[1.0]]), np.array([[q]]),
                                     np.array([[r]]))[0, 0])
    return prior * r / (prior + r)


def chi2_band(dof: int, n_runs: int = 1, prob: float = 0.95) -> tuple[float, float]:
    """Two-sided band for the average over n_runs of a chi-square(dof) statistic: the average
    times n_runs is chi-square(dof n_runs), so the band is chi2.ppf((1 -+ prob)/2, dof n) / n."""
    from scipy.stats import chi2

    if dof < 1 or n_runs < 1 or not 0 < prob < 1:
        raise ValueError(f"need dof >= 1, n_runs >= 1 and 0 < prob < 1, got {dof}, {n_runs}, {prob}")
    a = (1 - prob) / 2
    return float(chi2.ppf(a, dof * n_runs) / n_runs), float(chi2.ppf(1 - a, dof * n_runs) / n_runs)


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
