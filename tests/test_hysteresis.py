"""GPI / SGPI: the paper's check values, the contract's API and the analytic derivatives."""

import numpy as np
import pytest

from sma_lab.models.hysteresis import GPI, SGPI, smax, smin, thresholds, triangle_loop
from sma_lab.params import PAPER

W0_PRINTED = np.array([0.8675, 0.8423, 0.8171, 0.7919, 0.7667, 0.7415, 0.7163, 0.6911, 0.6659,
                       0.6407, 0.6156])


def test_initial_state_matches_the_printed_w0():
    w0 = SGPI(PAPER.hysteresis).initial_state(20.0)
    # printed to 4 decimals; the last printed value (0.6156) is 0.61552 from the formulas, so the
    # comparison allows one unit of the 4th decimal
    np.testing.assert_allclose(w0, W0_PRINTED, atol=1e-4)
    assert np.abs(w0 - W0_PRINTED)[:-1].max() < 5e-5


def test_printed_w0_needs_r1_equal_zero():
    r = thresholds(PAPER.hysteresis.c, 11)
    assert r[0] == 0.0 and r[1] == pytest.approx(PAPER.hysteresis.c)


def test_y0_is_80_617():
    m = SGPI(PAPER.hysteresis, 11, 1e-3)
    assert m.output(m.initial_state(20.0)) == pytest.approx(80.617, abs=0.005)


def test_full_loop_spans_80p6_to_153p3():
    y = SGPI(PAPER.hysteresis, 11, 1e-3).simulate(triangle_loop(20, 110, 500))
    assert y.min() == pytest.approx(80.6, abs=0.05)
    assert y.max() == pytest.approx(153.3, abs=0.1)
    # the exact GPI peaks lower: the SGPI's surplus is the bias accumulated per step
    yg = GPI(PAPER.hysteresis).simulate(triangle_loop(20, 110, 500))
    assert yg.max() == pytest.approx(152.31, abs=0.01)


def test_simulate_follows_the_contract():
    m = SGPI(PAPER.hysteresis)
    T = np.array([20.0, 40.0, 70.0, 90.0, 60.0])
    y = m.simulate(T)
    w = m.initial_state(T[0])
    assert y[0] == pytest.approx(m.output(w))
    for k in range(1, T.size):
        w = m.step(T[k], w)
        assert y[k] == pytest.approx(m.output(w))


def test_heating_raises_stiffness_and_cooling_lags_behind():
    m = GPI(PAPER.hysteresis)
    T = triangle_loop(20, 110, 200)
    y = m.simulate(T)
    up, down = y[:200], y[199:][::-1]
    assert up[-1] > up[0] + 60
    # hysteresis: at the same temperature the cooling branch is stiffer than the heating one
    assert np.all(down[50:150] >= up[50:150] - 1e-9) and np.max(down - up) > 10


def test_batched_stack_equals_single_runs():
    rng = np.random.default_rng(1)
    theta = PAPER.hysteresis.to_array() * (1 + 0.05 * rng.standard_normal((4, 11)))
    theta[:, 8] = np.abs(theta[:, 8])
    T = triangle_loop(20, 100, 60)
    yb = SGPI(theta).simulate(T)
    assert yb.shape == (4, T.size)
    for i in range(4):
        np.testing.assert_allclose(yb[i], SGPI(theta[i]).simulate(T), rtol=1e-13)


def test_step_derivatives_match_finite_differences():
    m = SGPI(PAPER.hysteresis, eps=1e-2)
    rng = np.random.default_rng(2)
    for _ in range(20):
        T = rng.uniform(20, 110)
        w = m.initial_state(rng.uniform(20, 110)) + rng.normal(0, 0.2, 11)
        dT, lam = m.step_derivatives(T, w)
        h = 1e-6
        fd_T = (m.step(T + h, w) - m.step(T - h, w)) / (2 * h)
        np.testing.assert_allclose(dT, fd_T, rtol=1e-6, atol=1e-9)
        for i in range(11):
            e = np.zeros(11)
            e[i] = h
            fd = (m.step(T, w + e)[i] - m.step(T, w - e)[i]) / (2 * h)
            assert lam[i] == pytest.approx(fd, rel=1e-6, abs=1e-9)
        assert np.all((lam > 0) & (lam < 1))


