"""The paper's comparison scheme: inverse hysteresis feedforward + MRAC thermal loop + PID trim.

After Zakerzadeh & Sayyaadi (2013), as the paper uses it (Section 4):

    y_ref --inverse SGPI--> T_ff --(+ dT from a PID on y_ref - y_meas)--> T_ref --MRAC--> u = I^2

- ``InverseSGPI``: the identified SGPI's one-step output is nondecreasing in temperature for
  given operator states, so the temperature that makes the next output equal y_ref is found by
  bracketing root search on that monotone function. The operator states are the model's own,
  driven by the measured temperature: the scheme uses measurements only.
- ``MRAC``: a direct model-reference adaptive controller for the thermal model
  T(k+1) = a T + b u + c with unknown (a, b, c), b > 0. The reference model, in predictor form,
  is T(k+1) = a_m T(k) + (1 - a_m) T_ref(k) (time constant tau_m); the law u = theta' phi with
  phi = [T_ref/s, T/s, 1] (s = 100 degC scales the regressor) matches it for
  theta* = [(1 - a_m) s / b, (a_m - a) s / b, -c / b]. The prediction error
  eps(k) = T(k) - a_m T(k-1) - (1 - a_m) T_ref(k-1) = b (theta - theta*)' phi(k-1) drives the
  normalised Lyapunov rule theta <- theta - (gamma/b0) eps phi / (1 + phi' phi): with
  V = |theta - theta*|^2, V does not increase for 0 < gamma b / b0 < 2 (b0 the nominal b).
  Robustness: parameter projection onto a box around the nominal theta, a dead zone on eps
  (measurement noise alone must not make the parameters drift), and no adaptation while the
  input is clipped to [u_min, u_max] (u >= 0: the supply cannot cool).
- the trim PID (sma_lab.control.pid.PID) corrects the inverse model's error in degC.
- behind a lagged thermocouple (SensorSpec.T_lag_s > 0, a rig's datasheet) the scheme works on
  the spring's temperature estimated by sma_lab.estimation.thermal.ThermalLagKF, not on the raw
  reading: the MRAC's first-order reference model and the inverse SGPI (fitted against the
  spring's temperature) are both about the spring, and a 1 s lag closed around the MRAC made it
  limit-cycle (slow-sensor rig: 2.2 N/m peak to peak, input total variation 810 A^2 on one level
  against 174 with the spring's true temperature). The EKF-MPC has the same knowledge through its
  lag state; the paper's plant has no lag and its feedforward is unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .._checks import check_number
from ..models.hysteresis import SGPI
from ..params import Preset, ThermalParams
from ..plants.base import PlantLimits, Reading, SensorSpec
from .pid import PID, PIDGains


class InverseSGPI:
    """Temperature reference from a stiffness reference, for given operator states.

    InverseSGPI(preset, T_min=None, T_max=None, u_max=1.0): the bracket [T_min, T_max] defaults
    to [ambient, steady temperature at u_max [A^2]] of the preset's thermal model (what the plant
    can reach). observe(T_meas) advances the operator states; temperature_for(y_ref) inverts.
    """

    def __init__(self, preset: Preset, T_min: float | None = None, T_max: float | None = None,
                 u_max: float = 1.0):
        if not isinstance(preset, Preset):
            raise ValueError("InverseSGPI needs a sma_lab.params.Preset (the identified model)")
        self.preset = preset
        self.sgpi = SGPI(preset.hysteresis, preset.n_ops, preset.eps)
        self.T_min = preset.thermal.T_amb if T_min is None else float(T_min)
        self.T_max = preset.thermal.steady_state(u_max) if T_max is None else float(T_max)
        if not (math.isfinite(self.T_min) and math.isfinite(self.T_max) and self.T_min < self.T_max):
            raise ValueError(f"need finite T_min < T_max, got T_min={self.T_min}, T_max={self.T_max}")
        self.reset()

    def reset(self, T0: float | None = None):
        self.w = self.sgpi.initial_state(self.preset.T0 if T0 is None else float(T0))

    def observe(self, T_meas: float):
        """Advance the operator states with the measured temperature [degC]."""
        self.w = self.sgpi.step(float(T_meas), self.w)

    def output_after(self, T: float) -> float:
        """The model's next output [N/m] if the temperature were T [degC] (monotone in T)."""
        return float(self.sgpi.output(self.sgpi.step(float(T), self.w)))

    def temperature_for(self, y_ref: float, xtol: float = 1e-3) -> float:
        """T in [T_min, T_max] with output_after(T) = y_ref; the nearer end when unreachable."""
        from scipy.optimize import brentq

        y_ref = float(y_ref)
        if not math.isfinite(y_ref):
            raise ValueError(f"y_ref must be finite, got {y_ref!r}")
        lo, hi = self.output_after(self.T_min) - y_ref, self.output_after(self.T_max) - y_ref
        if lo >= 0:
            return self.T_min
        if hi <= 0:
            return self.T_max
        return float(brentq(lambda T: self.output_after(T) - y_ref, self.T_min, self.T_max, xtol=xtol))


