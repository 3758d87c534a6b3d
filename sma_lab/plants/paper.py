"""The paper's SGPI state-space model as a plant ("paper mode"), and the one 12-state simulator.

    x(k+1) = f(x(k)) + B u(k) + omega(k),   omega ~ N(0, Q)      (paper eqs. 20-23)
    z(k)   = H x(k) + nu(k),                nu ~ N(0, R)

``PaperPlant`` is the only code in the package that steps this model with noise: the EKF studies
(sma_lab.estimation.simulate_truth), the observability trajectories (noise-free), the closed loop
in paper mode and the benchmarks all run it. Two ways to drive it, same equations:

- step by step, as a Plant (reset / step(u) / true_state): the noise is drawn as it is needed,
  nu for the first reading, then per step omega and nu;
- ``simulate(u)``: a whole open-loop input sequence at once, the noise for the N samples drawn up
  front (omega (N, nx), then nu (N, 2)), then the same steps.

Both draw from numpy's default_rng(seed); same seed, same numbers. With noise=None the plant is
noise-free (the model's own trajectory).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import check_number
from ..models.statespace import StateSpaceModel
from ..params import PAPER, Preset
from .base import PlantLimits, Reading, SensorSpec, Simulated, TrueState, check_input


def covariance_factor(C) -> np.ndarray:
    """A matrix L with L L^T = C for a PSD C (eigen-factor: works when C is singular).

    Parameters
    ----------
    C : array_like
        A symmetric positive semi-definite matrix (n, n).

    Returns
    -------
    numpy.ndarray
        L, shape (n, n).
    """
    vals, vecs = np.linalg.eigh(C)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))


def _numbers(name: str, v) -> np.ndarray:
    """v as a float array; strings, None and other non-numbers are a ValueError naming v."""
    a = np.asarray(v)
    if a.dtype.kind not in "iuf":  # not bool, str, object
        raise ValueError(f"{name} must be numbers, got {v!r:.80}")
    return a.astype(float)


def _finite_vector(name: str, v, n: int) -> np.ndarray:
    """v as n finite floats, or ValueError naming it."""
    a = _numbers(name, v)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a!r}")
    return a.copy()


def batch_step(model: StateSpaceModel, x, u):
    """x(k+1) = f(x) + B u without noise, for one state or a batch: the step PaperPlant takes.

    The thermal row and the SGPI step of sma_lab.models (the functions StateSpaceModel.f uses), so
    the plant and the batch simulator (sma_lab.plants.batch) share one implementation.

    Parameters
    ----------
    model : StateSpaceModel
        The model.
    x : array_like
        State (nx,) or a batch of states (P, nx) [degC, operator units].
    u : float or array_like
        Input u = I^2 [A^2] (a float, or one per state of the batch).

    Returns
    -------
    numpy.ndarray
        The next state(s), shaped like x.
    """
    x = np.asarray(x, dtype=float)
    if x.shape[-1] != model.nx or x.ndim > 2:
        raise ValueError(f"state x must have shape ({model.nx},) or (P, {model.nx}), got {x.shape}")
    th = model.thermal
    T = x[..., 0]
    out = np.empty_like(x)
    # the drift, then the input, in the order of StateSpaceModel.step (f(x) + B u): bit-identical
    out[..., 0] = th.step(T, 0.0) + th.b_c * np.asarray(u, dtype=float)
    out[..., 1:] = model.sgpi.step(T[:, None] if x.ndim == 2 else T, x[..., 1:])
    return out


@dataclass(frozen=True, eq=False)
class Trajectory:
    """An open-loop run of the model: t [s] (N,), u [A^2] (N,) (u[k] held from t_k to t_{k+1}),
    true states x (N, nx) and measurements z (N, 2) = [T_meas degC, y_meas N/m] (NaN-free even
    without noise: then z = H x)."""

    t: np.ndarray
    u: np.ndarray
    x: np.ndarray
    z: np.ndarray


class PaperPlant(Simulated):
    """The paper's SGPI state-space model with noisy sensors, a Plant (sma_lab.plants.base).

    Parameters
    ----------
    model : StateSpaceModel or Preset
        The model (default: the PAPER preset's).
    noise : sma_lab.estimation.NoiseSpec or None
        Process noise Q (nx, nx) and measurement noise R (2, 2); None: noise-free. Default: the
        paper's Q_c and R_c as printed (NoiseSpec.paper()).
    seed : int or numpy.random.Generator
        The noise's seed (an int restarts the same noise at every reset).
    I_max : float
        The supply's current limit [A] (the paper's 1 A: u = I^2 in [0, 1] A^2).
    x0 : array_like, optional
        Initial state (nx,) (default model.initial_state(): T0 = 20 degC, virgin operators).

    Notes
    -----
    Readings have no length (length_m is NaN); true_state().x is the model state.
    """

    def __init__(self, model: StateSpaceModel | Preset = PAPER, noise="paper", seed=0, I_max: float = 1.0,
                 x0=None):
        from ..estimation.ekf import NoiseSpec

        self.model = model if isinstance(model, StateSpaceModel) else StateSpaceModel(model)
        if isinstance(noise, str) and noise == "paper":
            noise = NoiseSpec.paper(n_ops=self.model.n_ops)
        if noise is not None and (not isinstance(noise, NoiseSpec) or noise.nx != self.model.nx):
            raise ValueError(f"noise must be a NoiseSpec for {self.model.nx} states, or None")
        if not isinstance(seed, np.random.Generator):
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be an integer >= 0 or a numpy Generator, got {seed!r}")
            seed = int(seed)
        self.noise, self.seed = noise, seed
        self.Ts = self.model.thermal.Ts
        self.limits = PlantLimits(u_max=check_number("I_max", I_max, positive=True) ** 2)
        r_std = (0.0, 0.0) if noise is None else tuple(float(v) for v in noise.r_std)
        self.sensors = SensorSpec(T_std=r_std[0], y_std=r_std[1], T_lag_s=0.0)
        self.x0 = self.model.initial_state() if x0 is None else _finite_vector("x0", x0, self.model.nx)
        if noise is not None:
            self._Lq = covariance_factor(noise.Q)
            self._Lr = covariance_factor(noise.R)
        self.reset()

    # --- noise: drawn per call, or handed out from arrays drawn up front --------------------------
    def _omega(self) -> np.ndarray | float:
        if self.noise is None:
            return 0.0
        if self._pre is not None:
            return self._pre[0][self._k]
        return self._Lq @ self._rng.standard_normal(self.model.nx)

    def _nu(self) -> np.ndarray:
        if self.noise is None:
            return np.zeros(2)
        if self._pre is not None:
            return self._pre[1][self._k]
        return self._Lr @ self._rng.standard_normal(2)

    # --- the Plant verbs -----------------------------------------------------------------------
    def reset(self) -> Reading:
        """Back to x0 at t = 0 with the noise restarted from the seed; the first reading.

        Returns
        -------
        Reading
            The measurement of the initial state.
        """
        self._restart()
        return self._measure()

    def _restart(self) -> None:
        """t = 0, x = x0, the noise stream from the seed (no draw yet)."""
        rng = self.seed
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._k = 0
        self._pre = None
        self.x = self.x0.copy()
        self._I = 0.0

    def step(self, u: float) -> Reading:
        """Hold u = I^2 [A^2] (clipped to [0, I_max^2]) for one period; the readings at its end.

        Parameters
        ----------
        u : float
            The input u = I^2 [A^2].

        Returns
        -------
        Reading
            The noisy measurement of the new state.
        """
        I = math.sqrt(self.limits.clip(check_input(u)))
        self._advance(I * I)
        self._I = I
        return self._measure()

    def _advance(self, u: float) -> None:
        self.x = batch_step(self.model, self.x, u) + self._omega()
        self._k += 1

    def _measure(self) -> Reading:
        self._z = self.model.H @ self.x + self._nu()
        return Reading(t=self._k * self.Ts, current_A=self._I, T_meas=float(self._z[0]),
                       length_m=math.nan, y_meas=float(self._z[1]))

    def true_state(self) -> TrueState:
        """The hidden state (plots and metrics only): T [degC], y [N/m] and the model state x.

        Returns
        -------
        TrueState
            The truth at the current time.
        """
        return TrueState(t=self._k * self.Ts, T=float(self.x[0]), y=self.model.output(self.x),
                         x=self.x.copy())

    # --- a whole input sequence at once --------------------------------------------------------
    def simulate(self, u) -> Trajectory:
        """Run the inputs u[0..N-1] [A^2] open loop from x0 (the plant is reset first).

        The noise of all N samples is drawn up front (omega (N, nx), then nu (N, 2)); the inputs
        are applied as given, not clipped (the model, not a supply, is being explored).

        Parameters
        ----------
        u : array_like
            Inputs (N,), u[k] held from t_k to t_{k+1} (u[N-1] is not used).

        Returns
        -------
        Trajectory
            t (N,), u (N,), states x (N, nx), measurements z (N, 2).
        """
        u = _numbers("u", u)
        if u.ndim != 1 or u.size < 1 or not np.all(np.isfinite(u)):
            raise ValueError(f"u must be a non-empty 1-D array of finite inputs, got shape {u.shape}")
        self._restart()
        N, nx = u.size, self.model.nx
        if self.noise is not None:
            omega = self._rng.standard_normal((N, nx)) @ self._Lq.T
            nu = self._rng.standard_normal((N, 2)) @ self._Lr.T
            # omega[k] drives the step from k to k+1, nu[k] the reading at k
            self._pre = (omega, nu)
        x = np.empty((N, nx))
        x[0] = self.x
        for k in range(N - 1):
            self._advance(u[k])
            x[k + 1] = self.x
        z = x @ self.model.H.T
        if self.noise is not None:
            z = z + self._pre[1]
        self._pre = None
        return Trajectory(t=np.arange(N) * self.Ts, u=u, x=x, z=z)
