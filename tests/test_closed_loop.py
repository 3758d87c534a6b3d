"""The closed loop and the pipeline: scenario, paper-mode plant, measurement-only controllers, the
record, the comparison."""

import math

import numpy as np
import pytest

from sma_lab import loop as cl
from sma_lab import pipeline as pl
from sma_lab.control.ekf_mpc import EKFMPC
from sma_lab.control.mpc import MPCSettings
from sma_lab.control.tuning import tune_pid
from sma_lab.estimation import NoiseSpec
from sma_lab.models.statespace import StateSpaceModel
from sma_lab.plants.paper import PaperPlant
from sma_lab.studies.control import seed_spread


def test_default_scenario_is_table5_with_40_s_per_level():
    sc = cl.Scenario()
    t, ref = sc.reference()
    assert sc.levels == (80.0, 90.0, 110.0, 150.0, 120.0, 90.0)
    assert t.size == ref.size == 6 * 400
    assert t[1] - t[0] == pytest.approx(0.1)
    assert list(ref[::400]) == list(sc.levels)


@pytest.mark.parametrize("kwargs, word", [
    ({"levels": (80.0,)}, "levels"), ({"levels": (80.0, 80.0, 90.0)}, "levels"),
    ({"step_s": 0.0}, "step_s"), ({"Ts": float("nan")}, "Ts"), ({"step_s": 0.5}, "step_s"),
])
def test_bad_scenarios_raise(kwargs, word):
    with pytest.raises(ValueError, match=word):
        cl.Scenario(**kwargs)


def test_paper_plant_same_seed_same_readings_and_noise_of_the_stated_size():
    a, b = PaperPlant(seed=3), PaperPlant(seed=3)
    ra = [(r.t, r.T_meas, r.y_meas) for r in (a.step(0.7) for _ in range(50))]
    rb = [(r.t, r.T_meas, r.y_meas) for r in (b.step(0.7) for _ in range(50))]
    assert ra == rb
    p = PaperPlant(noise=NoiseSpec.from_std(0.0, 0.0, 0.5, 0.5), seed=0)
    err = []
    for _ in range(2000):
        r = p.step(0.0)
        st = p.true_state()
        T, y = st.T, st.y
        err.append((r.T_meas - T, r.y_meas - y))
    assert np.std(err, axis=0) == pytest.approx([0.5, 0.5], rel=0.1)


def test_paper_plant_clips_the_current_and_rejects_bad_input():
    p = PaperPlant(seed=0)
    assert p.step(3.0).current_A == 1.0
    assert p.step(-1.0).current_A == 0.0
    with pytest.raises(ValueError, match="u must be finite"):
        p.step(float("nan"))
    with pytest.raises(ValueError, match="seed"):
        PaperPlant(seed=-1)


class Spy:
    """A controller that records what it is shown."""

    name = "spy"

    def reset(self):
        self.seen = []

    def step(self, reading, y_ref):
        self.seen.append((reading.T_meas, reading.y_meas, y_ref))
        return 0.25, {"k": len(self.seen)}


def test_the_controller_sees_only_the_readings_and_its_input_reaches_the_plant():
    spy = Spy()
    rec = cl.run(spy, PaperPlant(seed=1), cl.Scenario(levels=(80.0, 100.0), step_s=2.0))
    seen = np.array(spy.seen)
    assert np.array_equal(seen[:, 0], rec.T_meas) and np.array_equal(seen[:, 1], rec.y_meas)
    assert np.array_equal(seen[:, 2], rec.y_ref)
    assert not np.allclose(rec.T_meas, rec.T_true)  # the readings are noisy, the truth is not shown
    assert np.all(rec.u == 0.25) and np.allclose(rec.current_A, 0.5)
    assert list(rec.info["k"]) == list(range(1, 41))
    # the plant really got the current: it heats toward T_ss(0.25)
    assert rec.T_true[-1] > rec.T_true[0] + 5


