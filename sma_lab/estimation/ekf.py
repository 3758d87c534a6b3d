"""The extended Kalman filter of the paper (Section 3.2): noise specs and the filter.

    x(k+1) = f(x(k)) + B u(k) + omega(k),  omega ~ N(0, Q)      (process, 12 states)
    z(k)   = H x(k) + nu(k),               nu ~ N(0, R)         (T [degC] and y [N/m])

The filter is filterpy's ``ExtendedKalmanFilter`` with the one change the SGPI model needs:
filterpy predicts linearly (x = F x + B u), so ``predict_x`` is overridden to propagate the
nonlinear f(x) + B u and to set F to the model's Jacobian at the prior state; the covariance
step P = F P F^T + Q and the (Joseph-form) update are filterpy's own. H is constant.

Verbs, filterpy's order: ``predict(u)``, ``update(z)``, and ``step(z, u)`` for both.
Runners over a whole record are in sma_lab.estimation.filtering, consistency measures in
sma_lab.estimation.consistency.

The paper's studies built on this filter (Tables 3-4, Figures 10-11, the NEES/NIS check and the
`sma-lab reproduce` section "ekf") are in sma_lab.studies.estimation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from .._checks import check_number
from ..models.statespace import StateSpaceModel

# Q_c = diag(0.1^2, 0.01^2 x 11) (Section 4): std 0.1 degC per step on T, 0.01 on each w_i.
PAPER_Q_STD = (0.1, 0.01)
# R_c: the paper prints diag(0.25^2, 0.25^2), but its Table 3 "measured" MSEs (0.2499, 0.2409)
# are the variance of noise with std 0.5. Both readings are kept (docs/paper_notes.md section 5); the keys
# are the ones of results.json.
R_READINGS = {"R_std_0.25": 0.25, "R_std_0.5": 0.5}


# --- covariances -------------------------------------------------------------------------------
# A measurement covariance must be positive definite: every real sensor has noise, and the filter
# inverts S = H P H^T + R, which a singular R lets become singular once P has converged (a
# LinAlgError many samples later). "Definite" here: smallest eigenvalue above this fraction of
# the largest (a sensor 10^6 times more precise than the other in std is still accepted).
R_MIN_EIG_RATIO = 1e-12


def check_covariance(M, name: str, n: int, rtol: float = 1e-9, definite: bool = False) -> np.ndarray:
    """Return M as a float (n, n) array, or raise ValueError naming ``name``.

    Rejected: wrong shape, NaN/inf, not symmetric (beyond rtol of its largest entry), or a
    negative eigenvalue (beyond rtol of the largest one): a covariance is symmetric PSD. With
    definite=True also a singular one (smallest eigenvalue <= R_MIN_EIG_RATIO x the largest).

    Parameters
    ----------
    M : array_like
        The matrix.
    name : str
        Its name for the messages.
    n : int
        The required size.
    rtol : float
        Relative tolerance of the symmetry and PSD checks.
    definite : bool
        Require positive definiteness (measurement noise).

    Returns
    -------
    numpy.ndarray
        M as a float (n, n) array.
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
    if definite and not (eig[-1] > 0 and eig[0] > R_MIN_EIG_RATIO * eig[-1]):
        raise ValueError(f"{name} must be positive definite (every sensor has noise; the filter inverts "
                         f"H P H^T + {name}), got eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g}")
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
    """Process and measurement noise covariances (validated: symmetric PSD, right shape).

    Parameters
    ----------
    Q : array_like
        Process noise per step (nx, nx) [degC^2 for T, operator units^2 for w].
    R : array_like
        Measurement noise (2, 2) [degC^2, (N/m)^2], positive definite (every sensor has noise;
        a noise-free plant is PaperPlant(noise=None)). Q may be singular, e.g. 0.

    Notes
    -----
    Build from standard deviations with ``from_std``, or the paper's values with ``paper(r_std)``.
    """

    Q: np.ndarray
    R: np.ndarray

    def __post_init__(self):
        shape = np.shape(self.Q)
        if len(shape) != 2 or shape[0] < 1:
            raise ValueError(f"Q must be a square (nx, nx) matrix, got shape {shape}")
        object.__setattr__(self, "Q", check_covariance(self.Q, "Q", shape[0]))
        object.__setattr__(self, "R", check_covariance(self.R, "R", 2, definite=True))

    @property
    def nx(self) -> int:
        return self.Q.shape[0]

    @classmethod
    def from_std(cls, q_T: float, q_w, r_T: float, r_y: float, n_ops: int = 11) -> NoiseSpec:
        """Diagonal covariances from standard deviations: q_T [degC], q_w (one or n_ops numbers,
        operator units), r_T [degC], r_y [N/m]."""
        q_T, r_T, r_y = (check_number(n, v, nonneg=True) for n, v in (
            ("process noise std q_T", q_T), ("measurement noise std r_T", r_T),
            ("measurement noise std r_y", r_y)))
        if np.ndim(q_w) == 0:
            q_w = check_number("process noise std q_w", q_w, nonneg=True)
        q = np.concatenate([[q_T], np.broadcast_to(np.asarray(q_w, float), (n_ops,))])
        r = _diag_from_std([r_T, r_y], 2, "measurement noise std")
        if np.any(np.diag(r) <= 0):
            raise ValueError(f"measurement noise std must be > 0 (every sensor has noise), got r_T={r_T!r}, "
                             f"r_y={r_y!r}")
        return cls(_diag_from_std(q, n_ops + 1, "process noise std"), r)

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
        """Q scaled by q and R by r: the filter's tuning, e.g. Table 4's Q_a = 10 Q_c.

        Parameters
        ----------
        q, r : float
            Factors on Q and R (> 0).

        Returns
        -------
        NoiseSpec
            The scaled covariances.
        """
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


