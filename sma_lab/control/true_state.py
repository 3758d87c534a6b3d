"""The EKF-MPC's optimiser fed the plant's true state: what the estimate costs (a diagnostic).

Like the Oracle (sma_lab.control.oracle) this is not a controller a bench can run: it reads the
plant's hidden state (Plant.true_state().x), which a controller must not. It takes an EKFMPC and
replaces its filter's estimate by the truth at every sample, the disturbance states at zero and
the thermocouple state at the true sensor temperature, and keeps everything else (the model, the
cost, the solver and its warm start). The gap between it and the EKF-MPC is what estimation
costs. The gap between it and the Oracle is not all the noise to come: in paper mode a
receding-horizon NLP over every input of its horizon on the same truth (sma_lab.control.preview,
causal) comes within 0.04 N/m of the Oracle on Table 5 where this one is 0.18, and so does this
one with the du weight R = 1e-2 instead of the stored 0.5, at 1.8x the PI's input variation
(docs/control_scores.md, "Paper mode: what the estimate costs" and "the causal frontier").

Only for plants whose hidden state is the controller model's own [T, w_1..w_n] (paper mode: the
plant *is* the model); a rig's physics has no such state.
"""

from __future__ import annotations

import numpy as np

from ..plants.base import Reading
from .ekf_mpc import EKFMPC


class TrueStateMPC:
    """An EKFMPC's optimiser on the plant's true state (module docstring).

    Parameters
    ----------
    controller : sma_lab.control.ekf_mpc.EKFMPC
        The EKF-MPC whose model, cost and solver are used (its filter is not).
    plant : sma_lab.plants.base.Plant
        The plant the loop runs, read through true_state(); its state ``x`` must be the
        controller model's [T degC, w_1..w_n].
    """

    def __init__(self, controller: EKFMPC, plant) -> None:
        if not isinstance(controller, EKFMPC):
            raise ValueError(f"controller must be an EKFMPC, got {type(controller).__name__}")
        x = plant.true_state().x
        n = controller.base_model.nx
        if x is None or np.shape(x) != (n,):
            raise ValueError(f"the plant's true state must be the model's [T, w_1..w_{n - 1}] ({n} values), "
                             f"got {None if x is None else np.shape(x)}: a true-state MPC needs a plant "
                             "that is the model (paper mode)")
        self.controller, self.plant = controller, plant
        self.name = "true-state MPC"
        self.reset()

    def reset(self) -> None:
        """A cold optimiser and u_prev = 0, as the EKF-MPC's reset."""
        self.controller.reset()
        self.u_prev = 0.0

    def state(self) -> np.ndarray:
        """The controller model's state from the plant's truth.

        Returns
        -------
        numpy.ndarray
            [T degC, w_1..w_n, then T_tc degC if the model has a thermocouple state, disturbances
            0 (N/m or degC)].
        """
        model = self.controller.model
        truth = self.plant.true_state()
        x = np.zeros(model.nx)
        x[:truth.x.size] = truth.x
        i_tc = getattr(model, "i_tc", None)
        if i_tc is not None:
            x[i_tc] = truth.T_sensor if np.isfinite(truth.T_sensor) else truth.T
        return x

    def step(self, reading: Reading, y_ref: float):
        """Plan from the true state (the reading is not used); the input to hold for the next period.

        Parameters
        ----------
        reading : sma_lab.plants.base.Reading
            The instruments now (ignored: the truth is read instead).
        y_ref : float
            Stiffness reference [N/m].

        Returns
        -------
        tuple
            (u [A^2], info) with the solver's success, status and solve time [s].
        """
        st = self.controller.mpc.solve(self.state(), self.u_prev, y_ref)
        self.u_prev = st.u
        return st.u, {"success": st.success, "status": st.status, "solve_time_s": st.solve_time_s}