def test_scenario_and_plant_sampling_periods_must_agree():
    with pytest.raises(ValueError, match="Ts"):
        cl.run(Spy(), PaperPlant(), cl.Scenario(Ts=0.2))


@pytest.fixture(scope="module")
def paper_mpc_record():  # the default staircase (Table 5's levels), 20 s per level
    setup = pl.paper_setup()
    ctrl = EKFMPC(StateSpaceModel(setup.preset), setup.noise)
    return ctrl.settings, cl.run(ctrl, setup.plant_factory(), cl.Scenario(step_s=20.0))


@pytest.mark.slow
def test_default_paper_scenario_mpc_never_fails_and_respects_every_bound(paper_mpc_record):
    s, rec = paper_mpc_record
    info = rec.info
    assert np.all(info["success"]), f"{np.sum(~info['success'])} failed solves"
    assert np.all((rec.u >= s.u_min) & (rec.u <= s.u_max))
    assert np.all((info["du"] >= s.du_min - 1e-12) & (info["du"] <= s.du_max + 1e-12))
    assert np.allclose(np.diff(np.r_[0.0, rec.u]), info["du"])  # du is what was applied
    assert np.all(info["slack"] == 0.0)  # the soft output bounds never had to give
    assert np.all(info["y_plan_min"] >= s.y_min - 1e-5) and np.all(info["y_plan_max"] <= s.y_max + 1e-5)


@pytest.mark.slow
def test_default_paper_scenario_mpc_tracks_every_level(paper_mpc_record):
    _, rec = paper_mpc_record
    m = rec.metrics()
    assert all(st["settled"] for st in m["steps"])
    for st in m["steps"]:
        assert st["steady_error"] < 1.0


def test_mpc_output_bound_holds_on_the_plant_in_closed_loop():
    setup = pl.paper_setup(NoiseSpec.from_std(1e-4, 1e-5, 1e-3, 1e-3))
    s = MPCSettings(y_max=135.0)
    ctrl = EKFMPC(StateSpaceModel(setup.preset), setup.noise, s)
    rec = cl.run(ctrl, setup.plant_factory(), cl.Scenario(levels=(80.0, 150.0), step_s=15.0))
    assert np.all(rec.info["success"])
    assert rec.y_true.max() <= 135.0 + 0.05  # noise-level tolerance: the estimate is not the truth
    assert rec.y_true.max() > 134.0


def test_rti_variant_runs_in_the_same_loop():
    setup = pl.paper_setup()
    ctrl = EKFMPC(StateSpaceModel(setup.preset), setup.noise, solver="rti")
    rec = cl.run(ctrl, setup.plant_factory(), cl.Scenario(levels=(80.0, 110.0), step_s=15.0))
    assert ctrl.name == "EKF-RTI-MPC"
    assert np.all(rec.info["success"])
    assert abs(np.mean(rec.y_true[-50:]) - 110.0) < 1.0
    with pytest.raises(ValueError, match="solver"):
        EKFMPC(StateSpaceModel(), setup.noise, solver="sqp")


def test_pid_tuning_starts_from_the_relay_experiment_and_picks_from_its_grid():
    setup = pl.paper_setup()
    sc = cl.Scenario(step_s=10.0)
    tun = tune_pid(setup.plant_factory, sc, kp_grid=(0.3, 1.0), ti_grid=(1.0,))
    assert tun.zn.Kp == pytest.approx(0.6 * tun.Ku) and tun.zn.Ti == pytest.approx(0.5 * tun.Pu)
    assert tun.kp_scale in (0.3, 1.0)
    assert tun.gains.Kp == pytest.approx(tun.zn.Kp * tun.kp_scale)
    scores = {kp: s for kp, _, s in tun.grid}
    assert scores[tun.kp_scale] == min(scores.values())