@dataclass(frozen=True)
class MRACSettings:
    """tau_m: reference-model time constant [s]; gamma: normalised adaptation gain in (0, 2);
    dead_zone: |eps| [degC] below which parameters are frozen (about 2 std of T noise);
    projection: each theta_i stays within nominal_i +- projection (|nominal_i| + 1);
    u_min, u_max: input bounds [A^2]; T_scale [degC]: regressor scaling."""

    tau_m: float = 1.0
    gamma: float = 0.2
    dead_zone: float = 0.5
    projection: float = 1.0
    u_min: float = 0.0
    u_max: float = 1.0
    T_scale: float = 100.0

    def __post_init__(self):
        for name in ("gamma", "u_min", "u_max"):
            check_number(f"MRACSettings.{name}", getattr(self, name))
        for name in ("tau_m", "T_scale", "projection"):
            check_number(f"MRACSettings.{name}", getattr(self, name), positive=True)
        check_number("MRACSettings.dead_zone", self.dead_zone, nonneg=True)
        if not 0 < self.gamma < 2:
            raise ValueError(f"MRACSettings.gamma must lie in (0, 2) (Lyapunov decrease), got {self.gamma}")
        if not 0 <= self.u_min < self.u_max:
            raise ValueError(f"MRACSettings: need 0 <= u_min < u_max, got {self.u_min}, {self.u_max}")


class MRAC:
    """Direct discrete MRAC of the thermal loop (module docstring): update(T_ref, T_meas) -> u.

    MRAC(nominal, settings): nominal is the identified thermal model (initial parameters and
    b0); the plant's true (a, b, c) may differ, which the adaptation absorbs.
    """

    def __init__(self, nominal: ThermalParams, settings: MRACSettings | None = None):
        if not isinstance(nominal, ThermalParams):
            raise ValueError("MRAC nominal must be a ThermalParams")
        self.settings = s = MRACSettings() if settings is None else settings
        self.nominal = nominal
        self.a_m = math.exp(-nominal.Ts / s.tau_m)
        a, b, c = nominal.a_c, nominal.b_c, nominal.c_c
        self.theta0 = np.array([(1 - self.a_m) * s.T_scale / b, (self.a_m - a) * s.T_scale / b, -c / b])
        span = s.projection * (np.abs(self.theta0) + 1.0)
        self.lo, self.hi = self.theta0 - span, self.theta0 + span
        self.b0 = b
        self.reset()

    def reset(self):
        self.theta = self.theta0.copy()
        self._phi = None
        self._T_prev = None
        self._Tref_prev = None
        self._clipped = True
        self.eps = 0.0

    def update(self, T_ref: float, T_meas: float) -> float:
        s = self.settings
        T_ref, T_meas = float(T_ref), float(T_meas)
        if not (math.isfinite(T_ref) and math.isfinite(T_meas)):
            raise ValueError(f"MRAC.update needs finite T_ref and T_meas, got {T_ref!r}, {T_meas!r}")
        if self._phi is not None:
            self.eps = T_meas - self.a_m * self._T_prev - (1 - self.a_m) * self._Tref_prev
            if not self._clipped and abs(self.eps) > s.dead_zone:
                step = s.gamma / self.b0 * self.eps * self._phi / (1.0 + self._phi @ self._phi)
                self.theta = np.clip(self.theta - step, self.lo, self.hi)  # projection
        phi = np.array([T_ref / s.T_scale, T_meas / s.T_scale, 1.0])
        v = float(self.theta @ phi)
        u = min(max(v, s.u_min), s.u_max)
        self._clipped = u != v
        self._phi, self._T_prev, self._Tref_prev = phi, T_meas, T_ref
        return u


