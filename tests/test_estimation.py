"""The EKF: covariance checks, the nonlinear predict, the record convention, and its accuracy."""

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from sma_lab import estimation as es
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.plants.paper import PaperPlant

MODEL = StateSpaceModel()
NX = MODEL.nx


def _ekf(**kw):
    noise = es.NoiseSpec.paper()
    args = dict(Q=noise.Q, R=noise.R, x0=MODEL.initial_state(), P0=es.default_P0())
    args.update(kw)
    return es.SGPIEKF(MODEL, **args)


# --- covariances are validated where they enter --------------------------------------------------
@pytest.mark.parametrize("name,n", [("Q", NX), ("R", 2), ("P0", NX)])
@pytest.mark.parametrize("kind", ["shape", "nan", "asym", "neg"])
def test_bad_covariance_is_rejected_naming_it(name, n, kind):
    good = np.eye(n)
    bad = {
        "shape": np.eye(n + 1),
        "nan": np.where(np.eye(n) > 0, np.nan, 0.0),
        "asym": good + np.triu(np.ones((n, n)), 1) * 0.1,
        "neg": np.diag(np.r_[-1.0, np.ones(n - 1)]),
    }[kind]
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        _ekf(**{name: bad})


def test_noisespec_rejects_bad_covariances_and_scales():
    with pytest.raises(ValueError, match="R must be positive semi-definite"):
        es.NoiseSpec(np.eye(NX), np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="Q must be a square"):
        es.NoiseSpec(np.ones(NX), np.eye(2))
    with pytest.raises(ValueError, match="scale q"):
        es.NoiseSpec.paper().scaled(q=0)
    with pytest.raises(ValueError, match="measurement noise std"):
        es.NoiseSpec.from_std(0.1, 0.01, -1.0, 0.5)


def test_psd_singular_covariance_is_accepted():
    Q = np.zeros((NX, NX))
    Q[0, 0] = 0.01  # noise on T only: singular but a valid covariance
    kf = _ekf(Q=Q)
    assert np.array_equal(kf.Q, Q)


def test_paper_noise_readings():
    q = es.NoiseSpec.paper_printed()
    assert np.allclose(np.diag(q.Q), np.r_[0.1**2, np.full(11, 0.01**2)])
    assert np.allclose(np.diag(q.R), [0.25**2, 0.25**2])
    assert np.allclose(np.diag(es.NoiseSpec.paper_table3().R), [0.25, 0.25])
    assert np.allclose(q.scaled(q=10).Q, 10 * q.Q)


# --- the filter's mechanics ------------------------------------------------------------------------
def test_ekf_is_a_filterpy_ekf_with_nonlinear_predict_and_jacobian_F():
    kf = _ekf()
    assert isinstance(kf, ExtendedKalmanFilter)
    x = MODEL.initial_state() + np.r_[30.0, np.linspace(0.0, 0.1, 11)]
    kf.x = x.copy()
    P = kf.P.copy()
    kf.predict(0.7)
    assert np.allclose(kf.x, MODEL.step(x, 0.7))  # f(x) + B u, not F x + B u
    F = MODEL.jacobian(x)  # at the prior state
    assert np.allclose(kf.F, F)
    assert np.allclose(kf.P, F @ P @ F.T + kf.Q)


def test_update_matches_the_textbook_equations():
    kf = _ekf()
    x, P = kf.x.copy(), kf.P.copy()
    z = MODEL.h(x) + np.array([0.3, -0.4])
    kf.update(z)
    H, R = MODEL.H, kf.R
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    nu = z - H @ x
    assert np.allclose(kf.innovation, nu)
    assert np.allclose(kf.S, S)
    assert np.allclose(kf.x, x + K @ nu)
    assert np.allclose(kf.P, (np.eye(NX) - K @ H) @ P, atol=1e-10)
    assert kf.nis == pytest.approx(nu @ np.linalg.solve(S, nu))
    assert kf.y_hat == pytest.approx(MODEL.p @ kf.x[1:])