@pytest.mark.slow
def test_paper_mode_comparison_reports_every_controller_and_step_with_the_stored_tuning():
    # The ranking is a claim over seeds (docs/control_scores.md: 10 seeds, with intervals); on one
    # seed the fairly tuned controllers are within the noise of each other, so no order is asserted.
    setup = pl.paper_setup()
    res = pl.compare(setup, setup.scenario(10.0))
    rmse = {n: m["average"]["rmse"] for n, m in res["metrics"].items()}
    assert set(rmse) == set(pl.CONTROLLERS)
    assert all(np.isfinite(v) and 0 < v < 10 for v in rmse.values()), rmse
    assert "sma-lab tune" in res["tuning_source"], res["tuning_source"]  # the stored, fair tuning
    table = pl.control_table(res["metrics"])
    assert [(s["from"], s["to"]) for s in table["PID"]["steps"]] == [(80, 90), (90, 110), (110, 150),
                                                                    (150, 120), (120, 90)]
    assert all(math.isfinite(v) for v in table["Feedforward"]["average"].values())


def test_control_panel_reruns_when_a_widget_moves():
    from sma_lab.widgets.control import control_panel, tracking_data

    d = tracking_data(Np=8, Nc=3, step_s=5.0, with_pid=False)
    assert d["settings"].Np == 8 and set(d["records"]) == {"EKF-MPC"}
    panel = control_panel(Np=6, Nc=2)
    n = panel.updates
    before = panel.data["records"]["EKF-MPC"].u.copy()
    panel.controls["R"].value = 5.0
    assert panel.updates == n + 1
    assert panel.data["settings"].R == 5.0
    assert not np.allclose(panel.data["records"]["EKF-MPC"].u, before)  # heavier R, other inputs
    panel.controls["tail_tau"].value = 3.0
    assert panel.updates == n + 2 and panel.data["settings"].tail_tau == 3.0
    # no disturbance model with the tail: the paper's 12-state EKF-MPC has none; refused visibly
    panel.controls["disturbance"].value = "none"
    assert "needs a disturbance model" in panel.data["error"] and "records" not in panel.data
    panel.controls["disturbance"].value = "output"
    assert panel.data["settings"].tail_tau == 3.0 and "EKF-MPC" in panel.data["records"]
    panel.controls["target_weight"].value = 0.1  # the steady-state target: a knob of the plan's cost
    assert panel.data["settings"].target_weight == 0.1 and "EKF-MPC" in panel.data["records"]
    with pytest.raises(ValueError, match="plant"):
        tracking_data(plant="lab")
    # Nc > Np is refused visibly (a message in the data and the figure), not clipped
    panel.controls["Nc"].value = 9
    assert "Nc must be <= Np" in panel.data["error"] and "records" not in panel.data
    panel.controls["Np"].value = 10
    assert panel.data["settings"].Nc == 9 and panel.data["settings"].Np == 10