# --- disturbance states (offset-free estimation, sma_lab.models.augmented) --------------------------
def augment_noise(noise: NoiseSpec, model, q_tc: float = 0.0, q_d: float = 0.2,
                  q_dT: float | None = None) -> NoiseSpec:
    """The noise of an augmented model: the SGPI part's Q, then the lag and disturbance states.

    Parameters
    ----------
    noise : NoiseSpec
        The 12-state (n_ops + 1) noise: Q of T and the operators, R of the two sensors.
    model : sma_lab.models.augmented.AugmentedModel
        The augmented model (its i_tc and i_d say which states are present).
    q_tc : float
        Process noise std of the thermocouple state per step [degC] (its model is exact up to
        the lag's time constant: small).
    q_d : float
        Process noise std per step of the output disturbance d_y [N/m] (of d_T [degC] when the
        model has only that one): how fast the filter lets the disturbance move (larger: a
        faster but noisier offset).
    q_dT : float, optional
        Process noise std per step of d_T [degC] when the model has both disturbances (default
        q_d / 4: a degree of temperature moves the stiffness by several N/m on the loop's slope).

    Returns
    -------
    NoiseSpec
        Q (nx, nx) block-diagonal, R unchanged.
    """
    n = model.n_base
    if noise.nx != n:
        raise ValueError(f"noise must be for the {n} SGPI states, got {noise.nx}")
    q_tc = check_number("q_tc", q_tc, nonneg=True)
    q_d = check_number("q_d", q_d, nonneg=True)
    Q = np.zeros((model.nx, model.nx))
    Q[:n, :n] = noise.Q
    if model.i_tc is not None:
        Q[model.i_tc, model.i_tc] = q_tc ** 2
    if model.i_dy is not None:
        Q[model.i_dy, model.i_dy] = q_d ** 2
        if model.i_dT is not None:
            q_dT = 0.25 * q_d if q_dT is None else check_number("q_dT", q_dT, nonneg=True)
            Q[model.i_dT, model.i_dT] = q_dT ** 2
    elif model.i_dT is not None:
        Q[model.i_dT, model.i_dT] = q_d ** 2
    return NoiseSpec(Q, noise.R)


