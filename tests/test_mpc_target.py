"""The MPC's steady-state target (MPCSettings.target_weight): a small step that needs a large input
change, from a cold spring below its transformation band, is made instead of kept as an error."""

import numpy as np
import pytest

from sma_lab import pipeline as pl
from sma_lab.control.mpc import MPC, TARGET_TOL, MPCSettings, holding_input
from sma_lab.loop import Scenario, run
from sma_lab.models.augmented import AugmentedModel
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.params import PAPER
from sma_lab.plants.base import PlantLimits
from sma_lab.sweep import KINDS, make_controller

LIMITS = PlantLimits(u_max=1.0).with_output_range(80.6, 153.3)


def _settings(target_weight: float) -> MPCSettings:
    return MPCSettings(Np=15, Nc=3, Q=1.0, R=0.05, weights="normalised", Q_terminal=3.0, du_max_frac=1.0,
                       target_weight=target_weight)


def _cold():
    """The augmented paper model at rest: the spring at ambient, far below its transformation band."""
    m = AugmentedModel(PAPER, "output", 0.0, "current")
    return m, m.initial_state()


def test_the_target_is_the_least_move_whose_steady_stiffness_is_the_reference():
    m, x = _cold()
    pb = MPC(m, _settings(0.1), LIMITS).problem
    y0 = m.output(x)
    for y_ref in (y0 + 4.0, y0 + 30.0):
        u_s = pb.steady_target(x, y_ref)
        assert m.steady_output(x, u_s) == pytest.approx(y_ref, abs=0.5)  # a grid of 129 inputs
        assert 0.0 < u_s < 1.0
    # already there: every input up to the band's start holds the cold stiffness. The least move
    # ('hold') is the input that holds the temperature where it is; by the range ('range', the
    # default), the cold stiffness is the bottom of the range, the next step can only go up, and
    # the target is the interval's heating edge, the last input before the stiffness rises
    hold = MPC(m, _settings(0.1).with_(target_rule="hold"), LIMITS).problem
    assert hold.steady_target(x, y0) == pytest.approx(float(holding_input(m, x)), abs=1.0 / 128)
    u_s = pb.steady_target(x, y0)
    best = min(abs(m.steady_output(x, u) - y0) for u in np.linspace(0.0, 1.0, 129))
    assert abs(m.steady_output(x, u_s) - y0) <= best + TARGET_TOL + 1e-9  # one of the equals
    assert abs(m.steady_output(x, u_s + 2.0 / 128) - y0) > best + TARGET_TOL  # and their last
    assert u_s > float(holding_input(m, x)) + 0.1
    # out of reach: as near the top as the saturated envelope lets the stiffness come, the least
    # input that does
    u_s = pb.steady_target(x, 1e3)
    top = max(m.steady_output(x, u) for u in np.linspace(0.0, 1.0, 129))
    assert m.steady_output(x, u_s) >= top - TARGET_TOL and u_s > 0.9


def test_the_range_rule_waits_where_the_next_step_is_likeliest_to_go():
    """Among the inputs that hold the cold stiffness, the target sits at fraction f of the interval
    from its heating edge to its cooling edge, f the level's place in ref_range: the heating edge
    for a level at the bottom of the range, the lowest input for one at its top, between for one
    in the middle; where no input meets the reference within TARGET_MET, or without a range, the
    rule falls back to the least move."""
    m, x = _cold()
    y0 = m.output(x)

    def target(**kw):
        return MPC(m, _settings(0.1).with_(**kw), LIMITS).problem.steady_target(x, y0)

    edge = target(ref_range=(y0, y0 + 100.0))  # f = 0
    assert target(ref_range=(y0 - 100.0, y0)) == 0.0  # f = 1: the interval's cooling end
    assert target(ref_range=(y0 - 50.0, y0 + 50.0)) == pytest.approx(edge / 2, abs=1.0 / 128)  # f = 1/2
    # a reference no input meets (below the cold stiffness, out of reach): no interval to place the
    # wait in, the least move
    below = MPC(m, _settings(0.1), LIMITS).problem.steady_target(x, y0 - 5.0)
    assert below == pytest.approx(float(holding_input(m, x)), abs=1.0 / 128)
    bare = MPC(m, _settings(0.1).with_(y_span=LIMITS.y_span),  # no output range: no ref_range
               PlantLimits(u_max=1.0)).problem
    assert bare.steady_target(x, y0) == pytest.approx(float(holding_input(m, x)), abs=1.0 / 128)
    for bad in ((1.0,), (2.0, 1.0), "ab", (0.0, float("nan"))):
        with pytest.raises(ValueError, match="ref_range"):
            _settings(0.1).with_(ref_range=bad)
    with pytest.raises(ValueError, match="target_rule"):
        _settings(0.1).with_(target_rule="lowest")