@pytest.mark.slow
def test_reproduce_section_writes_the_contract_keys_and_figures(tmp_path):
    from sma_lab.reproduce.control import reproduce_section

    res = reproduce_section(tmp_path, quick=True)
    assert {"paper", "rig", "mpc_solve_ms", "mpc_failures"} <= set(res)
    assert set(res["mpc_solve_ms"]) == {"median", "p95", "max"}
    assert isinstance(res["mpc_failures"], int)
    assert res["seeds"] >= 2 and res["oracle"]["seeds"] >= 1
    for mode in ("paper", "rig"):
        assert set(res[mode]) == {"EKF-MPC", "PID", "Feedforward", "Oracle"}
        for name, c in res[mode].items():
            assert c["seeds"] == (res["oracle"]["seeds"] if name == "Oracle" else res["seeds"])
            if name != "Oracle":
                lo, hi = c["rmse_ci95"]
                assert lo <= c["average"]["rmse"] <= hi
                dist = res["details"][mode]["oracle"]["distance"][name]["rmse_minus_oracle"]
                assert dist >= -1e-9  # the Oracle is never worse
            for s, o in zip(c["steps"], res[mode]["Oracle"]["steps"], strict=True):
                assert (s["from"], s["to"]) == (o["from"], o["to"])
        for c in res[mode].values():
            assert len(c["steps"]) == 5
            assert {"from", "to", "overshoot_pct", "settling_s", "rmse", "steady_error", "input_tv",
                    "limit_cycle_pp"} <= set(c["steps"][0])
            assert set(c["average"]) == {"overshoot_pct", "settling_s", "rmse", "steady_error", "input_tv",
                                         "limit_cycle_pp", "limit_cycle_pp_max"}
            # the worst seed per level, never below the mean over seeds, and the worst of all levels
            assert all(s["limit_cycle_pp_max"] >= s["limit_cycle_pp"] - 1e-12 for s in c["steps"])
            assert c["average"]["limit_cycle_pp_max"] == max(s["limit_cycle_pp_max"] for s in c["steps"])
        assert (tmp_path / f"control_figure12_{mode}.png").stat().st_size > 0
        # the settings the EKF-MPC ran with (the stored tuning's move weight), not MPCSettings' class defaults
        assert res["details"][mode]["mpc_settings"]["weights"] == "normalised"
        assert res["details"][mode]["mpc_model_eps"] > 0  # the smoothing of its model
    import json

    json.dumps(res, allow_nan=False)  # strict JSON


def test_panel_compute_runs_on_the_rig_with_the_identified_model():
    from sma_lab.widgets.control import tracking_data

    d = tracking_data(plant="rig", step_s=5.0, with_pid=False)
    rec = d["records"]["EKF-MPC"]
    assert d["plant"] == "rig" and np.all(np.isfinite(rec.y_true))
    assert rec.y_true.max() > 100.0  # it heats toward the 110 and 150 N/m levels


@pytest.fixture(scope="module")
def short_spread():
    """seed_spread on the shortest useful comparison: one 5 s step, a short MPC horizon, and a
    PID tuned once on a one-point grid (tune_pid's relay run only)."""
    sc = cl.Scenario(levels=(80.0, 110.0), step_s=5.0)
    tuning = tune_pid(pl.paper_setup().plant_factory, sc, kp_grid=(0.5,), ti_grid=(1.0,))
    settings = MPCSettings(Np=8, Nc=3)
    asked = []

    def setup(seed):
        asked.append(seed)
        return pl.paper_setup(seed=seed)

    spread = seed_spread(sc, [0, 1], pid_tuning=tuning, setup=setup, mpc_settings=settings)
    again = seed_spread(sc, [1], pid_tuning=tuning, mpc_settings=settings)
    return spread, again, asked


def test_seed_spread_gives_one_average_rmse_per_seed_and_controller(short_spread):
    spread, _, asked = short_spread
    assert asked == [0, 1]  # one set-up per seed, in seed order
    assert list(spread) == list(pl.CONTROLLERS)
    for name, v in spread.items():
        assert isinstance(v, np.ndarray) and v.shape == (2,), name
        assert np.all(np.isfinite(v) & (v > 0)), name


def test_seed_spread_is_reproducible_and_the_seeds_differ(short_spread):
    spread, again, _ = short_spread
    for name in pl.CONTROLLERS:
        assert again[name][0] == spread[name][1], name  # seed 1 alone: the same numbers
        assert spread[name][0] != spread[name][1], name  # another noise seed, another RMSE


def test_seed_spread_needs_a_seed():
    with pytest.raises(ValueError, match="seed"):
        seed_spread(cl.Scenario(), [])


