"""The offset-free EKF-MPC: the augmented model (one definition, numpy = CasADi, Jacobian), the
disturbance estimate, the normalised cost and the steady error under model mismatch."""

import itertools
from dataclasses import replace

import numpy as np
import pytest

from sma_lab import pipeline, sweep
from sma_lab.control.ekf_mpc import EKFMPC
from sma_lab.control.mpc import MPC, MPCSettings
from sma_lab.estimation import SGPIEKF, NoiseSpec
from sma_lab.estimation.ekf import augment_noise, augmented_P0
from sma_lab.loop import Scenario, run
from sma_lab.models.augmented import AugmentedModel
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.params import PAPER
from sma_lab.plants.base import PlantLimits, SensorSpec
from sma_lab.plants.paper import PaperPlant

COMBOS = list(itertools.product(("both", "output", "input", "none"), (0.0, 0.3),
                                ("current", "next", "sensor")))


def _state(m):
    x = m.initial_state()
    x[0] = 57.0
    x[1:m.n_base] += 0.02 * np.arange(m.n_ops)
    if m.i_tc is not None:
        x[m.i_tc] = 52.0
    for i in (m.i_dT, m.i_dy):
        if i is not None:
            x[i] = 0.7
    return x


@pytest.mark.parametrize("dist,lag,drive", COMBOS)
def test_numpy_and_casadi_steps_agree_and_jacobian_matches_finite_differences(dist, lag, drive):
    m = AugmentedModel(PAPER, dist, lag, drive)
    cm = m.casadi()
    x, u = _state(m), 0.37
    assert np.max(np.abs(m.step(x, u) - np.asarray(cm.F(x, u)).ravel())) < 1e-12
    assert abs(m.output(x) - float(cm.y(x))) < 1e-12
    assert abs(m.steady_output(x, u) - float(cm.y_ss(x, u))) < 1e-12
    h = 1e-6
    E = np.eye(m.nx)
    J_fd = np.column_stack([(m.step(x + h * E[i], u) - m.step(x - h * E[i], u)) / (2 * h)
                            for i in range(m.nx)])
    assert np.max(np.abs(m.jacobian(x, u) - J_fd)) < 1e-6
    # the disturbance is a random walk; the lag state does not feed back into T or w
    for i in (m.i_dT, m.i_dy):
        if i is not None:
            assert m.step(x, u)[i] == x[i]


def test_without_augmentation_it_is_the_papers_model():
    base, m = StateSpaceModel(PAPER), AugmentedModel(PAPER, "none", 0.0, "current")
    x = _state(m)
    assert m.nx == base.nx
    np.testing.assert_allclose(m.step(x, 0.6), base.step(x, 0.6), atol=1e-13)
    np.testing.assert_allclose(m.jacobian(x, 0.6), base.jacobian(x), atol=1e-12)
    np.testing.assert_array_equal(m.H, base.H)


def test_the_tail_without_a_disturbance_model_is_refused_with_the_knobs_named():
    noise = pipeline.paper_setup().noise
    with pytest.raises(ValueError, match="tail_tau = 3 needs a disturbance model"):
        EKFMPC(StateSpaceModel(PAPER), noise, MPCSettings(tail_tau=3.0), disturbance="none")
    # with a disturbance (the augmented model) the same settings build
    c = EKFMPC(StateSpaceModel(PAPER), noise, MPCSettings(tail_tau=3.0), disturbance="output")
    assert c.model.nx == 13  # the paper's 12 states and d_y


def test_next_drive_moves_the_operators_with_the_same_samples_temperature():
    m = AugmentedModel(PAPER, "none", 0.0, "next")
    x = m.initial_state()
    x1 = m.step(x, 1.0)
    # T(k+1) drives w(k+1): the operators see this sample's heating at once
    np.testing.assert_allclose(x1[1:], m.sgpi.step(x1[0], x[1:]), atol=1e-14)


def test_the_lag_state_follows_the_temperature_with_the_sensors_time_constant():
    m = AugmentedModel(PAPER, "none", 0.5, "current")
    x = m.initial_state()
    x[0] = 80.0  # the spring hot, the junction still at 20 degC, no heating: T decays, T_tc rises
    xs = [x]
    for _ in range(30):
        xs.append(m.step(xs[-1], 0.0))
    T, Ttc = np.array(xs)[:, 0], np.array(xs)[:, m.i_tc]
    assert Ttc[1] < T[1] and np.argmax(Ttc) > 0 and abs(Ttc[-1] - T[-1]) < 0.2 * abs(Ttc[0] - T[0])