# degC per N/m and s: the best of a small sweep on the paper-mode Table 5 run (notebook 06)
DEFAULT_TRIM = PIDGains(Kp=1.0, Ti=2.0, Td=0.0)


class FeedforwardController:
    """Inverse-SGPI feedforward + MRAC + PID trim, seeing only measurements; a Controller.

    Parameters
    ----------
    preset : sma_lab.params.Preset
        The identified model (the paper's in paper mode).
    limits : sma_lab.plants.base.PlantLimits, optional
        The plant's input range (default the paper's 1 A supply): the MRAC's input bounds and
        the inverse's reachable temperatures.
    sensors : sma_lab.plants.base.SensorSpec, optional
        The instruments: without explicit MRAC settings, the MRAC's dead zone is 2 standard
        deviations of the thermocouple noise (default the paper's R_c std 0.25 degC: 0.5 degC);
        a thermocouple lag T_lag_s > 0 puts a ThermalLagKF between the reading and the scheme.
    trim : PIDGains
        The trim PID on the stiffness error [degC per N/m].
    mrac : MRACSettings, optional
        The thermal loop's settings (its u bounds are replaced by the plant's limits).
    dT_max : float
        Limit of the trim's output [degC].

    Notes
    -----
    step(reading, y_ref) -> (u [A^2], info).
    """

    name = "Feedforward"

    def __init__(self, preset: Preset, limits: PlantLimits | None = None, sensors: SensorSpec | None = None,
                 trim: PIDGains = DEFAULT_TRIM, mrac: MRACSettings | None = None, dT_max: float = 20.0):
        self.limits = PlantLimits(u_max=1.0) if limits is None else limits
        if mrac is None:
            T_std = 0.25 if sensors is None else sensors.T_std
            mrac = MRACSettings(dead_zone=2.0 * T_std)
        mrac = replace(mrac, u_min=self.limits.u_min, u_max=self.limits.u_max)
        self.inverse = InverseSGPI(preset, u_max=self.limits.u_max)
        self.mrac = MRAC(preset.thermal, mrac)
        if not (math.isfinite(dT_max) and dT_max > 0):
            raise ValueError(f"dT_max must be a finite number > 0, got {dT_max!r}")
        self.trim = PID(trim, preset.thermal.Ts, -dT_max, dT_max)
        self.observer = None
        if sensors is not None and sensors.T_lag_s > 0:
            from ..estimation.thermal import ThermalLagKF

            self.observer = ThermalLagKF(preset, sensors.T_lag_s, sensors.T_std)
        self.reset()

    def reset(self) -> None:
        """Operator states back to the preset's start, MRAC and trim cleared."""
        self.inverse.reset()
        self.mrac.reset()
        self.trim.reset()
        self._u_prev = None  # None: the next reading is the first (the observer starts there)

    def step(self, reading: Reading, y_ref: float):
        """The input for this reading and reference.

        Parameters
        ----------
        reading : sma_lab.plants.base.Reading
            The instruments now (T_meas [degC], y_meas [N/m]).
        y_ref : float
            Stiffness reference [N/m].

        Returns
        -------
        tuple
            (u [A^2], info with T_ff, T_ref, dT_trim, T_hat (the temperature the scheme used)
            [degC] and the MRAC's error).
        """
        T_meas, y_meas = reading.T_meas, reading.y_meas
        if self.observer is not None:
            if self._u_prev is None:
                self.observer.reset(T_meas)
                T_meas = self.observer.update(T_meas)
            else:
                T_meas = self.observer.step(T_meas, self._u_prev)
        self.inverse.observe(T_meas)
        T_ff = self.inverse.temperature_for(y_ref)
        dT = self.trim.update(y_ref, y_meas)
        T_ref = min(max(T_ff + dT, self.inverse.T_min), self.inverse.T_max)
        u = self.mrac.update(T_ref, T_meas)
        self._u_prev = u
        return u, {"T_ff": T_ff, "T_ref": T_ref, "dT_trim": dT, "T_hat": T_meas, "mrac_eps": self.mrac.eps}
