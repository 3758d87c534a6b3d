"""The true-state MPC (sma_lab.control.true_state): the EKF-MPC's optimiser on the plant's truth."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sma_lab import pipeline as pl
from sma_lab.control.true_state import TrueStateMPC
from sma_lab.loop import Scenario, run
from sma_lab.params import PAPER
from sma_lab.plants.paper import PaperPlant
from sma_lab.plants.rig import DEFAULT_RIG, Rig


def test_its_state_is_the_plants_truth_with_the_disturbances_at_zero():
    plant = PaperPlant(PAPER, seed=3)
    ctrl = TrueStateMPC(pl.make_ekf_mpc(pl.paper_setup()), plant)
    plant.reset()
    for u in np.linspace(0.2, 0.9, 30):  # heated into the loop, with process noise
        plant.step(float(u))
    x = ctrl.state()
    truth = plant.true_state().x
    np.testing.assert_array_equal(x[:truth.size], truth)
    assert ctrl.controller.model.i_dy is not None and x[ctrl.controller.model.i_dy] == 0.0
    assert x.shape == (ctrl.controller.model.nx,)


def test_it_ignores_the_readings_and_on_the_exact_plant_runs_as_the_converged_ekf_mpc():
    # the noise-free plant is the model: the EKF-MPC's filter converges onto its state, so the
    # true-state MPC, handed NaN for every reading, must run as the EKF-MPC does
    scn = Scenario(levels=(80.62, 100.0, 120.0), step_s=20.0)
    plant = PaperPlant(PAPER, noise=None)
    ctrl = TrueStateMPC(pl.make_ekf_mpc(pl.paper_setup()), plant)

    class Blind:
        def __init__(self, inner):
            self.inner, self.name = inner, inner.name

        def reset(self):
            self.inner.reset()

        def step(self, reading, y_ref):
            return self.inner.step(replace(reading, T_meas=math.nan, y_meas=math.nan), y_ref)

    rec = run(Blind(ctrl), plant, scn)
    ekf = run(pl.make_ekf_mpc(pl.paper_setup()), PaperPlant(PAPER, noise=None), scn)
    assert np.all(rec.info["success"]) and np.all(np.isfinite(rec.u))
    for mine, theirs in zip(rec.metrics()["steps"], ekf.metrics()["steps"], strict=True):
        assert mine["rmse"] == pytest.approx(theirs["rmse"], abs=0.02)
        assert mine["steady_error"] == pytest.approx(theirs["steady_error"], abs=0.02)


def test_it_refuses_a_plant_whose_state_is_not_the_model():
    with pytest.raises(ValueError, match="paper mode"):
        TrueStateMPC(pl.make_ekf_mpc(pl.paper_setup()), Rig(DEFAULT_RIG, seed=0))
    with pytest.raises(ValueError, match="EKFMPC"):
        TrueStateMPC(object(), PaperPlant(PAPER, seed=0))
