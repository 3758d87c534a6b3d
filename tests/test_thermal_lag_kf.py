"""The spring's temperature behind a lagged thermocouple (sma_lab.estimation.thermal) and the
feedforward that closes its loops on it."""

import numpy as np
import pytest

from sma_lab.estimation.thermal import ThermalLagKF
from sma_lab.models.augmented import AugmentedModel
from sma_lab.params import PAPER


def test_the_filter_steps_the_augmented_models_thermal_rows():
    kf = ThermalLagKF(PAPER, tc_lag_s=1.0, T_std=0.1)
    m = AugmentedModel(PAPER, disturbance="input", tc_lag_s=1.0, drive="current")
    x = m.initial_state(PAPER.T0)
    x[0], x[m.i_tc], x[m.i_dT] = 55.0, 48.0, 0.3
    kf._kf.x = np.array([[55.0], [48.0], [0.3]])
    kf.predict(0.7)
    assert kf.x == pytest.approx(m.f(x, 0.7)[[0, m.i_tc, m.i_dT]], abs=1e-12)


def test_the_filter_reads_the_spring_through_a_one_second_lag():
    from sma_lab.plants.rig import Rig, shipped_rig

    rig = Rig(shipped_rig("slow_sensor"), seed=3, Ts=0.1)
    from sma_lab import pipeline as pl

    setup = pl.rig_setup(shipped_rig("slow_sensor"))  # the identified model, not the rig's truth
    kf = ThermalLagKF(setup.preset, rig.sensors.T_lag_s, rig.sensors.T_std)
    r = rig.reset()
    kf.reset(r.T_meas)
    u_max = rig.limits.u_max
    u = np.r_[np.full(100, u_max), np.full(100, 0.3 * u_max), np.zeros(100)]
    err_kf, err_raw = [], []
    for k in range(u.size):
        r = rig.step(u[k])
        kf.step(r.T_meas, u[k])
        T = rig.true_state().T
        err_kf.append(kf.T - T)
        err_raw.append(r.T_meas - T)
    # the raw reading trails the spring by several degrees while it heats; the filter does not
    assert np.max(np.abs(err_raw)) > 5.0
    assert np.max(np.abs(err_kf[10:])) < 0.3 * np.max(np.abs(err_raw))


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="tc_lag_s"):
        ThermalLagKF(PAPER, tc_lag_s=0.0, T_std=0.1)
    with pytest.raises(ValueError, match="Preset"):
        ThermalLagKF("paper", tc_lag_s=1.0, T_std=0.1)
    with pytest.raises(ValueError, match="z"):
        ThermalLagKF(PAPER, tc_lag_s=1.0, T_std=0.1).update(float("nan"))


def test_the_feedforward_uses_the_filter_behind_a_lag_only():
    from sma_lab.control.feedforward import FeedforwardController
    from sma_lab.plants.base import SensorSpec

    assert FeedforwardController(PAPER, sensors=SensorSpec(0.25, 0.25)).observer is None
    assert FeedforwardController(PAPER).observer is None
    assert isinstance(FeedforwardController(PAPER, sensors=SensorSpec(0.1, 0.1, 0.5)).observer, ThermalLagKF)


def test_behind_the_slow_sensor_the_feedforward_no_longer_limit_cycles():
    import dataclasses

    from sma_lab import pipeline as pl
    from sma_lab.control.feedforward import FeedforwardController
    from sma_lab.loop import run
    from sma_lab.plants.rig import shipped_rig
    from sma_lab.tuning_protocol import feedforward_options

    setup = pl.rig_setup(shipped_rig("slow_sensor"))
    # the 90 -> 110 N/m step of Table 5's staircase, where the raw reading's loop limit-cycled
    sc = setup.scenario(40.0)
    sc = dataclasses.replace(sc, levels=sc.levels[:3])
    # the knobs the protocol chose for the raw-reading feedforward (ff_trim_kp 2 sqrt 2, tau_m 0.5 s)
    opts = feedforward_options({"ff_trim_kp": 2.0 * np.sqrt(2.0), "ff_tau_m": 0.5}, setup.sensors)
    pp = {}
    raw = dataclasses.replace(setup.sensors, T_lag_s=0.0)
    for name, sensors in (("filtered", setup.sensors), ("raw", raw)):
        ff = FeedforwardController(setup.preset, setup.limits, sensors, **opts)
        steps = run(ff, pl.reseeded(setup, 0)(), sc).metrics()["steps"]
        pp[name] = max(s["limit_cycle_pp"] for s in steps)
    assert pp["filtered"] <= 1.0 < pp["raw"], pp