def test_nudged_runs_repeat_exactly_without_a_nudge_and_apart_with_one():
    from sma_lab.control.pid import PIDGains, StiffnessPID
    from sma_lab.studies.control import nudged_runs

    setup = pl.paper_setup()
    sc = cl.Scenario(levels=(80.0, 110.0), step_s=5.0)
    pid = StiffnessPID(PIDGains(Kp=0.5, Ti=1.0), setup.preset.thermal.Ts, setup.limits)
    same = nudged_runs(setup, pid, sc, nudge=0.0, seed=2)
    assert same["split_step"] is None and not np.any(same["du"])  # the same loop twice: the same bits
    assert same["step_rmse"][0] == same["step_rmse"][1]
    warm = nudged_runs(setup, pid, sc, nudge=1e-6, seed=2)
    a, b = warm["records"]
    assert b.T_true[0] - a.T_true[0] == pytest.approx(1e-6, rel=1e-3)  # the nudged plant starts warmer
    assert 0.0 < warm["du"].max() < 1e-3  # a smooth PI on the paper plant stays close
    assert np.array_equal(a.u, same["records"][0].u)  # the first run is the plain one


def test_nudged_runs_refuse_a_bad_nudge():
    from sma_lab.studies.control import nudged_runs

    with pytest.raises(ValueError, match="nudge"):
        nudged_runs(pl.paper_setup(), None, cl.Scenario(), nudge=float("nan"))


def test_top_level_runs_report_where_each_spring_ends_the_top_level():
    """The temperature at the last sample of the highest level, not of the run: a more aggressive PI
    holds the same level hotter or cooler, and each entry is its own run on a fresh plant."""
    from sma_lab.control.pid import PIDGains, StiffnessPID
    from sma_lab.studies.control import top_level_runs

    setup = pl.paper_setup()
    sc = cl.Scenario(levels=(80.0, 120.0, 90.0), step_s=5.0)
    Ts = setup.preset.thermal.Ts
    pids = {k: StiffnessPID(PIDGains(Kp=k, Ti=1.0), Ts, setup.limits) for k in (0.2, 0.5)}
    out = top_level_runs(pids, lambda: PaperPlant(setup.preset, noise=None), sc)
    for k, q in out.items():
        r = q["record"]
        top_end = 2 * sc.samples_per_level - 1  # the last sample of the 120 N/m level
        assert q["T_end_top"] == r.T_true[top_end] and q["T_end_top"] != r.T_true[-1]
        assert q["step_rmse"] == [s["rmse"] for s in r.metrics()["steps"]]
        assert q["rmse"] == r.metrics()["average"]["rmse"]
        assert np.array_equal(r.u, cl.run(pids[k], PaperPlant(setup.preset, noise=None), sc).u)
    assert out[0.2]["T_end_top"] != out[0.5]["T_end_top"]


def test_under_the_process_noise_a_held_input_lets_the_stiffness_creep_as_the_matched_sgpi_predicts():
    """Noise shakes each operator off the clip the temperature holds it at, and the clip catches it
    on one side only: the mean stiffness creeps away from the noise-free model's, after heating up,
    after cooling down. An SGPI smoothed by matched_eps (2 q / sqrt(pi)) follows the mean."""
    from sma_lab.estimation.ekf import PAPER_Q_STD
    from sma_lab.models.hysteresis import matched_eps
    from sma_lab.studies.control import held_input_drift

    eps = matched_eps(PAPER_Q_STD[1])
    assert eps == pytest.approx(2 * 0.01 / math.sqrt(math.pi))
    u = np.r_[np.full(300, 0.55), np.full(300, 0.3)]
    d = held_input_drift(u, range(12), (eps,))
    own = d["noise_free"][1e-3]
    heated, cooled = 299, 599
    assert d["mean"][heated] - own[heated] > 5.0  # crept up at the held input after heating [N/m]
    assert d["mean"][cooled] < own[cooled] - 1.0  # and down after cooling
    rms = {k: float(np.sqrt(np.mean((y - d["mean"]) ** 2))) for k, y in d["noise_free"].items()}
    assert rms[eps] < 2.0 < 4.0 < rms[1e-3]
    assert d["sd"].shape == u.shape and np.all(d["sd"][1:] > 0)
    with pytest.raises(ValueError, match="q_std"):
        matched_eps(0.0)
    with pytest.raises(ValueError, match="seeds"):
        held_input_drift(u, [])


