"""The MPC's linear move price (MPCSettings.move_l1): small corrections are not worth a move, large
steps are moved as without it (a dead band the cost states, where an early-stopped solver gave one
by accident: docs/control_scores.md, "The solver's tolerance")."""

import numpy as np
import pytest

from sma_lab import pipeline, sweep
from sma_lab.control.mpc import MPC, MPCSettings
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.params import PAPER
from sma_lab.plants.base import PlantLimits
from sma_lab.plants.paper import PaperPlant

LIMITS = PlantLimits(u_max=1.0).with_output_range(80.6, 153.3)


def _plan(move_l1: float, dy: float) -> np.ndarray:
    """The planned moves [A^2] from the heating branch's steady state at u = 0.6, reference dy above."""
    m = StateSpaceModel(PAPER)
    x = PaperPlant(m, noise=None).simulate(np.full(601, 0.6)).x[-1]
    s = MPCSettings(Np=15, Nc=3, Q=1.0, R=1e-3, weights="normalised", Q_terminal=3.0, du_max_frac=1.0,
                    move_l1=move_l1, tol=1e-8)
    st = MPC(m, s, LIMITS).solve(x, 0.6, m.output(x) + dy)
    assert st.success
    return st.du


def test_a_small_correction_is_not_worth_a_move_and_a_step_is_moved_as_before():
    # R alone: a 0.5 N/m error buys a pulse up and back (0.11 up, 0.10 down)
    assert np.abs(_plan(0.0, 0.5)).sum() > 0.1
    assert np.abs(_plan(1e-2, 0.5)).sum() < 1e-3  # priced linearly, the input stays
    big_plain, big_l1 = _plan(0.0, 10.0), _plan(1e-2, 10.0)
    assert big_plain[0] == pytest.approx(0.4) and big_l1[0] == pytest.approx(0.4)  # the increment bound
    assert np.abs(big_l1).sum() == pytest.approx(np.abs(big_plain).sum(), rel=0.05)


def test_move_l1_is_a_sweep_knob_that_reaches_the_mpc():
    from sma_lab.sweep.points import _resolve

    kind = sweep.KINDS["closed_loop"]
    point = {"plant": "paper", "controller": "EKF-MPC"}
    setup = pipeline.paper_setup()
    unset = sweep.make_controller(_resolve(kind, point, "t", set()), setup)
    priced = sweep.make_controller(_resolve(kind, {**point, "move_l1": 3e-3}, "t", set()), setup)
    assert unset.settings.move_l1 == 0.0 and priced.settings.move_l1 == 3e-3
    with pytest.raises(ValueError, match="move_l1"):
        MPCSettings(move_l1=-1.0)