def test_a_cold_spring_makes_a_small_step_with_the_target_and_keeps_it_as_an_error_without():
    """From rest a 4 N/m step needs the input raised past half the range before the stiffness moves.
    Without the target the plan's cost sees no gain within its horizon for any small move and the move
    to the band costs more (R) than the kept error (Q over 1.5 s): the plan stays. With it the plan
    goes to the target input."""
    m, x = _cold()
    y0 = m.output(x)
    plain = MPC(m, _settings(0.0), LIMITS).solve(x, 0.0, y0 + 4.0)
    aimed = MPC(m, _settings(0.1), LIMITS).solve(x, 0.0, y0 + 4.0)
    assert plain.success and aimed.success
    assert plain.u_plan[-1] < 0.05  # the step is kept as an error
    u_s = MPC(m, _settings(0.1), LIMITS).problem.steady_target(x, y0 + 4.0)
    assert aimed.u_plan[-1] == pytest.approx(u_s, abs=0.05)  # the plan ends at the target


def test_a_target_needs_the_augmented_models_steady_output_and_a_weight_that_is_a_number():
    with pytest.raises(ValueError, match="y_ss"):
        MPC(StateSpaceModel(PAPER), _settings(0.1), LIMITS)
    with pytest.raises(ValueError, match="target_weight"):
        _settings(-1.0)
    with pytest.raises(ValueError, match="target_weight"):
        _settings(float("nan"))
    m, x = _cold()
    with pytest.raises(ValueError, match="target_weight > 0"):  # no grid without a weight
        MPC(m, _settings(0.0), LIMITS).problem.steady_target(x, 90.0)


def test_on_the_thick_wire_small_steps_from_cold_are_made_not_kept():
    """The closed loop on a rig: the thick wire from cold, a 4 N/m step (paper range 80 -> 84, the
    first level below the cold stiffness). Without the target the EKF-MPC waited at the
    holding input with a 4 N/m error (docs/control_scores.md, "A steady-state target")."""
    from sma_lab.plants.rig import load_rig_params
    from sma_lab.tuning_protocol import KIT_RIGS

    setup = pl.rig_setup(load_rig_params(KIT_RIGS / "thick_wire.json"))
    sc = Scenario(levels=pl.scaled_levels((setup.limits.y_min, setup.limits.y_max), (80.0, 84.0)),
                  step_s=25.0, Ts=setup.preset.thermal.Ts)
    base = {k: kn.default for k, kn in KINDS["closed_loop"].knobs.items()}
    err = {}
    for tw in (0.0, 0.1):
        c = make_controller({**base, "controller": "EKF-MPC", "R": 0.005, "target_weight": tw}, setup)
        steps = run(c, pl.reseeded(setup, 101)(), sc).metrics()["steps"]
        err[tw] = [s["steady_error"] for s in steps]
    assert err[0.0][0] > 3.0  # kept
    assert max(err[0.1]) < 0.5  # made
    assert np.isfinite(err[0.1]).all()


def test_the_rti_solver_shares_the_target():
    from sma_lab.control.rti import RTIMPC

    m, x = _cold()
    y_ref = m.output(x) + 4.0
    u_end = {}
    for tw in (0.0, 0.1):
        rti, u = RTIMPC(m, _settings(tw), LIMITS), 0.0
        for _ in range(5):  # one SQP iteration a sample: a few samples towards the plan
            st = rti.solve(x, u, y_ref)
            assert st.success
            u = st.u
        u_end[tw] = st.u_plan[-1]
    u_s = MPC(m, _settings(0.1), LIMITS).problem.steady_target(x, y_ref)
    assert u_end[0.0] < 0.5 * u_s < u_end[0.1]  # without the target the plan stays far below it


def test_a_solver_built_from_the_problem_alone_takes_its_parameters():
    """MPCProblem.parameters, what every caller of a bare solver passes (the benchmark's naive loop):
    the target's u_target as the last entry, 0 without a target weight; a solve that succeeds."""
    from sma_lab.control.mpc import build_ipopt

    m, x = _cold()
    y_ref = m.output(x) + 4.0
    for tw in (0.0, 0.1):
        mpc = MPC(m, _settings(tw), LIMITS)
        pb, s = mpc.problem, mpc.settings
        p = pb.parameters(x, 0.0, y_ref)
        assert p.shape == (m.nx + 3,)
        assert p[-1] == (pb.steady_target(x, y_ref) if tw else 0.0)
        solver = build_ipopt(pb, s, warm=False)
        sol = solver(x0=np.zeros(pb.nz), p=p, lbx=pb.lbx, ubx=pb.ubx, lbg=pb.lbg, ubg=pb.ubg)
        assert solver.stats()["success"]
        assert np.isfinite(np.asarray(sol["x"])).all()
