"""Observability: Appendix A's matrix, the full-state matrix, rank drops and full rank."""

import numpy as np
import pytest

from sma_lab import observability as ob
from sma_lab.model import StateSpaceModel

MODEL = StateSpaceModel()


def test_operator_matrix_is_appendix_a():
    lam = np.array([[0.5, 1.0, 0.0], [0.5, 1.0, 1.0]])
    p = np.array([1.0, 2.0, 3.0])
    O = ob.operator_observability_matrix(lam, p)
    assert np.allclose(O, [[1, 2, 3], [0.5, 2, 0], [0.25, 2, 0]])


def test_full_matrix_stacks_time_ordered_products():
    rng = np.random.default_rng(0)
    F = rng.normal(size=(2, 3, 3))
    H = rng.normal(size=(2, 3))
    O = ob.observability_matrix(F, H)
    assert np.allclose(O, np.vstack([H, H @ F[0], H @ F[1] @ F[0]]))


def test_operator_profile_agrees_with_the_full_state_jacobians():
    x = ob.trajectory(MODEL, ob.sine_input(60, 0.1, 0.5, 0.5, 2.0))
    lam = ob.retention_rates(ob.jacobians(MODEL, x))
    assert np.allclose(lam[7], MODEL.sgpi.step_derivatives(x[7, 0], x[7, 1:])[1])


def test_constant_elastic_temperature_drops_rank_and_keeps_the_lost_directions():
    # at 60 degC held constant every operator is elastic: lambda ~ 1, columns alike
    x = ob.trajectory(MODEL, np.full(80, ob.hold_input(MODEL, 60.0)), MODEL.initial_state(60.0))
    assert np.allclose(x[:, 0], 60.0)
    po = ob.operator_observability(MODEL, x[20:], window=30)
    assert po.rank.max() <= 3
    assert np.all(po.forgotten > 0.5)  # most of the unobservable directions survive 3 s


def test_cold_saturated_operators_drop_rank_but_are_forgotten():
    # at 20 degC the cooling envelope pins the operators (lambda ~ 0): the window's start is
    # unobservable, but it is also wiped out, so the current state is known from T
    x = ob.trajectory(MODEL, np.full(60, ob.hold_input(MODEL, 20.0)), MODEL.initial_state(20.0))
    po = ob.operator_observability(MODEL, x, window=20)
    assert po.rank.max() < MODEL.n_ops
    assert np.all(po.forgotten < 1e-6)


def test_persistent_excitation_reaches_full_rank_on_a_long_window():
    x = ob.trajectory(MODEL, ob.sine_input(400, 0.1, 0.7, 0.3, 16.0))
    po = ob.operator_observability(MODEL, x[100:], window=60, stride=2)
    ps = ob.state_observability(MODEL, x[100:], window=60, stride=2)
    assert po.rank.max() == MODEL.n_ops
    assert ps.rank.max() == MODEL.nx
    assert np.all(np.isfinite(ps.cond[ps.rank == MODEL.nx]))


def test_empirical_gramian_ranks_like_the_linearisation():
    u = np.full(40, ob.hold_input(MODEL, 60.0))
    W = ob.empirical_gramian(MODEL, MODEL.initial_state(60.0), u)
    s = np.linalg.svd(W, compute_uv=False)
    assert np.allclose(W, W.T)
    assert np.sum(s > 1e-6 * s[0]) <= 3  # T and one or two operator combinations
    ramp = ob.sine_input(200, 0.1, 0.7, 0.3, 16.0)
    x = ob.trajectory(MODEL, ramp)
    W2 = ob.empirical_gramian(MODEL, x[100], ramp[100:])
    s2 = np.linalg.svd(W2, compute_uv=False)
    assert np.sum(s2 > 1e-6 * s2[0]) > np.sum(s > 1e-6 * s[0])


@pytest.mark.parametrize("kw,match", [({"window": 0}, "window"), ({"window": 10**6}, "window"),
                                      ({"rtol": 2.0}, "rtol")])
def test_bad_arguments_rejected(kw, match):
    x = ob.trajectory(MODEL, np.zeros(20))
    with pytest.raises(ValueError, match=match):
        ob.operator_observability(MODEL, x, **kw)


def test_bad_trajectory_and_input_rejected():
    with pytest.raises(ValueError, match="trajectory x"):
        ob.jacobians(MODEL, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="u must be"):
        ob.trajectory(MODEL, [np.nan])
    with pytest.raises(ValueError, match="period"):
        ob.sine_input(10, 0.1, 0.5, 0.5, 0.0)


def test_observability_panel_recomputes_when_a_slider_moves():
    from sma_lab.widgets.estimation import observability_panel

    panel = observability_panel()
    before = panel.data["rank_w"].copy()
    panel.controls["amplitude"].value = 0.0  # constant input: no sweep, no full rank
    assert panel.updates == 2
    assert panel.data["frac_full_w"] == 0.0
    assert not np.array_equal(before, panel.data["rank_w"])