def test_the_filter_estimates_a_constant_output_offset():
    m = AugmentedModel(PAPER, "output", 0.0, "current")
    noise = augment_noise(NoiseSpec.paper(), m, q_d=0.2)
    ekf = SGPIEKF(m, noise.Q, noise.R, m.initial_state(), augmented_P0(m))
    truth, plant_model = StateSpaceModel(PAPER).initial_state(), StateSpaceModel(PAPER)
    rng = np.random.default_rng(1)
    for k in range(300):
        u = 0.5 * (1 + np.sin(0.05 * k))
        truth = plant_model.step(truth, u)
        z = plant_model.H @ truth + np.array([0.0, 3.0]) + 0.25 * rng.standard_normal(2)
        ekf.step(z, u)
    assert abs(ekf.x[m.i_dy] - 3.0) < 0.6


def test_normalised_weights_are_raw_weights_divided_by_the_ranges():
    limits = PlantLimits(u_max=1.0).with_output_range(80.0, 150.0)
    model = StateSpaceModel(PAPER)
    norm = MPC(model, MPCSettings(Np=8, Nc=3, Q=2.0, R=0.05, weights="normalised"), limits)
    raw = MPC(model, MPCSettings(Np=8, Nc=3, Q=2.0 / 70.0**2, R=0.05, weights="raw"), limits)
    x = model.initial_state()
    a, b = norm.solve(x, 0.2, 110.0), raw.solve(x, 0.2, 110.0)
    assert a.success and b.success
    assert abs(a.u - b.u) < 1e-5
    assert norm.settings.y_span == 70.0 and norm.settings.u_span == 1.0
    with pytest.raises(ValueError, match="normalised"):
        MPC(model, MPCSettings(weights="normalised"), PlantLimits(u_max=1.0))
    with pytest.raises(ValueError, match="weights"):
        MPCSettings(weights="scaled")


def _mismatch_run(disturbance):
    """Noise-free paper plant; the controller's model heats 15 % less strongly (b_c) than the plant."""
    plant = PaperPlant(PAPER, noise=None)
    wrong = PAPER.with_(thermal=replace(PAPER.thermal, b_c=0.85 * PAPER.thermal.b_c))
    limits = plant.limits.with_output_range(80.6, 153.3)
    ctrl = EKFMPC(StateSpaceModel(wrong), NoiseSpec.paper(), MPCSettings(Np=10, Nc=3, Q=1.0, R=0.01,
                                                                           weights="normalised"),
                  limits, disturbance=disturbance)
    rec = run(ctrl, plant, Scenario(levels=(80.0, 120.0), step_s=25.0, Ts=plant.Ts))
    return rec, rec.metrics()["steps"][0]


def test_one_disturbance_per_measured_output_removes_the_steady_error_of_a_model_mismatch():
    rec_d, both = _mismatch_run("both")
    _, none = _mismatch_run("none")
    _, output_only = _mismatch_run("output")
    assert both["settled"] and both["steady_error"] < 0.3
    assert np.all(rec_d.info["success"])
    # without a disturbance the thermal error stays in the loop; with d_y alone the temperature
    # channel keeps a persistent innovation and the estimate is biased (module ekf_mpc)
    assert none["steady_error"] > 3 * both["steady_error"]
    assert output_only["steady_error"] > 3 * both["steady_error"]
    assert abs(rec_d.info["dT_hat"][-1]) > 0.1  # the heating-gain error shows up as d_T


def test_ekfmpc_switches_and_refusals():
    model = StateSpaceModel(PAPER)
    c = EKFMPC(model, NoiseSpec.paper(), disturbance="none")
    assert c.model is model  # the paper's EKF-MPC, unchanged
    c = EKFMPC(model, NoiseSpec.paper(), sensors=SensorSpec(0.2, 0.1, 0.2), disturbance="input")
    assert c.model.nx == model.nx + 2 and c.model.i_tc is not None
    with pytest.raises(ValueError, match="disturbance"):
        EKFMPC(model, NoiseSpec.paper(), disturbance="all")
    with pytest.raises(ValueError, match="plain"):
        EKFMPC(AugmentedModel(PAPER), NoiseSpec.paper())
    with pytest.raises(ValueError, match="Nc must be <= Np"):
        MPCSettings(Np=3, Nc=5)