def augmented_P0(model, T_std: float = 10.0, w_std: float = 0.1, d_std: float | None = None) -> np.ndarray:
    """The initial covariance of an augmented model: default_P0 for the SGPI part, the sensor's
    state like T, the disturbances d_std (default: 2 N/m for d_y, 0.5 degC per sample for d_T).

    Parameters
    ----------
    model : sma_lab.models.augmented.AugmentedModel
        The model.
    T_std, w_std : float
        As default_P0 [degC], [operator units].
    d_std : float, optional
        Std of the initial disturbance [N/m or degC per sample].

    Returns
    -------
    numpy.ndarray
        P0 (nx, nx).
    """
    P0 = np.zeros((model.nx, model.nx))
    n = model.n_base
    P0[:n, :n] = default_P0(model.n_ops, T_std, w_std)
    if model.i_tc is not None:
        P0[model.i_tc, model.i_tc] = T_std ** 2
    if model.i_dy is not None:
        P0[model.i_dy, model.i_dy] = (2.0 if d_std is None else d_std) ** 2
    if model.i_dT is not None:
        P0[model.i_dT, model.i_dT] = (0.5 if d_std is None else d_std) ** 2
    return P0


# --- the filter ----------------------------------------------------------------------------------
class SGPIEKF(ExtendedKalmanFilter):
    """EKF for the 12-state SGPI model on filterpy's ExtendedKalmanFilter.

    Parameters
    ----------
    model : StateSpaceModel
        The filter's model.
    Q, R, P0 : array_like
        Process (nx, nx), measurement (2, 2) and initial (nx, nx) covariances (checked: shape,
        symmetry, PSD, finite).
    x0 : array_like
        Initial estimate (nx,).

    Notes
    -----
    Verbs, filterpy's: predict(u), update(z), and step(z, u) for both. Attributes: x, P
    (filterpy's), y_hat (estimated stiffness [N/m]), innovation and S (last innovation and its
    covariance), nis.
    """

    def __init__(self, model: StateSpaceModel, Q, R, x0, P0):
        if not isinstance(model, StateSpaceModel):
            raise ValueError("model must be a sma_lab.models.statespace.StateSpaceModel")
        nx = model.nx
        super().__init__(dim_x=nx, dim_z=2, dim_u=1)
        self.model = model
        self.Q = check_covariance(Q, "Q", nx)
        self.R = check_covariance(R, "R", 2, definite=True)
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

    def predict_x(self, u=0.0) -> None:
        """Nonlinear prediction x = f(x) + B u, with F = df/dx at the prior x (for P); the hook
        filterpy's predict calls.

        Parameters
        ----------
        u : float
            Input u = I^2 [A^2] held over the last sample.
        """
        self.x, self.F = self.model.step_and_jacobian(self.x, u)

    def predict(self, u=0.0) -> None:
        """Time update (x and P) with the input held over the last sample.

        Parameters
        ----------
        u : float
            Input u = I^2 [A^2].
        """
        u = float(u)
        if not np.isfinite(u):
            raise ValueError(f"input u must be finite, got {u!r}")
        super().predict(u)

    def update(self, z) -> None:
        """Measurement update (Joseph form, filterpy's).

        Parameters
        ----------
        z : array_like
            Measurement [T degC, y N/m].
        """
        z = np.asarray(z, dtype=float)
        if z.shape != (2,) or not np.all(np.isfinite(z)):
            raise ValueError(f"measurement z must be two finite numbers [T, y], got {z!r}")
        super().update(z, self._H, self._Hx)
        self.nis = float(self.y @ self.SI @ self.y)

    def step(self, z, u) -> np.ndarray:
        """Predict with u (held over the last sample), then update with z.

        Parameters
        ----------
        z : array_like
            Measurement [T degC, y N/m].
        u : float
            Input u = I^2 [A^2] held since the last measurement.

        Returns
        -------
        numpy.ndarray
            The posterior estimate x_hat (nx,).
        """
        self.predict(u)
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
