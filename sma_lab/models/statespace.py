"""The 12-state model of the actuator (paper eqs. 20-23): x = [T, w_1..w_n].

    x(k+1) = f(x(k)) + B u(k) + omega(k),   B = [b_c, 0, ..., 0]^T
    z(k)   = H x(k) + nu(k),                H = [[1, 0..0], [0, p_1..p_n]]

f's first row is the thermal model, the others one SGPI step driven by T(k). The numpy model
(with an analytic Jacobian) and the CasADi model are built from the same functions of
sma_lab.models.hysteresis, so the two cannot drift apart; a test checks both against finite
differences.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .._signals import deferred_signals
from ..params import PAPER, Preset
from . import hysteresis as hy


class StateSpaceModel:
    """The SGPI state-space model of a Preset (paper eqs. 20-23).

    Parameters
    ----------
    preset : Preset
        Thermal and hysteresis parameters, operator count, eps and T0 (default PAPER).

    Notes
    -----
    Verbs: f(x), step(x, u), h(x), jacobian(x) (= df/dx), step_and_jacobian(x, u),
    initial_state(T0), and casadi() for
    the same model as CasADi functions. Units: T [degC], u = I^2 [A^2], y [N/m].
    """

    def __init__(self, preset: Preset = PAPER):
        if not isinstance(preset, Preset):
            raise ValueError("StateSpaceModel needs a sma_lab.params.Preset")
        self.preset = preset
        self.thermal = preset.thermal
        self.n_ops = preset.n_ops
        self.eps = preset.eps
        self.nx = preset.n_ops + 1
        self.theta = preset.hysteresis.to_array()
        self.sgpi = hy.SGPI(preset.hysteresis, preset.n_ops, preset.eps)
        self.r = self.sgpi.r
        self.p = self.sgpi.p
        self.B = np.zeros(self.nx)
        self.B[0] = self.thermal.b_c
        self.H = np.zeros((2, self.nx))
        self.H[0, 0] = 1.0
        self.H[1, 1:] = self.p

    def _x(self, x):
        x = np.asarray(x, dtype=float)
        if x.shape != (self.nx,):
            raise ValueError(f"state x must have shape ({self.nx},), got {x.shape}")
        return x

    def f(self, x):
        """The drift f(x) (no input).

        Parameters
        ----------
        x : array_like
            State [T degC, w_1..w_n] (nx,).

        Returns
        -------
        numpy.ndarray
            f(x) (nx,).
        """
        x = self._x(x)
        out = np.empty(self.nx)
        out[0] = self.thermal.step(x[0], 0.0)  # the input enters through B
        out[1:] = self.sgpi.step(x[0], x[1:])
        return out

    def step(self, x, u):
        """One sample, x(k+1) = f(x) + B u, without noise.

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            Input u = I^2 [A^2] held over the sample.

        Returns
        -------
        numpy.ndarray
            The next state (nx,).
        """
        return self.f(x) + self.B * float(u)

    def h(self, x):
        """The measurement z = H x.

        Parameters
        ----------
        x : array_like
            State (nx,).

        Returns
        -------
        numpy.ndarray
            z = [T degC, y N/m].
        """
        return self.H @ self._x(x)

    def output(self, x):
        """The stiffness y = sum p_i w_i.

        Parameters
        ----------
        x : array_like
            State (nx,).

        Returns
        -------
        float
            y [N/m].
        """
        return float(self.p @ self._x(x)[1:])

    def jacobian(self, x, u=0.0):
        """F = df/dx: lower block-triangular, F[0,0] = a_c, F[i,0] = dw_i+/dT, F[i,i] = lambda_i.

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            Input [A^2] (unused: the step is affine in u; here so that every model's Jacobian
            takes the same arguments, see sma_lab.models.augmented).

        Returns
        -------
        numpy.ndarray
            F (nx, nx).
        """
        # the operators' kernel gives the next state with the derivatives at no extra cost
        return self.step_and_jacobian(x, u)[1]

    def step_and_jacobian(self, x, u):
        """step(x, u) and jacobian(x, u) from one evaluation of the operators (the EKF's
        prediction needs both every sample).

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            Input u = I^2 [A^2] held over the sample.

        Returns
        -------
        tuple of numpy.ndarray
            (x(k+1) (nx,), F = df/dx (nx, nx)).
        """
        x = self._x(x)
        w_next, dT, lam = self.sgpi.step_and_derivatives(x[0], x[1:])
        x_next = np.empty(self.nx)
        x_next[0] = self.thermal.step(x[0], 0.0)
        x_next[1:] = w_next
        F = np.zeros((self.nx, self.nx))
        F[0, 0] = self.thermal.a_c
        F[1:, 0] = dT
        F[1:, 1:] = np.diag(lam)
        return x_next + self.B * float(u), F

    def initial_state(self, T0: float | None = None):
        """x0 = [T0, w(T0)] with the virgin operator state at T0.

        Parameters
        ----------
        T0 : float, optional
            Temperature [degC] (default the preset's T0).

        Returns
        -------
        numpy.ndarray
            x0 (nx,).
        """
        T0 = self.preset.T0 if T0 is None else float(T0)
        return np.concatenate([[T0], self.sgpi.initial_state(T0)])

    def casadi(self):
        """The same model in CasADi, built from the same equations (sma_lab.models.hysteresis).

        Returns
        -------
        types.SimpleNamespace
            CasADi Functions f(x), F(x, u) (= step), h(x), jac_f(x), and nx.
        """
        return _casadi_model(self)


def _casadi_model(m: StateSpaceModel):
    with deferred_signals():  # CasADi swallows a Ctrl-C met while it converts numpy (_signals)
        return _build_casadi_model(m)


def _build_casadi_model(m: StateSpaceModel):
    import casadi as ca

    ops = SimpleNamespace(tanh=ca.tanh, sqrt=ca.sqrt, exp=ca.exp, max=ca.fmax, min=ca.fmin)
    x = ca.SX.sym("x", m.nx)
    u = ca.SX.sym("u")
    T, w = x[0], x[1:]
    gf, gl = hy.envelopes(list(m.theta), T, ops)
    r = ca.DM(m.r)
    w_next = hy.play_step(gf, gl, r, w, m.eps, ops)
    f = ca.vertcat(m.thermal.step(T, 0.0), w_next)
    x_next = f + ca.DM(m.B) * u
    z = ca.mtimes(ca.DM(m.H), x)
    return SimpleNamespace(
        f=ca.Function("f", [x], [f], ["x"], ["f"]),
        F=ca.Function("F", [x, u], [x_next], ["x", "u"], ["x_next"]),
        h=ca.Function("h", [x], [z], ["x"], ["z"]),
        jac_f=ca.Function("jac_f", [x], [ca.jacobian(f, x)], ["x"], ["F"]),
        nx=m.nx,
    )
