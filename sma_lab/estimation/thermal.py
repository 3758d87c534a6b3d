"""The spring's temperature behind a lagged thermocouple: a linear Kalman filter of the thermal part.

A thermocouple of time constant tau_tc reads the spring's temperature late: at a heating rate of
20 degC/s a 1 s lag puts the reading ~20 degC behind. A controller that closes a temperature loop
on the raw reading (the feedforward's MRAC, its inverse SGPI) then fights a second-order loop it
believes first-order, and limit-cycles. The EKF-MPC carries the junction as a state of its
augmented model; ``ThermalLagKF`` gives the same knowledge to a controller that has no EKF:

    x = [T, T_tc, d_T]:  T(k+1) = a_c T + b_c u + c_c + d_T,   T_tc: the junction's lag,
                         d_T(k+1) = d_T (the thermal model's error, so the estimate is offset-free),
    z = T_tc + v.

The equations are not written here again: F, B and the constant term are read off
sma_lab.models.augmented.AugmentedModel (disturbance='input', the lag state), whose thermal rows
are linear and do not depend on the operators. The filter is filterpy's KalmanFilter.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from .._checks import check_number
from ..params import Preset


class ThermalLagKF:
    """Kalman filter of the spring's temperature from a lagged thermocouple (module docstring).

    Parameters
    ----------
    preset : sma_lab.params.Preset
        The identified model (its thermal part: a_c, b_c, c_c, Ts).
    tc_lag_s : float
        The thermocouple's time constant [s], > 0 (SensorSpec.T_lag_s).
    T_std : float
        The thermocouple's noise std [degC], > 0 (floored at 0.05: a datasheet's 0 is not a
        licence to trust a reading exactly).
    q_T : float
        Process noise std of T per sample [degC] (default 0.1, the paper's Q_c on T).
    q_d : float
        Process noise std per sample of the thermal disturbance d_T [degC per sample].

    Notes
    -----
    Verbs: reset(T0), predict(u), update(z), step(z, u) (predict with the input held over the
    last sample, then update with the reading at its end). Attribute T: the spring's estimated
    temperature [degC]; x: the whole estimate [T, T_tc, d_T].
    """

    def __init__(self, preset: Preset, tc_lag_s: float, T_std: float, q_T: float = 0.1, q_d: float = 0.005):
        from ..models.augmented import AugmentedModel

        if not isinstance(preset, Preset):
            raise ValueError("ThermalLagKF needs a sma_lab.params.Preset (the identified model)")
        check_number("tc_lag_s", tc_lag_s, positive=True)
        T_std = max(check_number("T_std", T_std, nonneg=True), 0.05)
        q_T = check_number("q_T", q_T, nonneg=True)
        q_d = check_number("q_d", q_d, nonneg=True)
        m = AugmentedModel(preset, disturbance="input", tc_lag_s=tc_lag_s, drive="current")
        idx = [0, m.i_tc, m.i_dT]
        base = m.initial_state(preset.T0)

        def g(xs, u):  # the thermal rows of the augmented step (the operators do not enter them)
            x = base.copy()
            x[idx] = xs
            return m.f(x, u)[idx]

        c = g(np.zeros(3), 0.0)
        self._F = np.column_stack([g(e, 0.0) - c for e in np.eye(3)])
        self._B = np.column_stack([g(np.zeros(3), 1.0) - c, c])  # input [u, 1]: b_c u and the constant
        self._kf = KalmanFilter(dim_x=3, dim_z=1, dim_u=2)
        self._kf.F, self._kf.B = self._F, self._B
        self._kf.H = np.array([[0.0, 1.0, 0.0]])
        self._kf.R = np.array([[T_std ** 2]])
        self._kf.Q = np.diag([q_T ** 2, 1e-6, q_d ** 2])  # the junction's own model is exact
        self.reset(preset.T0)

    @property
    def x(self) -> np.ndarray:
        """The whole estimate [T, T_tc, d_T] ([degC], [degC], [degC per sample]), a copy."""
        return self._kf.x.ravel().copy()

    @property
    def T(self) -> float:
        """The spring's estimated temperature [degC]."""
        return float(self._kf.x[0, 0])

    def reset(self, T0: float) -> None:
        """Spring and junction at T0 [degC], no disturbance; 10 degC std on both, 0.1 on d_T."""
        T0 = check_number("T0", T0)
        self._kf.x = np.array([[T0], [T0], [0.0]])
        self._kf.P = np.diag([10.0 ** 2, 10.0 ** 2, 0.1 ** 2])

    def predict(self, u: float) -> float:
        """Propagate over one sample with input u [A^2] held; returns the prior T [degC]."""
        self._kf.predict(u=np.array([[float(u)], [1.0]]))
        return self.T

    def update(self, z: float) -> float:
        """Correct with a thermocouple reading z [degC]; returns the posterior T [degC]."""
        self._kf.update(np.array([[check_number("z", z)]]))
        return self.T

    def step(self, z: float, u: float) -> float:
        """predict(u) then update(z): u held over the sample that ended with reading z."""
        self.predict(u)
        return self.update(z)
