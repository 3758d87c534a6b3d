"""The MPC's hold term (MPCSettings.hold_weight): inside a hysteresis loop's dead zone, where the
tracking cost cannot tell the held inputs apart, it picks the one that keeps the temperature still."""

import numpy as np
import pytest

from sma_lab.control.mpc import MPC, MPCSettings, holding_input
from sma_lab.models.augmented import AugmentedModel
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.params import PAPER
from sma_lab.plants.base import PlantLimits
from sma_lab.plants.paper import PaperPlant

LIMITS = PlantLimits(u_max=1.0).with_output_range(80.6, 153.3)


def _settings(hold_weight: float) -> MPCSettings:
    return MPCSettings(Np=15, Nc=3, Q=1.0, R=1e-3, weights="normalised", Q_terminal=3.0, du_max_frac=1.0,
                       hold_weight=hold_weight)


def _inside_the_loop():
    """Heated to steady state at u = 0.6 (about 71 degC), then held at u = 0.55 until steady (66 degC):
    the operators stay where the heating left them, the stiffness barely moves (119.05 -> 119.12
    N/m), so the spring sits inside its loop, between the branches."""
    m = StateSpaceModel(PAPER)
    x = PaperPlant(m, noise=None).simulate(np.r_[np.full(600, 0.6), np.full(601, 0.55)]).x
    y_hot, x = m.output(x[600]), x[-1]
    assert abs(m.output(x) - y_hot) < 0.2  # the dead zone: 4 degC cooler, the same stiffness
    return m, x


def test_holding_input_keeps_the_models_temperature_still():
    m, x = _inside_the_loop()
    u = float(holding_input(m, x))
    assert u == pytest.approx(0.55, abs=1e-9)  # the steady state it was held at
    assert m.step(x, u)[0] == pytest.approx(x[0], abs=1e-9)
    # the augmented model's input disturbance d_T [degC per sample] is part of the thermal row
    a = AugmentedModel(PAPER, "both", 0.0, "current")
    xa = a.initial_state()
    xa[0], xa[a.i_dT] = 45.0, 0.3
    ua = float(holding_input(a, xa))
    assert a.step(xa, ua)[0] == pytest.approx(45.0, abs=1e-9)
    xa[a.i_dT] = 0.0
    assert float(holding_input(a, xa)) - ua == pytest.approx(0.3 / PAPER.thermal.b_c)


@pytest.mark.parametrize("offset", [-0.04, 0.04])
def test_inside_the_dead_zone_the_hold_term_stops_the_drift(offset):
    """Without the term every held input near u_hold costs the same, and the plan keeps the input it
    has (only the move weight speaks): the temperature would drift by ~3 degC through the loop.
    With it the plan moves back to the input that holds the temperature, the stiffness unchanged."""
    m, x = _inside_the_loop()
    y = m.output(x)
    u_hold = float(holding_input(m, x))
    u_prev = u_hold + offset
    plain = MPC(m, _settings(0.0), LIMITS).solve(x, u_prev, y)
    held = MPC(m, _settings(0.1), LIMITS).solve(x, u_prev, y)
    assert plain.success and held.success
    assert plain.u_plan[-1] == pytest.approx(u_prev, abs=2e-3)  # the drift stays
    assert held.u_plan[-1] == pytest.approx(u_hold, abs=5e-3)  # back to holding the temperature
    # the first move already goes back (a third of the way with R = 1e-3 on each of the Nc moves)
    assert abs(held.u - u_hold) < 0.75 * abs(offset)
    for st in (plain, held):  # neither changes the stiffness: the tracking cost could not choose
        assert np.max(np.abs(st.y_plan - y)) < 0.05


def test_hold_weight_is_checked_and_a_sweep_knob():
    with pytest.raises(ValueError, match="hold_weight"):
        MPCSettings(hold_weight=-0.1)
    with pytest.raises(ValueError, match="hold_weight"):
        MPCSettings(hold_weight=float("nan"))
    from sma_lab import sweep
    from sma_lab.pipeline import paper_setup
    from sma_lab.sweep.points import _resolve

    knob = sweep.KINDS["closed_loop"].knobs["hold_weight"]
    assert knob.default == 0.0
    p = _resolve(sweep.KINDS["closed_loop"], {"plant": "paper", "controller": "EKF-MPC", "hold_weight": 0.3},
                 "test", set())
    assert sweep.make_controller(p, paper_setup()).settings.hold_weight == 0.3


def test_inside_the_dead_zone_the_power_term_lowers_the_held_input():
    """MPCSettings.input_weight: among the held inputs that leave the stiffness where it is, the
    least power. From the spring held still inside its loop, without the term the plan holds the
    input it has; at a weight of 1e-3 (the hold term's bound) it lowers the held input by more than
    0.05 A^2 without first heating, and the predicted stiffness stays within 0.05 N/m of the level."""
    m, x = _inside_the_loop()
    y = m.output(x)
    u_hold = float(holding_input(m, x))
    plain = MPC(m, _settings(0.0), LIMITS).solve(x, u_hold, y)
    low = MPC(m, _settings(0.0).with_(input_weight=1e-3), LIMITS).solve(x, u_hold, y)
    assert plain.success and low.success
    assert plain.u_plan[-1] == pytest.approx(u_hold, abs=2e-3)
    assert low.u_plan[-1] < u_hold - 0.05
    assert np.all(low.u_plan <= u_hold + 1e-3)
    for st in (plain, low):
        assert np.max(np.abs(st.y_plan - y)) < 0.05


def test_input_weight_is_checked_and_a_sweep_knob():
    with pytest.raises(ValueError, match="input_weight"):
        MPCSettings(input_weight=-1e-3)
    from sma_lab import sweep
    from sma_lab.pipeline import paper_setup
    from sma_lab.sweep.points import _resolve

    assert sweep.KINDS["closed_loop"].knobs["input_weight"].default == 0.0
    point = {"plant": "paper", "controller": "EKF-MPC", "input_weight": 2e-3}
    p = _resolve(sweep.KINDS["closed_loop"], point, "test", set())
    assert sweep.make_controller(p, paper_setup()).settings.input_weight == 2e-3
