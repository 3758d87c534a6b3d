"""The offset-free model of the EKF-MPC: the SGPI state-space model augmented with the sensor's lag
and an integrating disturbance (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009).

State, in this order (the optional parts present only when asked for):

    x = [T, w_1..w_n, (T_tc), (d_T), (d_y)]

- T [degC] the spring's temperature, w the SGPI operators (as in sma_lab.models.statespace);
- T_tc [degC] the thermocouple's junction, a first-order lag of time constant tau_tc
  (SensorSpec.T_lag_s): T_tc(k+1) = alpha T_tc(k) + (1 - alpha) (T(k) + T(k+1)) / 2,
  alpha = exp(-Ts / tau_tc), the junction driven by the interval's mean temperature;
- the disturbances, random walks d(k+1) = d(k): on the thermal equation ('input', d_T [degC per
  sample], T(k+1) = a_c T + b_c u + c_c + d_T), on the output ('output', d_y [N/m], y = sum p_i w_i
  + d_y), or both ('both').

Measurement z = [T_tc (or T without a lag state), y]: linear in x, so H is a constant matrix.

Which temperature drives the operators (``drive``): 'current' is the paper's eq. 20,
w(k+1) = play(T(k), w(k)), one sample of delay between temperature and stiffness; 'next' is
w(k+1) = play(T(k+1), w(k)), the convention of the hysteresis contract (y[k] is the output after
applying T[k]) and of the identification, which fits the SGPI to y[k] against T[k] (a physical
spring's stiffness follows its temperature without a sample of delay; sma_lab.pipeline.identify_rig
fits it against the spring's temperature reconstructed from the current by the thermal fit). A
third, 'sensor', drives them by the thermocouple's junction temperature T_tc(k+1), for an SGPI
fitted against the thermocouple's readings: its envelopes are then those of the lagged
temperature, which lags by an amount that depends on the heating rate, so such a model is right
at the identification's heating rate only (notebook 06). The paper-mode plant is the 'current'
model, so paper mode keeps 'current'; a rig takes 'next' (notebook 06 compares them).

Why both by default: the filter measures two outputs, T and y, and offset-free estimation needs
as many integrating disturbances as measured outputs (Pannocchia & Rawlings 2003: with fewer, a
model error leaves a persistent innovation in one channel, the estimate is biased and so is the
loop). The thermal model's error (a heating gain or a loss a few percent off) shows in the
temperature channel and d_T absorbs it, through the same thermal equation the prediction uses;
the hysteresis model's error (an SGPI fit 0.5-1 N/m off along a partial loop) shows in y and d_y
absorbs it, observable from y in every operating point, also on the flat ends of the loop where
dy/dT is near zero and a d_T alone would not see it. 'output' or 'input' alone are offered for
the comparison of notebook 06 (each leaves a steady error under the other kind of mismatch).

One definition (``_step_expr``, written against an "ops" namespace) gives the numpy step, the
CasADi step and, by CasADi's automatic differentiation of that same expression, the Jacobian.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .._casadi_eval import NumericFunction
from .._checks import check_choice, check_number
from .._signals import deferred_signals
from ..params import PAPER, Preset
from . import hysteresis as hy
from .statespace import StateSpaceModel

DISTURBANCES = ("both", "output", "input", "none")
DRIVES = ("current", "next", "sensor")


def _np_cat(*parts):
    return np.concatenate([np.atleast_1d(np.asarray(p, dtype=float)) for p in parts])


NP_AUG_OPS = SimpleNamespace(**vars(hy.NP_OPS), cat=_np_cat, arr=np.asarray)


class AugmentedModel(StateSpaceModel):
    """The SGPI state-space model with an optional sensor-lag state and disturbance state.

    Parameters
    ----------
    preset : Preset
        Thermal and hysteresis parameters (default PAPER).
    disturbance : str
        'both' (d_T and d_y), 'output' (d_y [N/m] added to y), 'input' (d_T [degC per sample]
        added to the thermal equation) or 'none'.
    tc_lag_s : float
        Thermocouple time constant [s] (>= 0; 0: no lag state, the measurement is T itself).
    drive : str
        'current' (operators driven by T(k), the paper's eq. 20), 'next' (by T(k+1), the
        contract's convention, a rig's identified SGPI) or 'sensor' (by the thermocouple's
        T_tc(k+1), for an SGPI fitted against thermocouple readings; module docstring).

    Notes
    -----
    Verbs as StateSpaceModel: step(x, u), f(x, u), h(x), output(x), jacobian(x, u),
    initial_state(T0), casadi(). Attributes i_tc, i_dT, i_dy: the indices of the lag and the
    disturbance states (None when absent), i_d the output disturbance's (else the input's);
    n_base = n_ops + 1.
    """

    def __init__(self, preset: Preset = PAPER, disturbance: str = "both", tc_lag_s: float = 0.0,
                 drive: str = "current"):
        super().__init__(preset)
        self.disturbance = check_choice("disturbance", disturbance, DISTURBANCES)
        self.drive = check_choice("drive", drive, DRIVES)
        self.tc_lag_s = check_number("tc_lag_s", tc_lag_s, nonneg=True)
        self.n_base = self.n_ops + 1
        nx = self.n_base
        self.i_tc = nx if self.tc_lag_s > 0 else None
        nx += self.i_tc is not None
        self.i_dT = nx if self.disturbance in ("input", "both") else None
        nx += self.i_dT is not None
        self.i_dy = nx if self.disturbance in ("output", "both") else None
        nx += self.i_dy is not None
        self.i_d = self.i_dy if self.i_dy is not None else self.i_dT  # the one shown first
        self.nx = nx
        self.alpha = math.exp(-self.thermal.Ts / self.tc_lag_s) if self.tc_lag_s > 0 else 0.0
        self.B = np.zeros(nx)  # the input's direct effect on T(k+1) (the step is not affine in u
        self.B[0] = self.thermal.b_c  # with drive='next'; B is kept for the filter's bookkeeping)
        self.H = np.zeros((2, nx))
        self.H[0, self.i_tc if self.i_tc is not None else 0] = 1.0
        self.H[1, 1:self.n_base] = self.p
        if self.i_dy is not None:
            self.H[1, self.i_dy] = 1.0
        self._cas = self._jac = None

    # --- the one definition -----------------------------------------------------------------------
    def _step_expr(self, x, u, ops):
        """x(k+1) for state x and input u, with numpy or CasADi ops (the module docstring's model)."""
        th = self.thermal
        n = self.n_base
        T, w = x[0], x[1:n]
        d_T = x[self.i_dT] if self.i_dT is not None else 0.0
        T_next = th.step(T, u) + d_T
        T_tc_next = (self.alpha * x[self.i_tc] + (1.0 - self.alpha) * 0.5 * (T + T_next)
                     if self.i_tc is not None else T_next)
        T_op = {"current": T, "next": T_next, "sensor": T_tc_next}[self.drive]
        gf, gl = hy.envelopes(list(self.theta), T_op, ops)
        parts = [T_next, hy.play_step(gf, gl, ops.arr(self.r), w, self.eps, ops)]
        if self.i_tc is not None:
            parts.append(T_tc_next)
        for i in (self.i_dT, self.i_dy):
            if i is not None:
                parts.append(x[i])
        return ops.cat(*parts)

    def _steady_output_expr(self, x, u, ops, m=None):
        """The stiffness after the transient of holding u from x: the temperature settles at
        T_ss = (b_c u + c_c + d_T) / (1 - a_c) (so does the sensor's), and the play operators,
        which remember only the extremes of a monotone approach, take one step there.

        With m (samples, >= 0): the stiffness m samples into that transient instead. The
        first-order thermal equation gives the temperature in closed form,
        T(m) = T_ss + a_c^m (T - T_ss), a monotone approach, so one play step at T(m) from the
        operators' state now is the operators' state then (the transient's tail of the MPC's
        cost, MPCSettings.tail_tau). With drive='sensor' the spring's temperature stands in for
        the junction's, which follows it within the sensor's lag."""
        th = self.thermal
        d_T = x[self.i_dT] if self.i_dT is not None else 0.0
        T_ss = (th.b_c * u + th.c_c + d_T) / (1.0 - th.a_c)
        if m is not None:
            T_ss = T_ss + th.a_c ** m * (x[0] - T_ss)
        gf, gl = hy.envelopes(list(self.theta), T_ss, ops)
        w_ss = hy.play_step(gf, gl, ops.arr(self.r), x[1:self.n_base], self.eps, ops)
        y = 0.0
        for i in range(self.n_ops):
            y = y + float(self.p[i]) * w_ss[i]
        return y + (x[self.i_dy] if self.i_dy is not None else 0.0)

    def steady_output(self, x, u) -> float:
        """The stiffness the held input u leads to from state x, after the thermal transient.

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            The held input [A^2].

        Returns
        -------
        float
            y_ss [N/m].
        """
        return float(self._steady_output_expr(self._x(x), float(u), NP_AUG_OPS))

    # --- numpy verbs ----------------------------------------------------------------------------
    def f(self, x, u=0.0):
        """The step x(k+1) = f(x, u) (the input enters nonlinearly with drive='next' or 'sensor').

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
        return self._step_expr(self._x(x), float(u), NP_AUG_OPS)

    def step(self, x, u):
        """One sample without noise.

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            Input u = I^2 [A^2].

        Returns
        -------
        numpy.ndarray
            The next state (nx,).
        """
        return self.f(x, u)

    def output(self, x):
        """The stiffness the model predicts, y = sum p_i w_i (+ d_y) [N/m].

        Parameters
        ----------
        x : array_like
            State (nx,).

        Returns
        -------
        float
            y [N/m].
        """
        return float(self.H[1] @ self._x(x))

    def jacobian(self, x, u=0.0):
        """F = d x(k+1) / d x at (x, u), by CasADi's differentiation of the same expression.

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            Input [A^2] (matters with drive='next' or 'sensor').

        Returns
        -------
        numpy.ndarray
            F (nx, nx).
        """
        if self._jac is None:  # on numpy buffers: 7 us a call instead of 58 (sma_lab._casadi_eval)
            self._jac = NumericFunction(self.casadi().jac_f)
        return self._jac(self._x(x), float(u))

    def step_and_jacobian(self, x, u):
        """(step(x, u), jacobian(x, u)): the base model's fused shortcut does not apply here.

        Parameters
        ----------
        x : array_like
            State (nx,).
        u : float
            Input [A^2].

        Returns
        -------
        tuple of numpy.ndarray
            (x(k+1) (nx,), F (nx, nx)).
        """
        return self.step(x, u), self.jacobian(x, u)

    def initial_state(self, T0: float | None = None, d0: float = 0.0):
        """x0 = [T0, w(T0), (T0), (d0), (d0)]: the disturbances start at d0.

        Parameters
        ----------
        T0 : float, optional
            Temperature [degC] (default the preset's T0), of the spring and the sensor.
        d0 : float
            Initial disturbance [N/m or degC per sample].

        Returns
        -------
        numpy.ndarray
            x0 (nx,).
        """
        T0 = self.preset.T0 if T0 is None else float(T0)
        parts = [[T0], self.sgpi.initial_state(T0)]
        if self.i_tc is not None:
            parts.append([T0])
        parts += [[float(d0)] for i in (self.i_dT, self.i_dy) if i is not None]
        return np.concatenate(parts)

    def base_state(self, x) -> np.ndarray:
        """The SGPI part [T, w_1..w_n] of an augmented state.

        Parameters
        ----------
        x : array_like
            State (nx,).

        Returns
        -------
        numpy.ndarray
            (n_ops + 1,).
        """
        return self._x(x)[:self.n_base].copy()

    def casadi(self):
        """The same model in CasADi (cached).

        Returns
        -------
        types.SimpleNamespace
            CasADi Functions F(x, u) (= step), y(x), y_ss(x, u) (steady_output), y_tail(x, u, m)
            (the output m samples into that transient), h(x),
            jac_f(x, u), and nx.
        """
        if self._cas is None:
            with deferred_signals():  # CasADi swallows a Ctrl-C met while it converts numpy (_signals)
                self._cas = self._build_casadi()
        return self._cas

    def _build_casadi(self) -> SimpleNamespace:
        import casadi as ca

        ops = SimpleNamespace(tanh=ca.tanh, sqrt=ca.sqrt, exp=ca.exp, max=ca.fmax, min=ca.fmin,
                              cat=ca.vertcat, arr=ca.DM)
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u")
        m = ca.SX.sym("m")
        x_next = self._step_expr(x, u, ops)
        z = ca.mtimes(ca.DM(self.H), x)
        return SimpleNamespace(
            F=ca.Function("F", [x, u], [x_next], ["x", "u"], ["x_next"]),
            y=ca.Function("y", [x], [z[1]], ["x"], ["y"]),
            y_ss=ca.Function("y_ss", [x, u], [self._steady_output_expr(x, u, ops)], ["x", "u"], ["y_ss"]),
            y_tail=ca.Function("y_tail", [x, u, m], [self._steady_output_expr(x, u, ops, m)],
                               ["x", "u", "m"], ["y_m"]),
            h=ca.Function("h", [x], [z], ["x"], ["z"]),
            jac_f=ca.Function("jac_f", [x, u], [ca.jacobian(x_next, x)], ["x", "u"], ["F"]),
            nx=self.nx)