def test_smooth_max_min_are_within_half_eps():
    a, b = np.array([1.0, 0.0, -2.0]), np.array([1.0, 0.5, 3.0])
    assert np.all(smax(a, b, 1e-2) >= np.maximum(a, b))
    assert np.all(smax(a, b, 1e-2) - np.maximum(a, b) <= 5e-3 + 1e-15)
    assert np.all(smin(a, b, 1e-2) <= np.minimum(a, b))
    assert smax(1.0, 1.0, 1e-2) == pytest.approx(1.005)  # the 1/2 the extracted text drops


@pytest.mark.parametrize("eps", [0.0, -1e-3, float("nan")])
def test_sgpi_rejects_bad_eps(eps):
    with pytest.raises(ValueError, match="eps"):
        SGPI(PAPER.hysteresis, eps=eps)


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="n_ops"):
        GPI(PAPER.hysteresis, n_ops=0)
    with pytest.raises(ValueError, match="shape"):
        GPI(np.ones(7))
    with pytest.raises(ValueError, match="NaN"):
        SGPI(PAPER.hysteresis).simulate(np.array([20.0, np.nan]))
    with pytest.raises(ValueError, match="1-D"):
        SGPI(PAPER.hysteresis).simulate(np.ones((2, 2)))


# --- the compiled loops (sma_lab.models._compiled, the `fast` extra) ----------------------------
def _without_compiled(monkeypatch, fn):
    from sma_lab.models import _compiled

    with monkeypatch.context() as m:
        m.setattr(_compiled, "_kernels", lambda: None)
        assert not _compiled.available()
        return fn()


@pytest.mark.parametrize("eps", [None, 1e-3, 0.05])
@pytest.mark.parametrize("batched", [False, True])
@pytest.mark.parametrize("from_w0", [False, True])
def test_the_compiled_simulation_gives_the_numpy_loops_numbers_to_the_last_bit(monkeypatch, eps, batched,
                                                                                from_w0):
    pytest.importorskip("numba")
    from sma_lab.models import _compiled
    from sma_lab.models.hysteresis import temperature_path

    assert _compiled.available()
    rng = np.random.default_rng(3)
    theta = PAPER.hysteresis.to_array() * (1 + 0.05 * rng.standard_normal((6, 11)))
    params = theta if batched else theta[0]
    model = GPI(params, 11) if eps is None else SGPI(params, 11, eps)
    T = temperature_path([20, 110, 50, 90, 60, 80, 20], 0.3)
    w0 = model.initial_state(45.0) if from_w0 else None
    fast = model.simulate(T, w0=w0, return_states=True)
    ref = _without_compiled(monkeypatch, lambda: model.simulate(T, w0=w0, return_states=True))
    for a, b in zip(fast, ref, strict=True):
        assert a.shape == b.shape and np.array_equal(a, b)


def test_the_compiled_sensitivities_give_the_numpy_loops_numbers_to_the_last_bit(monkeypatch):
    pytest.importorskip("numba")
    from sma_lab.identify.refine import sgpi_sensitivity
    from sma_lab.models.hysteresis import temperature_path

    T = temperature_path([20, 110, 50, 90, 60, 80, 20], 0.3)
    fast = sgpi_sensitivity(PAPER.hysteresis, T)
    ref = _without_compiled(monkeypatch, lambda: sgpi_sensitivity(PAPER.hysteresis, T))
    assert all(np.array_equal(a, b) for a, b in zip(fast, ref, strict=True))
