"""The virtual rig: physics, sensors, supply, determinism, validation and the identification run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sma_lab.models import thermal
from sma_lab.plants.rig import (
    DEFAULT_RIG,
    LiangRogers,
    Rig,
    RigParams,
    hold_experiment,
    identification_experiment,
    stiffness_eq16,
)

QUIET = DEFAULT_RIG.with_(tc_noise=0.0, tc_lag=0.0, laser_noise=0.0, laser_res=0.0)


def _run(rig, currents):
    return [rig.step(i) for i in currents]


# --- determinism ---------------------------------------------------------------------------------
def test_same_seed_gives_identical_readings_and_other_seed_differs():
    currents = np.r_[np.ones(30), np.zeros(30)]
    a, b, c = (_run(Rig(seed=s), currents) for s in (3, 3, 4))
    assert a == b
    assert [r.T_meas for r in a] != [r.T_meas for r in c]


def test_reset_restarts_time_state_and_noise():
    rig = Rig(seed=1)
    first = _run(rig, [1.0] * 10)
    r0 = rig.reset()
    assert r0.t == 0.0 and rig.t == 0.0 and rig.true_state().T == DEFAULT_RIG.T_amb
    assert _run(rig, [1.0] * 10) == first


def test_reset_with_a_new_seed_changes_the_noise_and_sticks():
    rig = Rig(seed=1)
    first = _run(rig, [0.0] * 5)
    rig.reset(seed=2)
    second = _run(rig, [0.0] * 5)
    assert second != first and second == _run(Rig(seed=2), [0.0] * 5)
    rig.reset()
    assert _run(rig, [0.0] * 5) == second
    with pytest.raises(ValueError, match="seed"):
        rig.reset(seed=-1)
    with pytest.raises(ValueError, match="T0"):
        rig.reset(T0=float("nan"))


def test_identification_experiment_is_seeded():
    a, b = identification_experiment(seed=5), identification_experiment(seed=5)
    c = identification_experiment(seed=6)
    for name in ("time_s", "current_A", "temperature_degC", "length_m", "stiffness_N_per_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert not np.array_equal(a.temperature_degC, c.temperature_degC)


# --- defaults: stiffness range and transformation temperatures --------------------------------
def test_default_stiffness_range_is_the_papers():
    k_M, k_A = DEFAULT_RIG.k_range
    assert 78 < k_M < 84 and 145 < k_A < 158  # the paper's loop spans about [80.6, 153.3] N/m
    # k = G d^4 / (8 D^3 N) with G mixed by the martensite fraction
    p = DEFAULT_RIG
    assert DEFAULT_RIG.spring_rate(0.5) == pytest.approx(0.5 * (k_M + k_A), rel=1e-12)
    assert k_A == pytest.approx(p.G_A * p.d_wire**4 / (8 * p.D_coil**3 * p.n_coils), rel=1e-12)


def test_default_transformation_temperatures_and_major_branches():
    t = DEFAULT_RIG.transformation_temperatures()
    assert t["A_s"] == 60.0 and t["A_f"] == 80.0
    assert t["M_f"] < t["M_s"] < t["A_s"]
    lr = LiangRogers(**{k: t[k] for k in ("A_s", "A_f", "M_s", "M_f")}, T0=20.0)
    heat = {T: lr.update(T) for T in np.arange(20.0, 90.01, 0.5)}
    assert heat[59.5] == 1.0 and heat[80.0] == 0.0
    assert heat[70.0] == pytest.approx(0.5, abs=1e-12)  # cosine law: half-way at the band's middle
    cool = {T: lr.update(T) for T in np.arange(90.0, 19.99, -0.5)}
    assert cool[56.0] == 0.0 and cool[40.0] == 1.0
    assert cool[47.5] == pytest.approx(0.5, abs=1e-12)


def test_identification_run_covers_the_full_major_loop():
    rec = identification_experiment(Ts=0.05)
    xi, y = rec.truth["xi"], rec.stiffness_N_per_m
    assert xi[0] == 1.0 and xi.min() == 0.0 and xi[-1] == 1.0
    assert y[:5].mean() < 85 and y.max() > 148 and y[-5:].mean() < 85
    # the measured criterion: switched off when the thermocouple first read A_f
    on = rec.current_A > 0
    last_on = np.flatnonzero(on)[-1]
    assert rec.temperature_degC[last_on] < 80.0 <= rec.temperature_degC[last_on + 1]
    assert rec.truth["T_degC"][last_on + 1] > 80.0  # the lag means the spring is past A_f already
    assert rec.temperature_degC[-1] <= DEFAULT_RIG.T_amb + 1.0
    assert 50 < len(rec) < 3000


def test_stress_shift_moves_the_transformation_temperatures():
    p = DEFAULT_RIG.with_(C_A=10.0, C_M=8.0)
    tau = p.shear_stress_MPa
    assert tau == pytest.approx(8 * p.m_load * p.g * p.D_coil / (math.pi * p.d_wire**3) / 1e6)
    t = p.transformation_temperatures()
    assert t["A_s"] == pytest.approx(60.0 + tau / 10.0) and t["M_f"] == pytest.approx(40.0 + tau / 8.0)
    # a heavier load raises them further
    assert p.with_(m_load=0.5).transformation_temperatures()["A_f"] > t["A_f"]


# --- partial transformations ------------------------------------------------------------------
def _major(lr, T):
    """(lower, upper) martensite fraction of the major loop at T: cooling and heating branch."""
    return 1.0 - lr.h_M(T), lr.f_A(T)


@pytest.mark.parametrize("turns", [
    [20, 70, 50, 75, 45, 90, 20], [20, 95, 50, 66, 30], [20, 72, 48, 72, 48, 20],
    [20, 70, 65, 75, 62, 78, 20],  # reversals inside the heating band
    [20, 95, 47.5, 52, 42, 50, 20],  # reversals inside the cooling band
])
def test_minor_loops_stay_inside_the_major_loop(turns):
    lr = LiangRogers(60.0, 80.0, 55.0, 40.0, T0=turns[0])
    inside_strictly = False
    prev = lr.xi
    for a, b in zip(turns[:-1], turns[1:], strict=True):
        for T in np.linspace(a, b, 200)[1:]:
            xi = lr.update(T)
            lo, hi = _major(lr, T)
            assert lo - 1e-12 <= xi <= hi + 1e-12, (T, xi, lo, hi)
            assert abs(xi - prev) < 0.05  # continuous: no jump when the direction reverses
            prev = xi
            inside_strictly |= lo + 1e-3 < xi < hi - 1e-3
    assert inside_strictly  # a partial reversal leaves the major branches


def test_partial_heating_remembers_the_fraction_at_reversal():
    lr = LiangRogers(60.0, 80.0, 55.0, 40.0, T0=20.0)
    for T in np.linspace(20, 70, 100):
        lr.update(T)
    assert lr.xi == pytest.approx(0.5)
    for T in np.linspace(70, 56, 50):  # cooling above M_s: no martensite forms
        lr.update(T)
    assert lr.xi == pytest.approx(0.5)
    for T in np.linspace(56, 70, 50):  # reheating below the reversal: the scaled law from xi = 0.5
        lr.update(T)
    assert lr.xi == pytest.approx(0.5 * lr.f_A(70.0) / lr.f_A(56.0))
    assert lr.xi < 0.5  # it transforms further on reheating, not back onto the virgin branch


@pytest.mark.parametrize("path, T_r", [([20, 70, 65], 65.0), ([20, 95, 47.5, 50], 50.0)])
def test_reversal_inside_a_band_rescales_the_law_from_the_reversal_point(path, T_r):
    lr = LiangRogers(60.0, 80.0, 55.0, 40.0, T0=20.0)
    for a, b in zip(path[:-1], path[1:], strict=True):
        for T in np.linspace(a, b, 100)[1:]:
            lr.update(T)
    xi_r = lr.xi
    assert 0.3 < xi_r < 0.7
    heating = path[-1] < path[-2]  # the next move reverses the last one
    T_next = T_r + (1e-4 if heating else -1e-4)
    assert lr.update(T_next) == pytest.approx(xi_r, abs=1e-4)  # continuous at the reversal
    T_far = T_r + (5.0 if heating else -5.0)
    expected = (xi_r * lr.f_A(T_far) / lr.f_A(T_r) if heating
                else 1 - (1 - xi_r) * lr.h_M(T_far) / lr.h_M(T_r))
    assert lr.update(T_far) == pytest.approx(expected, rel=1e-12)


def test_rig_minor_loop_from_partial_heating_stays_inside():
    rig = Rig(QUIET, Ts=0.05)
    states = []
    for current in [1.0] * 28 + [0.0] * 10 + [1.0] * 8 + [0.0] * 200:
        rig.step(current)
        states.append(rig.true_state())
    assert 0.05 < min(s.xi for s in states[:30]) < 0.95  # the first heating stopped mid-band
    lr = rig._lr
    for s in states:
        lo, hi = _major(lr, s.T)
        assert lo - 1e-9 <= s.xi <= hi + 1e-9


# --- supply, thermal model and sensors --------------------------------------------------------
def test_input_is_clipped_to_the_supply_limit():
    rig = Rig(QUIET.with_(I_max=0.8), Ts=0.5)
    assert rig.limits.u_max == pytest.approx(0.64) and rig.limits.u_min == 0.0
    r = rig.step(5.0)
    assert r.current_A == 0.8
    for _ in range(60):
        rig.step(5.0)
    T_ss = DEFAULT_RIG.T_amb - DEFAULT_RIG.heating_gain * 0.8**2 / DEFAULT_RIG.thermal_pole
    assert rig.true_state().T == pytest.approx(T_ss, abs=1e-6)
    assert rig.step(-2.0).current_A == 0.0  # a unipolar supply


def test_input_may_be_a_numpy_scalar_or_one_element_array():
    a, b, c = Rig(seed=0), Rig(seed=0), Rig(seed=0)
    assert a.step(0.7) == b.step(np.float64(0.7)) == c.step(np.array([0.7]))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "1.0", None, True, np.array([0.5, 0.5])])
def test_bad_input_is_rejected_by_name(bad):
    with pytest.raises(ValueError, match="u must"):
        Rig().step(bad)


def test_temperature_is_the_exact_continuous_model():
    rig = Rig(QUIET, Ts=0.1)
    T = [rig.step(1.0 if k < 30 else 0.0).T_meas for k in range(60)]
    model = DEFAULT_RIG.thermal_model()
    t = 0.1 * np.arange(61)
    ref = thermal.simulate_exact(model, t, lambda s: 1.0 if s < 3.0 - 1e-12 else 0.0, DEFAULT_RIG.T_amb)
    np.testing.assert_allclose(T, ref[1:], atol=1e-5)


def test_thermocouple_lag_is_exact_first_order():
    from scipy.integrate import solve_ivp

    lag = 0.4
    rig = Rig(QUIET.with_(tc_lag=lag), Ts=0.1)
    meas = [rig.step(1.0 if k < 20 else 0.0).T_meas for k in range(40)]
    m = DEFAULT_RIG.thermal_model()

    def rhs(s, x):
        u = 1.0 if s < 2.0 else 0.0
        return [m.derivative(x[0], u), (x[0] - x[1]) / lag]

    t = 0.1 * np.arange(1, 41)
    sol = solve_ivp(rhs, (0, 4.0), [20.0, 20.0], t_eval=t, rtol=1e-10, atol=1e-10, max_step=0.01)
    np.testing.assert_allclose(meas, sol.y[1], atol=1e-5)
    assert rig.true_state().T_sensor == meas[-1]
    # the lagged reading trails the spring on heating
    assert sol.y[1][10] < sol.y[0][10]


def test_lag_equal_to_the_thermal_time_constant_is_handled():
    lag = -1.0 / DEFAULT_RIG.thermal_pole  # the degenerate case of the closed form
    rig = Rig(QUIET.with_(tc_lag=lag), Ts=0.1)
    near = Rig(QUIET.with_(tc_lag=lag * (1 + 1e-7)), Ts=0.1)
    a = [rig.step(1.0).T_meas for _ in range(30)]
    b = [near.step(1.0).T_meas for _ in range(30)]
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_sensor_noise_statistics():
    p = DEFAULT_RIG.with_(tc_noise=0.3, laser_noise=15e-6, laser_res=5e-6)
    rig = Rig(p, seed=2, Ts=0.1)
    n = 4000
    dT, dl, lengths = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        r = rig.step(0.0)
        st = rig.true_state()
        dT[k], dl[k], lengths[k] = r.T_meas - st.T_sensor, r.length_m - st.length_m, r.length_m
        assert r.y_meas == pytest.approx(p.F_load / (r.length_m - p.l_s0), rel=1e-12)  # eq. 16
    se = 1 / math.sqrt(n)
    assert abs(dT.mean()) < 5 * 0.3 * se and dT.std() == pytest.approx(0.3, rel=5 * se)
    sd_l = math.sqrt(15e-6**2 + 5e-6**2 / 12)  # noise plus quantisation
    assert abs(dl.mean()) < 5 * sd_l * se and dl.std() == pytest.approx(sd_l, rel=6 * se)
    steps = lengths / 5e-6
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # on the resolution grid


def test_noise_free_sensors_read_the_true_state():
    rig = Rig(QUIET, Ts=0.1)
    for k in range(50):
        r = rig.step(1.0 if k < 30 else 0.0)
        st = rig.true_state()
        assert r.T_meas == st.T and r.length_m == st.length_m
        assert r.y_meas == pytest.approx(st.k, rel=1e-12)  # eq. 16 measures the spring rate
    assert stiffness_eq16(np.array([0.05, 0.06])).shape == (2,)


# --- validation ---------------------------------------------------------------------------------
@pytest.mark.parametrize("field, value", [
    ("a_th", 0.1), ("b_th", -1.0), ("I_max", 0.0), ("d_wire", float("nan")), ("G_M", -1e9),
    ("m_load", 0.0), ("tc_noise", -0.1), ("tc_lag", -1.0), ("laser_res", -1e-6), ("C_A", -2.0),
    ("T_amb", float("inf")), ("n_coils", "30"), ("g", True),
])
def test_rig_params_reject_bad_values_by_name(field, value):
    with pytest.raises(ValueError, match=f"RigParams.{field}"):
        RigParams(**{field: value})


@pytest.mark.parametrize("changes, name", [
    ({"A_f": 55.0}, "A_s"), ({"M_s": 35.0}, "M_f"), ({"M_s": 85.0, "A_s": 82.0, "A_f": 84.0}, "out of order"),
    ({"D_coil": 0.5e-3}, "D_coil"),
])
def test_rig_params_reject_inconsistent_combinations(changes, name):
    with pytest.raises(ValueError, match=name):
        RigParams(**changes)


@pytest.mark.parametrize("kw, name", [
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"Ts": 0.0}, "Ts"), ({"Ts": float("nan")}, "Ts"),
    ({"params": {"a_th": -1}}, "params"),
])
def test_rig_rejects_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name):
        Rig(**kw)


@pytest.mark.parametrize("kw, name", [
    ({"I": 2.0}, "I must"), ({"I": 0.5}, "I = 0.5"), ({"t_max": 2.0}, "t_max"), ({"decimate": 0}, "decimate"),
    ({"cool_margin": 0.0}, "cool_margin"),
])
def test_identification_experiment_rejects_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name):
        identification_experiment(**kw)


# --- the record's conventions -------------------------------------------------------------------
def test_record_current_is_held_until_the_next_sample_so_the_zoh_model_fits_exactly():
    for Ts, dec in ((0.01, 1), (0.01, 10)):
        rec = identification_experiment(QUIET, Ts=Ts, decimate=dec)
        assert rec.Ts == pytest.approx(Ts * dec)
        f = thermal.fit(rec.temperature_degC, rec.current_A**2, rec.Ts)
        truth = DEFAULT_RIG.thermal_model().discretize(rec.Ts, "zoh")
        for name in ("a_c", "b_c", "c_c"):
            assert getattr(f.params, name) == pytest.approx(getattr(truth, name), rel=1e-8), (dec, name)


def test_hold_experiment_continues_the_identification_run_with_its_holds_and_the_record_conventions():
    rec = hold_experiment(QUIET, fractions=(0.5, 0.0), hold_s=2.0, Ts=0.1)
    ident = identification_experiment(QUIET, Ts=0.1)
    h0 = rec.meta["holds_start"]
    assert h0 == len(ident) and len(rec) == h0 + 40
    np.testing.assert_array_equal(rec.temperature_degC[:h0], ident.temperature_degC)
    np.testing.assert_allclose(rec.current_A[h0 - 1:h0 + 19], math.sqrt(0.5))  # held from row k to k+1
    np.testing.assert_array_equal(rec.current_A[h0 + 19:], 0.0)
    f = thermal.fit(rec.temperature_degC, rec.current_A**2, rec.Ts)  # the ZOH model fits it exactly
    truth = DEFAULT_RIG.thermal_model().discretize(rec.Ts, "zoh")
    assert f.params.b_c == pytest.approx(truth.b_c, rel=1e-8)
    assert rec.truth["k_N_per_m"].shape == rec.time_s.shape


@pytest.mark.parametrize("kw, name", [
    ({"fractions": (0.5, 1.2)}, "fractions"), ({"fractions": ()}, "fractions"),
    ({"fractions": 0.5}, "fractions"), ({"hold_s": 0.0}, "hold_s"), ({"params": "rig"}, "params")])
def test_hold_experiment_rejects_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name):
        hold_experiment(**kw)


def test_the_input_is_u_equal_to_I_squared():
    a, b = Rig(QUIET.with_(I_max=3.0), Ts=0.1), Rig(QUIET.with_(I_max=3.0), Ts=0.1)
    r = a.step(4.0)  # u = 4 A^2: a current of 2 A
    assert r.current_A == pytest.approx(2.0) and r.u == pytest.approx(4.0)
    b.step(1.0)  # half the current, a quarter of the heat: the heating is I^2 R
    T0 = Rig(QUIET.with_(I_max=3.0), Ts=0.1).true_state().T
    assert a.true_state().T - T0 == pytest.approx(4.0 * (b.true_state().T - T0), rel=1e-3)


def test_thermal_numbers_follow_the_wire_unless_given():
    thick = DEFAULT_RIG.with_(d_wire=1.5e-3)
    assert thick.thermal_pole == pytest.approx(DEFAULT_RIG.thermal_pole / 2)  # 1/d
    assert thick.heating_gain == pytest.approx(DEFAULT_RIG.heating_gain / 16)  # 1/d^4
    assert "scaled" in thick.thermal_source
    coil = DEFAULT_RIG.with_(D_coil=8e-3, n_coils=20.0)  # a coil change: the wire's length only
    assert coil.thermal_model() == DEFAULT_RIG.thermal_model()
    held = DEFAULT_RIG.with_(a_th=-0.5, b_th=40.0).with_(d_wire=1.5e-3)
    assert (held.thermal_pole, held.heating_gain) == (-0.5, 40.0)
    assert "held" in held.thermal_source


def test_identification_heats_at_the_supplys_limit():
    p = QUIET.with_(I_max=0.9)
    rec = identification_experiment(p, Ts=0.05)
    assert rec.meta["I"] == 0.9 and rec.current_A.max() == pytest.approx(0.9)


def test_sensor_spec_carries_the_laser_noise_through_eq16():
    sens = DEFAULT_RIG.sensors()
    y_mid = sum(DEFAULT_RIG.k_range) / 2
    sigma_l = math.hypot(DEFAULT_RIG.laser_noise, DEFAULT_RIG.laser_res / math.sqrt(12))
    assert sens.y_std == pytest.approx(y_mid**2 / DEFAULT_RIG.F_load * sigma_l)
    assert (sens.T_std, sens.T_lag_s) == (DEFAULT_RIG.tc_noise, DEFAULT_RIG.tc_lag)


def test_rig_files_load_through_one_reader_and_the_shipped_benches_differ_from_the_default(tmp_path):
    import json

    from sma_lab.plants.rig import SHIPPED_RIGS, load_rig_params, shipped_rig

    root = Path(__file__).resolve().parents[1] / "sma_lab" / "data" / "rigs"
    for name in SHIPPED_RIGS:
        p = shipped_rig(name)
        assert p == load_rig_params(root / f"{name}.json") and p != DEFAULT_RIG
    with pytest.raises(ValueError, match="rig must be one of"):
        shipped_rig("no_such_rig")
    for text, what in [('{"d_wire": 0.0008, "colour": 1}', "unknown RigParams field.*colour"),
                       ("[1, 2]", "expected a JSON object"), ('{"m_load": -1}', "m_load")]:
        f = tmp_path / "bad.json"
        f.write_text(text)
        with pytest.raises(ValueError, match=what) as e:
            load_rig_params(f)
        assert str(f) in str(e.value)
    assert json.loads((root / "thick_wire.json").read_text())  # the files themselves stay plain JSON