def test_step_is_predict_then_update():
    a, b = _ekf(), _ekf()
    z = np.array([25.0, 81.0])
    xa = a.step(z, 0.4)
    b.predict(0.4)
    b.update(z)
    assert np.allclose(xa, b.x)


@pytest.mark.parametrize("z", [[1.0], [np.nan, 1.0], [1.0, 2.0, 3.0]])
def test_bad_measurement_rejected(z):
    with pytest.raises(ValueError, match="measurement z"):
        _ekf().update(z)


def test_bad_input_and_x0_rejected():
    with pytest.raises(ValueError, match="input u"):
        _ekf().predict(float("nan"))
    with pytest.raises(ValueError, match="x0"):
        _ekf(x0=np.zeros(3))


# --- excitation and truth --------------------------------------------------------------------------
def test_paper_excitation_readings():
    us = es.paper_excitation(time_unit="s")
    uk = es.paper_excitation(time_unit="sample")
    assert us.size == uk.size == 1000
    assert np.all(us[500:] == 0) and np.all(uk[500:] == 0)
    assert us[0] == uk[0] == 0.5
    # seconds: the sine barely moves (0.25 rad); samples: it passes its peak (pi/2 at k = 314)
    assert us[:500].max() == pytest.approx(0.5 * (np.sin(0.005 * 49.9) + 1))
    assert uk[:500].max() == pytest.approx(1.0, abs=1e-5)
    with pytest.raises(ValueError, match="time_unit"):
        es.paper_excitation(time_unit="min")


def test_simulate_truth_is_reproducible_and_follows_the_model():
    u = es.paper_excitation()[:200]
    a = es.simulate_truth(MODEL, u, es.NoiseSpec.paper(), seed=3)
    b = es.simulate_truth(MODEL, u, es.NoiseSpec.paper(), seed=3)
    c = es.simulate_truth(MODEL, u, es.NoiseSpec.paper(), seed=4)
    assert np.array_equal(a.z, b.z) and not np.array_equal(a.z, c.z)
    assert np.allclose(a.x[0], MODEL.initial_state())
    # without process noise the states are the deterministic model's (R must stay positive
    # definite: a noise-free plant, sensors included, is PaperPlant(noise=None))
    quiet = es.NoiseSpec(np.zeros((NX, NX)), np.eye(2) * 0.25)
    d = es.simulate_truth(MODEL, u, quiet, seed=0)
    assert np.allclose(d.x[5], MODEL.step(d.x[4], u[4]))
    exact = PaperPlant(MODEL, noise=None).simulate(u)
    assert np.allclose(exact.x, d.x) and np.allclose(exact.z, exact.x @ MODEL.H.T)


# --- accuracy (the filter beats the raw readings; fewer seeds) ---------------------------------------------
@pytest.mark.parametrize("r_std", [0.25, 0.5])
def test_ekf_beats_the_raw_measurements_and_measured_mse_is_the_noise_variance(r_std):
    u = es.paper_excitation()
    noise = es.NoiseSpec.paper(r_std)
    rows = []
    for seed in range(3):
        rec = es.simulate_truth(MODEL, u, noise, seed=seed)
        rows.append(es.mse_table(MODEL, rec, es.run_ekf(MODEL, rec)))
    mean = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
    assert mean["T_measured"] == pytest.approx(r_std**2, rel=0.1)
    assert mean["y_measured"] == pytest.approx(r_std**2, rel=0.1)
    assert mean["T_estimated"] < mean["T_measured"]
    assert mean["y_estimated"] < mean["y_measured"]


def test_nis_is_consistent_when_the_filter_is_matched():
    rec = es.simulate_truth(MODEL, es.paper_excitation(), es.NoiseSpec.paper(0.5), seed=0)
    run = es.run_ekf(MODEL, rec)
    lo, hi = es.chi2_band(2, rec.t.size)  # innovations are white: mean of N chi2(2) values
    assert lo < run.nis.mean() < hi
    # a filter that believes the sensors 100x better is visibly inconsistent
    bad = es.run_ekf(MODEL, rec, noise=rec.noise.scaled(r=0.01))
    assert bad.nis.mean() > hi