def test_sweep_knob_defaults_are_the_pipelines():
    s = pipeline.MPC_SETTINGS
    d = sweep.MPC_KNOB_DEFAULTS
    assert (d["Np"], d["Nc"], d["Q"], d["R"], d["tail_tau"]) == (s.Np, s.Nc, s.Q, s.R, s.tail_tau)
    assert d["Q_terminal"] == s.Q_terminal
    assert (d["target_weight"], d["target_rule"]) == (s.target_weight, s.target_rule)
    assert (d["hold_weight"], d["input_weight"], d["move_l1"], d["tol"]) == (s.hold_weight, s.input_weight,
                                                                             s.move_l1, s.tol)
    assert s.weights == "normalised"
    assert d["disturbance"] == pipeline.MPC_DISTURBANCE and d["q_d"] == pipeline.MPC_Q_D


def test_steady_output_is_where_holding_the_input_leads():
    m = AugmentedModel(PAPER, "none", 0.0, "next")
    x = m.initial_state()
    for _ in range(600):  # hold u = 0.6 for 60 s: the thermal transient is long over
        x = m.step(x, 0.6)
    # (within the smoothed operators' slow drift over the 600 held samples, NOTES section 3)
    assert abs(m.output(x) - m.steady_output(m.initial_state(), 0.6)) < 2.5


def _inside_the_loop():
    """A state held inside the hysteresis loop: heated to ~75 degC, cooled a little, at rest."""
    m = StateSpaceModel(PAPER)
    x = m.initial_state()
    for _ in range(100):
        x = m.step(x, 0.65)
    for _ in range(100):
        x = m.step(x, 0.5)
    return m, x


def test_start_candidates_see_across_the_hysteresis_dead_zone():
    m, x = _inside_the_loop()
    limits = PlantLimits(u_max=1.0).with_output_range(80.6, 153.3)
    y_now = m.output(x)
    s = MPCSettings(Np=15, Nc=3, Q=1.0, R=0.01, weights="normalised")
    with_c = MPC(m, s, limits).solve(x, 0.5, y_now + 20.0)
    without = MPC(m, s.with_(start_candidates=False), limits).solve(x, 0.5, y_now + 20.0)
    assert with_c.success and without.success
    # from "hold" the gradient is ~0 (the operators sit between their envelopes); a candidate
    # plan that heats finds the way up at once
    assert with_c.u - 0.5 > 0.2 and with_c.u - 0.5 > 2 * (without.u - 0.5)


def test_terminal_weight_needs_the_steady_output():
    m = AugmentedModel(PAPER, "output", 0.0, "current")
    limits = PlantLimits(u_max=1.0).with_output_range(80.6, 153.3)
    s = MPCSettings(Np=4, Nc=1, Q=1.0, R=0.01, weights="normalised")
    x = m.initial_state()
    short = MPC(m, s, limits).solve(x, 0.3, 120.0)
    term = MPC(m, s.with_(Q_terminal=5.0), limits).solve(x, 0.3, 120.0)
    assert short.success and term.success
    # a 0.4 s horizon barely sees the heating; the terminal term sees where the held input leads
    assert term.u != pytest.approx(short.u, abs=1e-3)
    # held on the plant (noise-free, 60 s), the terminal term's input ends near the reference, the
    # short horizon's far below it
    def held(u):
        plant = PaperPlant(PAPER, noise=None)
        plant.reset()
        for _ in range(600):
            plant.step(u)
        return plant.true_state().y

    assert held(term.u) == pytest.approx(120.0, abs=3.0) and held(short.u) < 100.0


def test_rig_filter_uses_the_sensors_noise_when_a_disturbance_carries_the_model_error():
    noise = NoiseSpec.from_std(0.1, 0.01, 0.8, 3.0)  # identification residuals: model error as "noise"
    limits = PlantLimits(u_max=1.0).with_output_range(80.0, 150.0)
    setup = pipeline.Setup("rig", lambda: None, PAPER, noise, limits, SensorSpec(0.2, 0.11, 0.2),
                           (80.0, 90.0), "test")
    r = pipeline.mpc_noise(setup, "output")
    np.testing.assert_allclose(np.sqrt(np.diag(r.R)), [0.2, 0.11])
    np.testing.assert_array_equal(r.Q, noise.Q)
    assert pipeline.mpc_noise(setup, "none") is noise
    kw = pipeline.mpc_defaults(setup)
    assert kw["drive"] == "next" and kw["q_w_scale"] == pipeline.MPC_Q_W_SCALE_RIG
    c = pipeline.make_ekf_mpc(setup)
    assert c.model.i_tc is not None and c.model.i_dy is not None and c.model.drive == "next"
    assert c.noise.R[1, 1] == pytest.approx(0.11 ** 2)