def test_paper_modes_noise_taken_apart_the_operators_noise_is_what_keeps_every_held_level_moving():
    """The same stored controllers on the paper plant with one part of the process noise at a time:
    with the sensors' noise alone every controller holds its levels within 1 N/m (the 1 s average
    over a level's last 10 s); the operators' noise moves them by more than 2, for every controller."""
    from sma_lab.loop import Scenario
    from sma_lab.studies.control import NOISE_PARTS, noise_parts

    sc = Scenario((80.0, 110.0, 90.0), 30.0)
    out = noise_parts([0], ["sensors", "sensors + operators"], sc)
    assert set(out) == {"sensors", "sensors + operators"}
    quiet, shaken = out["sensors"], out["sensors + operators"]
    assert set(quiet) == {"EKF-MPC", "PID", "Feedforward"}
    for name in quiet:
        assert quiet[name]["limit_cycle_pp"] < 1.0 < 2.0 < shaken[name]["limit_cycle_pp"], name
    for name in ("EKF-MPC", "PID"):  # the loops that settle: their steady error grows by half at least
        assert shaken[name]["steady_error"] > 1.5 * quiet[name]["steady_error"], name
    assert NOISE_PARTS["all (Table 5)"] == (0.1, 0.01)
    with pytest.raises(ValueError, match="unknown noise part"):
        noise_parts([0], ["wind"], sc)
    with pytest.raises(ValueError, match="seed"):
        noise_parts([], None, sc)


def test_paper_modes_held_levels_knowing_the_noise_to_come_holds_them_still_knowing_the_state_does_not():
    """held_level_limit: on the same plant and noise the stored controllers and the true-state MPC
    let a held level wander by more than 1 N/m; the full-information input keeps it within a few
    tenths. The causal controllers lack the noise to come, not the plant's authority."""
    from sma_lab.loop import Scenario
    from sma_lab.studies.control import held_level_limit

    out = held_level_limit([0], Scenario((80.62, 110.0), 25.0))
    assert out["seeds"] == [0]
    assert set(out["records"]) == {"EKF-MPC", "PID", "Feedforward", "true-state MPC", "full information"}
    fi = out["full information"]
    assert fi["limit_cycle_pp"] < 0.5 and fi["steady_error"] < 0.2
    for name in ("EKF-MPC", "PID", "true-state MPC"):
        assert out[name]["limit_cycle_pp"] > 1.0 > 0.5 > fi["limit_cycle_pp"], name
        assert out[name]["rmse"] > fi["rmse"], name
    with pytest.raises(ValueError, match="seed"):
        held_level_limit([], Scenario((80.62, 110.0), 25.0))


def test_paper_modes_hold_tradeoff_buys_stillness_with_input_movement():
    """hold_tradeoff: a lighter du weight moves the EKF-MPC's input more and holds its levels closer."""
    from sma_lab.loop import Scenario
    from sma_lab.studies.control import hold_tradeoff

    sc = Scenario((80.0, 110.0), 25.0)
    out = hold_tradeoff(R_values=(0.5, 5e-4), kp_scales=(1.0,), seeds=[101], scenario=sc, true_state=True)
    assert set(out) == {"EKF-MPC", "PID", "true-state MPC"}
    assert out["PID"][0]["kp_scale"] == 1.0
    for name in ("EKF-MPC", "true-state MPC"):
        heavy, light = out[name]
        assert (heavy["R"], light["R"]) == (0.5, 5e-4)
        assert light["input_tv"] > 3 * heavy["input_tv"], name
        assert light["steady_error"] < heavy["steady_error"], name
    with pytest.raises(ValueError, match="seed"):
        hold_tradeoff(seeds=[], scenario=sc)
