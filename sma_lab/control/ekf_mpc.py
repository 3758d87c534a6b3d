"""The paper's EKF-MPC as one measurement-driven controller: an EKF estimates the states from the
readings, the MPC plans from the estimate (Sections 3.2-3.3), made offset-free.

Offset-free (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009): the EKF and the MPC share
one augmented model (sma_lab.models.augmented.AugmentedModel) with integrating disturbances, by
default one per measured output (d_T on the thermal equation, d_y on the stiffness), and, when the
plant's thermocouple lags
(SensorSpec.T_lag_s > 0), the sensor's junction temperature as a state. The disturbance estimate
enters the prediction and is held constant over the horizon; the cost penalises increments du,
not u - u_ss, so at a steady state of the loop (du = 0, innovation 0) the measured output equals
the model's output plus d_y, and the MPC has put that sum on y_ref: no steady error whatever the
model's constant error (as long as there are as many disturbances as measured outputs, T and y:
with d_y alone a thermal model error leaves a persistent temperature innovation and a biased
estimate, notebook 06). That holds where the model's gain is not zero. Below the transformation
band, or inside a hysteresis loop's dead zone, a whole interval of inputs leads to the same stiffness,
and a small step that needs the input moved across it can cost more to make than to keep within the
horizon: the optional target calculation (MPCSettings.target_weight, MPCProblem.steady_target, the
held input whose steady stiffness is the reference) gives the plan the input it must end at.
With disturbance='none' the model is the paper's
12-state one and a model error stays in the loop as a steady error (notebook 06 shows both).
"""

from __future__ import annotations

import numpy as np

from .._checks import check_choice, check_number
from ..estimation import SGPIEKF, NoiseSpec
from ..estimation.ekf import augment_noise, augmented_P0
from ..models.augmented import DISTURBANCES, DRIVES, AugmentedModel
from ..models.statespace import StateSpaceModel
from ..plants.base import PlantLimits, Reading, SensorSpec
from .mpc import MPC, MPCSettings
from .rti import RTIMPC

# The disturbance's process noise std per step when none is given: 0.2 N/m on the output (the
# filter's offset then follows a model error within ~1-2 s, yet averages the noise) and 0.05 degC
# per sample on the thermal equation (with both: d_y 0.2 N/m, d_T a quarter of it).
DEFAULT_Q_D = {"both": 0.2, "output": 0.2, "input": 0.05, "none": 0.0}