def test_wrong_initial_guess_is_pulled_in():
    rec = es.simulate_truth(MODEL, es.paper_excitation()[:100], es.NoiseSpec.paper(0.5), seed=1)
    run = es.run_ekf(MODEL, rec, x0=MODEL.initial_state(60.0))
    assert abs(run.T_hat[0] - rec.T[0]) < 2.0  # one update with a large P0
    assert np.all(np.abs(run.T_hat[20:] - rec.T[20:]) < 2.0)


def test_chi2_band_brackets_the_mean():
    lo, hi = es.chi2_band(12, 20)
    assert lo < 12 < hi
    lo1, hi1 = es.chi2_band(12, 1)
    assert lo1 < lo and hi1 > hi  # more runs, tighter band


def test_ekf_panel_follows_its_controls():
    from sma_lab.widgets.estimation import ekf_panel

    panel = ekf_panel()
    base = panel.data["mse"]
    assert base["T_measured"] == pytest.approx(0.25, rel=0.15)
    panel.controls["r_std"].value = 1.0
    assert panel.data["mse"]["T_measured"] == pytest.approx(1.0, rel=0.15)
    panel.controls["ratio"].value = 1e-4  # Q_a / 100, R_a x 100: the filter expects huge innovations
    assert panel.data["nis_mean"] < es.chi2_band(2, 1000)[0]


def test_ekf_estimates_depend_on_the_ratio_of_q_and_r_only():
    """Q_a, R_a and P0 scaled together: the same gain, the same estimates; P and NIS scale."""
    rec = es.simulate_truth(MODEL, es.paper_excitation()[:300], es.NoiseSpec.paper(0.5), seed=4)
    runs = {c: es.run_ekf(MODEL, rec, noise=rec.noise.scaled(q=c, r=c), P0=c * es.default_P0())
            for c in (0.01, 1.0, 100.0)}
    for c, run in runs.items():
        np.testing.assert_allclose(run.x_hat, runs[1.0].x_hat, rtol=0, atol=1e-8)
        np.testing.assert_allclose(run.P, c * runs[1.0].P, rtol=1e-6, atol=1e-14)
        np.testing.assert_allclose(run.nis, runs[1.0].nis / c, rtol=1e-6)
    from sma_lab.widgets.estimation import ekf_panel_data

    a, b = ekf_panel_data(ratio=10.0), ekf_panel_data(ratio=1.0)
    assert a["mse"]["y_estimated"] != b["mse"]["y_estimated"]
    with pytest.raises(ValueError, match="ratio"):
        ekf_panel_data(ratio=0.0)


def test_scalar_steady_state_is_the_riccati_fixed_point():
    a, q, r = 0.9398, 0.01, 0.25
    P = es.scalar_steady_state(a, q, r)
    prior = a * a * P + q
    assert P == pytest.approx(prior * r / (prior + r))
    assert es.scalar_steady_state(a, 10 * q, r) > P  # more process noise, less filtering
    with pytest.raises(ValueError, match="r > 0"):
        es.scalar_steady_state(a, q, 0.0)


def test_ukf_runs_on_the_same_record_and_beats_the_sensors():
    rec = es.simulate_truth(MODEL, es.paper_excitation()[:300], es.NoiseSpec.paper(0.5), seed=2)
    m = es.mse_table(MODEL, rec, es.run_ukf(MODEL, rec))
    assert m["T_estimated"] < m["T_measured"] and m["y_estimated"] < m["y_measured"]


def test_nees_is_the_normalised_error_of_each_sample():
    rec = es.simulate_truth(MODEL, es.paper_excitation()[:50], es.NoiseSpec.paper(0.5), seed=5)
    run = es.run_ekf(MODEL, rec)
    k = 37
    e = rec.x[k] - run.x_hat[k]
    assert run.nees[k] == pytest.approx(e @ np.linalg.solve(run.P[k], e))