def test_the_rigs_sgpi_is_fitted_against_the_springs_temperature_and_holds_at_any_heating_rate():
    # The identification heats at full current, where the thermocouple lags the spring by degrees;
    # the staircase holds, where it does not lag at all. An SGPI fitted against the reading learns
    # the fast heating's shifted branch (the hold at u = 0.5 from the cold state: 103.6 N/m predicted,
    # 82.7 true); fitted against the reconstructed spring temperature it predicts holds it never saw.
    from sma_lab.models.hysteresis import model_for
    from sma_lab.plants.rig import hold_experiment

    ident = pipeline.identify_rig()
    rec = ident.record
    from sma_lab.models import thermal

    T_hat = pipeline.spring_temperature(rec, thermal.resample(ident.preset.thermal, rec.Ts))
    assert np.sqrt(np.mean((T_hat - rec.truth["T_degC"]) ** 2)) < 0.3  # the reconstruction [degC]
    assert np.sqrt(np.mean((rec.temperature_degC - rec.truth["T_degC"]) ** 2)) > 1.0  # the lag it removes
    held = hold_experiment(seed=5)
    start, k = held.meta["holds_start"], held.truth["k_N_per_m"]
    p = ident.preset
    y = model_for(p.hysteresis, p.n_ops, p.eps).simulate(held.truth["T_degC"])
    assert np.sqrt(np.mean((y[start:] - k[start:]) ** 2)) < 5.0  # a fit against the reading: 10.9 N/m
    assert pipeline.mpc_defaults(pipeline.rig_setup())["drive"] == "next"


def test_the_filters_operator_noise_is_a_sweep_knob_that_reaches_the_filter():
    """q_w_scale: a factor on the operators' process noise std in the EKF-MPC's filter (unset: the
    pipeline's, 1 in paper mode, MPC_Q_W_SCALE_RIG on a rig); the disturbance state keeps its own."""
    from sma_lab.sweep.points import _resolve

    kind = sweep.KINDS["closed_loop"]
    setup = pipeline.paper_setup()
    point = {"plant": "paper", "controller": "EKF-MPC"}
    unset = sweep.make_controller(_resolve(kind, point, "t", set()), setup)
    ctrl = sweep.make_controller(_resolve(kind, {**point, "q_w_scale": 0.3}, "t", set()), setup)
    assert unset.q_w_scale == 1.0 and ctrl.q_w_scale == 0.3
    n = 1 + setup.preset.n_ops  # T and the operators; the disturbance states follow
    np.testing.assert_allclose(ctrl.ekf.Q[1:n, 1:n], 0.09 * unset.ekf.Q[1:n, 1:n])
    np.testing.assert_allclose(ctrl.ekf.Q[0, 0], unset.ekf.Q[0, 0])
    np.testing.assert_allclose(ctrl.ekf.Q[n:, n:], unset.ekf.Q[n:, n:])
    with pytest.raises(ValueError, match="q_w_scale"):
        _resolve(kind, {**point, "q_w_scale": -1.0}, "t", set())


def test_the_solvers_tolerance_is_a_sweep_knob_that_reaches_ipopt():
    """tol: IPOPT's stopping tolerance on the normalised cost (MPCSettings.tol; unset: 1e-6). On the
    normalised cost a tolerance of 1e-6 stops most warm-started solves after one iteration; the
    knob lets a sweep pose the same MPC solved to the end (docs/control_scores.md)."""
    from sma_lab.sweep.points import _resolve

    kind = sweep.KINDS["closed_loop"]
    setup = pipeline.paper_setup()
    point = {"plant": "paper", "controller": "EKF-MPC"}
    unset = sweep.make_controller(_resolve(kind, point, "t", set()), setup)
    tight = sweep.make_controller(_resolve(kind, {**point, "tol": 1e-10}, "t", set()), setup)
    assert unset.settings.tol == pipeline.MPC_SETTINGS.tol and tight.settings.tol == 1e-10
    x, y = unset.model.initial_state(), 85.0  # a step from rest: the plan must move
    loose_step = unset.mpc.solve(x, 0.0, y)
    tight_step = tight.mpc.solve(x, 0.0, y)
    assert loose_step.success and tight_step.success
    assert tight_step.iterations > loose_step.iterations  # IPOPT was told the tighter tolerance
    with pytest.raises(ValueError, match="tol"):
        _resolve(kind, {**point, "tol": 0.0}, "t", set())