class EKFMPC:
    """EKF + MPC, a Controller (sma_lab.control.base).

    Parameters
    ----------
    model : StateSpaceModel
        The controller's model (the plant's in paper mode, the identified one on a rig).
    noise : sma_lab.estimation.NoiseSpec
        The EKF's Q_a (nx, nx) and R_a (2, 2).
    settings : MPCSettings, optional
        Horizons, weights and bounds (bounds left at None come from ``limits``).
    limits : sma_lab.plants.base.PlantLimits, optional
        The plant's limits (default the paper's 1 A supply).
    solver : str
        'ipopt' (the full NLP, name "EKF-MPC") or 'rti' (one SQP step per sample, "EKF-RTI-MPC").
    P0 : array_like, optional
        The EKF's initial covariance for its (augmented) state (default
        sma_lab.estimation.default_P0(), or augmented_P0 for the augmented model).
    disturbance : str
        'both' (default: d_T on the thermal equation and d_y on the stiffness, one per measured
        output, sma_lab.models.augmented), 'output' (d_y [N/m] only), 'input' (d_T [degC per
        sample] only) or 'none' (the paper's 12-state EKF-MPC, not offset-free).
    q_d : float, optional
        Process noise std of the disturbance per step [N/m or degC] (default DEFAULT_Q_D).
    sensors : sma_lab.plants.base.SensorSpec, optional
        The plant's instruments: a thermocouple lag T_lag_s > 0 adds the junction's
        temperature as a state (default None: no lag).
    drive : str, optional
        Which temperature drives the model's operators: 'current' (default, the paper's eq. 20),
        'next' (the spring's T(k+1), which a rig's SGPI is fitted against:
        sma_lab.pipeline.spring_temperature) or 'sensor' (the thermocouple's; sma_lab.models.augmented).
    q_w_scale : float
        Factor on the operators' process noise std in the filter (default 1). Below 1 the
        filter keeps the operators on the model's own trajectory and puts the model's error
        into the disturbance: with the paper's Q_c on a rig, the operators and d_y trade places
        freely (only their sum is measured) and the estimate drifts into the loop's dead zone,
        where the prediction sees no gain.

    Notes
    -----
    step(reading, y_ref) -> (u [A^2], info): the first reading (of the initial state) is an
    update only; later ones predict with the input held since the last reading, then update.

    Hard output bounds (soft_output=False) that the model's initial output violates are refused
    here, before any run: u(k) reaches the output only from y(k+2) on and a cold spring's
    stiffness does not move for many samples, so every solve would be infeasible from the first
    sample, the fallback would hold u = 0, and the spring would never enter the bounds. So is a
    tail (MPCSettings.tail_tau > 0) on the paper's 12-state model (disturbance 'none', no sensor
    lag, drive 'current'): the tail prices the augmented model's long-run prediction.
    """

    def __init__(self, model: StateSpaceModel, noise: NoiseSpec, settings: MPCSettings | None = None,
                 limits: PlantLimits | None = None, solver: str = "ipopt", P0=None,
                 disturbance: str = "both", q_d: float | None = None, sensors: SensorSpec | None = None,
                 drive: str | None = None, q_w_scale: float = 1.0):
        check_choice("solver", solver, ("ipopt", "rti"))
        check_choice("disturbance", disturbance, DISTURBANCES)
        if drive is not None:
            check_choice("drive", drive, DRIVES)
        if not isinstance(model, StateSpaceModel) or isinstance(model, AugmentedModel):
            raise ValueError("model must be the plain sma_lab.models.StateSpaceModel (EKFMPC augments it)")
        if not isinstance(noise, NoiseSpec) or noise.nx != model.nx:
            raise ValueError(f"noise must be a NoiseSpec for the model's {model.nx} states, "
                             f"got {noise!r:.60}")
        if sensors is not None and not isinstance(sensors, SensorSpec):
            raise ValueError(f"sensors must be a SensorSpec or None, got {type(sensors).__name__}")
        lag = 0.0 if sensors is None else sensors.T_lag_s
        self.q_w_scale = check_number("q_w_scale", q_w_scale, positive=True)
        if self.q_w_scale != 1.0:  # the operators' process noise std scaled (Q by its square)
            Q = noise.Q.copy()
            Q[1:, 1:] *= self.q_w_scale ** 2
            noise = NoiseSpec(Q, noise.R)
        self.disturbance = disturbance
        self.q_d = DEFAULT_Q_D[disturbance] if q_d is None else check_number("q_d", q_d, nonneg=True)
        self.drive = drive if drive is not None else "current"
        self.base_model = model
        if disturbance == "none" and lag == 0 and self.drive == "current":
            if settings is not None and settings.tail_tau > 0:
                # the tail prices the augmented model's closed-form long-run prediction
                raise ValueError(f"tail_tau = {settings.tail_tau:g} needs a disturbance model: with "
                                 "disturbance 'none' (no sensor lag, drive 'current') the EKF-MPC is "
                                 "the paper's 12-state one, which has no tail; choose a disturbance "
                                 "or tail_tau = 0")
            self.model, self.noise = model, noise  # the paper's 12-state EKF-MPC
            self._P0 = P0
        else:
            self.model = AugmentedModel(model.preset, disturbance, lag, self.drive)
            self.noise = augment_noise(noise, self.model, q_tc=0.02 if lag > 0 else 0.0, q_d=self.q_d)
            self._P0 = augmented_P0(self.model) if P0 is None else P0
        self.P0 = P0
        self.mpc = (MPC if solver == "ipopt" else RTIMPC)(self.model, settings, limits)
        self.limits = self.mpc.limits
        _check_start_inside_hard_bounds(self.model, self.mpc.settings)
        self.name = "EKF-MPC" if solver == "ipopt" else "EKF-RTI-MPC"
        self.reset()

    @property
    def settings(self) -> MPCSettings:
        """The MPC's settings with every bound resolved."""
        return self.mpc.settings

    def reset(self) -> None:
        """A fresh filter at the model's initial state, a cold optimiser, u_prev = 0."""
        self.ekf = SGPIEKF.from_noise(self.model, self.noise, P0=self._P0)
        self.mpc.reset()
        self.u_prev = 0.0
        self._first = True

    def step(self, reading: Reading, y_ref: float):
        """Estimate from this reading, then plan; the input to hold for the next period.

        Parameters
        ----------
        reading : sma_lab.plants.base.Reading
            The instruments now (T_meas [degC], y_meas [N/m]).
        y_ref : float
            Stiffness reference [N/m].

        Returns
        -------
        tuple
            (u [A^2], info) with the solver's statistics and the estimates T_hat, y_hat.
        """
        z = np.array([reading.T_meas, reading.y_meas])
        if self._first:  # the first reading is of the initial state: update only
            self.ekf.update(z)
            self._first = False
        else:
            self.ekf.step(z, self.u_prev)
        st = self.mpc.solve(self.ekf.x, self.u_prev, y_ref)
        du = st.u - self.u_prev
        self.u_prev = st.u
        # y_plan[0] = y(k+1) is fixed before u(k) acts; the bounds apply to y(k+2..k+Np)
        return st.u, {"success": st.success, "status": st.status, "iterations": st.iterations,
                      "solve_time_s": st.solve_time_s,
                      "T_hat": float(self.ekf.x[0]), "y_hat": self.ekf.y_hat, "du": du, "slack": st.slack,
                      "d_hat": self._d("i_dy"), "dT_hat": self._d("i_dT"),
                      "y_plan_min": float(st.y_plan[1:].min()), "y_plan_max": float(st.y_plan[1:].max()),
                      "y_plan_2": float(st.y_plan[1]), "y_plan_end": float(st.y_plan[-1])}

    def _d(self, index: str) -> float:
        """A disturbance estimate (0 when the model has none of that kind)."""
        i = getattr(self.model, index, None)
        return 0.0 if i is None else float(self.ekf.x[i])


def _check_start_inside_hard_bounds(model: StateSpaceModel, s: MPCSettings) -> None:
    """ValueError when hard output bounds exclude the model's initial output (EKFMPC Notes)."""
    if s.soft_output:
        return
    y0 = model.output(model.initial_state())
    if s.y_min <= y0 <= s.y_max:
        return
    side = "y_min" if y0 < s.y_min else "y_max"
    raise ValueError(f"MPCSettings.{side} = {getattr(s, side):g} N/m: the hard output bounds "
                     f"[{s.y_min:g}, {s.y_max:g}] N/m exclude the model's initial output {y0:.4g} N/m "
                     f"(T0 = {model.preset.T0:g} degC), so every solve would fail from the first sample; "
                     "widen the bound or use soft_output=True")
