"""sma_lab.identify: bounds, search coordinates, objective, PSO, exact sensitivities, fits."""

import numpy as np
import pytest

from sma_lab import identify as idf
from sma_lab import pipeline
from sma_lab.models import thermal
from sma_lab.models.hysteresis import GPI, SGPI
from sma_lab.params import HYSTERESIS_NAMES, PAPER, HysteresisParams

THETA = PAPER.hysteresis.to_array()


@pytest.fixture(scope="module")
def record():
    """The paper's SGPI driven by a 1 A heat / natural cool record (short, for speed)."""
    u = np.r_[np.ones(60), np.zeros(100)]
    T = thermal.simulate(PAPER.thermal, u, 20.0)[:-1]
    return T, SGPI(PAPER.hysteresis).simulate(T)


# --- bounds -----------------------------------------------------------------------------------
def test_bounds_reject_low_not_below_high_naming_the_parameter():
    low, high = [0.0] * 11, [1.0] * 11
    high[9] = 0.0  # tau
    with pytest.raises(ValueError, match="tau"):
        idf.Bounds(low, high)


def test_bounds_reject_wrong_length_and_missing_names():
    with pytest.raises(ValueError, match="11"):
        idf.Bounds([0.0] * 10, [1.0] * 10)
    with pytest.raises(ValueError, match="missing"):
        idf.Bounds.from_dict({"a0": (0, 1)})


def test_bounds_preset_contains_table1_for_the_papers_ranges():
    b = idf.bounds_preset((20.0, 110.0), (80.0, 153.0), rho=10.0)
    assert b.contains(PAPER.hysteresis)
    assert not b.contains(HysteresisParams.from_array(THETA * np.r_[1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 100]))


def test_bounds_preset_rejects_empty_ranges():
    with pytest.raises(ValueError, match="T_range"):
        idf.bounds_preset((50.0, 50.0), (0.0, 1.0))
    with pytest.raises(ValueError, match="y_range"):
        idf.bounds_preset((20.0, 50.0), (1.0, np.nan))
    with pytest.raises(ValueError, match="rho"):
        idf.bounds_preset((20.0, 50.0), (0.0, 1.0), rho=0.0)


def test_flexinol_loader_gives_the_recovered_strain_and_rejects_unknown_stresses():
    from sma_lab.io import load_flexinol

    d = load_flexinol(100)
    assert d["T"].size == d["strain"].size == 499
    np.testing.assert_allclose(d["recovered"], d["strain"].max() - d["strain"])
    assert d["recovered"].min() == 0.0 and np.argmax(d["T"]) > 100  # heating first, then cooling
    with pytest.raises(ValueError, match="stress_MPa"):
        load_flexinol(120)


def test_search_coordinates_are_transition_centres_and_round_trip():
    x = idf.to_search(THETA)
    assert x[2] == pytest.approx(-THETA[2] / THETA[1])  # centre of gamma_f, degC
    assert 60 < x[2] < 80 and 60 < x[6] < 80
    np.testing.assert_allclose(idf.from_search(x), THETA, rtol=1e-14)
    with pytest.raises(ValueError, match="a1"):
        idf.to_search(np.r_[THETA[:1], 0.0, THETA[2:]])


# --- objective --------------------------------------------------------------------------------
def test_objective_is_mse_zero_at_truth_and_batched_rows_match_single(record):
    T, y = record
    obj = idf.Objective(T, y, fixed={"rho": 10.0})
    z = obj.free_of(THETA)
    assert obj.free_names == [n for n in idf.SEARCH_NAMES if n != "rho"]
    assert obj(z) == pytest.approx(0.0, abs=1e-20)
    Z = np.stack([z, z * 1.01, z * 0.98])
    batch = obj(Z)
    assert batch.shape == (3,)
    np.testing.assert_allclose(batch, [obj(row) for row in Z], rtol=1e-12)
    y1 = SGPI(obj.full(Z[1])).simulate(T)
    assert batch[1] == pytest.approx(np.mean((y1 - y) ** 2))
    assert obj.n_evals == 1 + 3 + 3


def test_objective_rejects_bad_records_and_names():
    T = np.linspace(20, 100, 50)
    with pytest.raises(ValueError, match="at least"):
        idf.Objective(T[:5], T[:5])
    with pytest.raises(ValueError, match="NaN"):
        idf.Objective(T, np.r_[T[:-1], np.nan])
    with pytest.raises(ValueError, match="constant"):
        idf.Objective(T, np.ones_like(T))
    with pytest.raises(ValueError, match="model"):
        idf.Objective(T, T, model="pi")
    with pytest.raises(ValueError, match="unknown parameter 'a2'"):
        idf.Objective(T, T, fixed={"a2": 1.0})  # a2 is not a search coordinate (Tf is)


def test_normalised_rho_puts_states_at_order_one(record):
    T, y = record
    rho = idf.normalised_rho(y)
    assert rho == pytest.approx(np.max(np.abs(y)) / 11)
    assert idf.Objective(T, y).fixed == {"rho": rho}
    strain = 1e-3 * y  # the same loop in other units: the bounds scale with it
    b, b_strain = idf.bounds_preset((20, 104), (y.min(), y.max())), idf.bounds_preset(
        (20, 104), (strain.min(), strain.max()))
    keep = [i for i, n in enumerate(idf.SEARCH_NAMES) if n != "rho"]  # rho's own box scales with rho
    np.testing.assert_allclose(np.array(b.high)[keep], np.array(b_strain.high)[keep], rtol=1e-12)
    np.testing.assert_allclose(np.array(b.low)[keep], np.array(b_strain.low)[keep], rtol=1e-12)


# --- PSO --------------------------------------------------------------------------------------
def _sphere(centre):
    return lambda X: np.sum((np.atleast_2d(X) - centre) ** 2, axis=-1)


@pytest.mark.parametrize("de_rate", [0.0, 0.2])
def test_pso_finds_the_minimum_of_a_shifted_sphere_and_is_reproducible(de_rate):
    centre = np.array([0.3, -1.2, 2.0])
    opts = idf.PSOOptions(n_particles=20, iters=200, stall_iters=200, de_rate=de_rate)
    a = idf.pso(_sphere(centre), [-5] * 3, [5] * 3, opts, seed=1)
    b = idf.pso(_sphere(centre), [-5] * 3, [5] * 3, opts, seed=1)
    c = idf.pso(_sphere(centre), [-5] * 3, [5] * 3, opts, seed=2)
    np.testing.assert_allclose(a.x, centre, atol=1e-4)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.history, c.history)  # another seed, another path
    assert np.all(np.diff(a.history) <= 0)  # global best never gets worse
    assert a.n_evals == 20 * (a.n_iters + 1)


@pytest.mark.parametrize("boundary, de_rate", [("reflect", 0.2), ("clip", 0.2), ("reflect", 1.0)])
def test_pso_never_evaluates_outside_the_box_with_the_optimum_outside(boundary, de_rate):
    seen = []

    def fun(X):
        seen.append(X.copy())
        return _sphere(np.array([10.0, 10.0]))(X)  # optimum beyond the upper corner

    opts = idf.PSOOptions(n_particles=10, iters=50, boundary=boundary, de_rate=de_rate)
    res = idf.pso(fun, [0, 0], [1, 2], opts, seed=0)
    X = np.concatenate(seen)
    assert X.min() >= 0 and np.all(X[:, 0] <= 1) and np.all(X[:, 1] <= 2)
    np.testing.assert_allclose(res.x, [1, 2], atol=1e-3)


def test_differential_moves_carry_the_swarm_along_an_oblique_valley():
    # a rotated ellipse with axes 1 : 10^5 (the rig's cost has such valleys, see PSOOptions)
    Q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(6, 6)))

    def valley(X):
        return np.sum(10.0 ** np.arange(6) * (np.atleast_2d(X) @ Q) ** 2, axis=-1)

    def median_cost(rate):
        opts = idf.PSOOptions(n_particles=20, iters=150, stall_iters=150, de_rate=rate)
        return np.median([idf.pso(valley, [-5] * 6, [5] * 6, opts, seed=s).cost for s in range(10)])

    plain, mixed = median_cost(0.0), median_cost(0.2)
    assert mixed < plain / 5, (plain, mixed)


def test_pso_stops_on_a_stall():
    res = idf.pso(lambda X: np.zeros(len(X)), [0], [1], idf.PSOOptions(iters=500, stall_iters=7), seed=0)
    assert res.stop == "stall" and res.n_iters == 7


def test_pso_options_and_box_are_validated():
    for bad in ({"n_particles": 1}, {"iters": 0}, {"v_max": 0.0}, {"boundary": "wrap"}, {"c1": -1.0},
                {"inertia_end": float("nan")}, {"de_rate": -0.1}, {"de_rate": 1.5}, {"de_cr": float("nan")},
                {"de_f": 0.0}, {"de_f": float("inf")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            idf.PSOOptions(**bad)
    with pytest.raises(ValueError, match="low < high"):
        idf.pso(_sphere(0.0), [0, 1], [1, 1])


# --- exact sensitivities and the degeneracy ---------------------------------------------------
def test_sensitivity_jacobian_matches_central_differences(record):
    T, _ = record
    T = T[::3]
    _, J = idf.sgpi_sensitivity(THETA, T, eps=0.02)
    for j in range(11):
        h = 1e-6 * max(abs(THETA[j]), 1e-2)
        up, dn = THETA.copy(), THETA.copy()
        up[j] += h
        dn[j] -= h
        fd = (SGPI(up, eps=0.02).simulate(T) - SGPI(dn, eps=0.02).simulate(T)) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max(),
                                   err_msg=HYSTERESIS_NAMES[j])


def test_scaling_leaves_the_gpi_unchanged_and_moves_the_sgpi_only_through_eps(record):
    T, _ = record
    for s in (0.5, 3.0):
        scaled = idf.scaled_params(PAPER.hysteresis, s)
        np.testing.assert_allclose(GPI(scaled).simulate(T), GPI(PAPER.hysteresis).simulate(T), rtol=1e-12)
        np.testing.assert_allclose(SGPI(scaled, eps=1e-3).simulate(T),
                                   SGPI(PAPER.hysteresis, eps=1e-3 / s).simulate(T), rtol=1e-12)
    with pytest.raises(ValueError, match="scale"):
        idf.scaled_params(PAPER.hysteresis, 0.0)


def test_with_rho_free_the_scaling_direction_is_flat_up_to_the_eps_effect(record):
    T, _ = record
    v = np.zeros(11)
    v[[0, 3, 4, 7, 10]] = THETA[[0, 3, 4, 7, 10]]
    v[[8, 9]] = -THETA[[8, 9]]  # d/ds of scaled_params at s = 1
    slope = {}
    for eps in (1e-3, 1e-2):
        _, J = idf.sgpi_sensitivity(THETA, T, eps=eps)
        slope[eps] = np.linalg.norm(J @ v) / np.linalg.norm(v)
        assert slope[eps] < 1e-3 * np.linalg.svd(J, compute_uv=False)[0]
    assert slope[1e-2] > 5 * slope[1e-3]  # what is left comes from eps (it vanishes for the GPI)


# --- refinement and fitting -------------------------------------------------------------------
def test_refinement_recovers_the_truth_from_a_perturbed_start(record):
    T, y = record
    obj = idf.Objective(T, y, fixed={"rho": 10.0})
    z0 = obj.free_of(THETA) * (1 + 0.02 * np.random.default_rng(0).standard_normal(obj.dim))
    exact = idf.refine(obj, z0, jac="exact")
    assert obj(z0) > 1.0 and exact.cost < 1e-10
    np.testing.assert_allclose(obj.full(exact.x), THETA, rtol=1e-4)
    fd = idf.refine(obj, z0, jac="2-point")
    assert fd.cost < 1e-6


def test_refine_and_fit_refuse_the_non_smooth_gpi(record):
    T, y = record
    with pytest.raises(ValueError, match="SGPI"):
        idf.refine(idf.Objective(T, y, model="gpi"), np.ones(10))
    with pytest.raises(ValueError, match="refine_fit"):
        idf.fit(T, y, "gpi", refine_fit=True)


def test_fit_reaches_the_noise_level_and_is_deterministic(record):
    T, y0 = record
    y = y0 + 0.3 * np.random.default_rng(3).standard_normal(T.size)
    opts = idf.PSOOptions(n_particles=30, iters=80)
    a = idf.fit(T, y, seed=5, options=opts)
    b = idf.fit(T, y, seed=5, options=opts)
    assert a.params == b.params
    assert a.metrics["rmse"] < 0.35  # noise std 0.3: the fit explains everything but the noise
    assert a.cost <= a.cost_pso
    assert a.metrics == pytest.approx(__import__("sma_lab.metrics").metrics.fit_metrics(y, a.predict(T)))
    d = a.to_dict()
    assert {"model", "parameters", "rmse", "aae", "mrde_pct", "n_samples", "seed"} <= set(d)
    assert d["n_samples"] == T.size and d["seed"] == 5 and list(d["parameters"]) == list(HYSTERESIS_NAMES)


def test_regressor_fits_predicts_and_scores(record):
    T, y = record
    est = idf.HysteresisRegressor("gpi", options=idf.PSOOptions(n_particles=20, iters=40), seed=0)
    with pytest.raises(ValueError, match="fit"):
        est.predict(T)
    assert est.fit(T, y) is est
    assert est.predict(T).shape == T.shape
    assert est.result_.model == "gpi" and "refine" not in est.result_.wall_s
    assert 0.9 < est.score(T, y) <= 1.0


def test_a_warm_start_enters_the_swarm(record):
    T, y = record
    opts = idf.PSOOptions(n_particles=10, iters=1)
    cold = idf.fit(T, y, "gpi", fixed={"rho": 10.0}, options=opts, seed=0)
    warm = idf.fit(T, y, "gpi", fixed={"rho": 10.0}, options=opts, seed=0, start=PAPER.hysteresis)
    assert warm.history[0] < 1e-2 < cold.history[0]  # the truth is in the initial swarm


def test_widget_panel_refits_when_a_control_moves(record):
    from sma_lab.widgets import identify as id_panel

    T, y = record
    p = id_panel.make_panel(T, y, n_particles=8, iters=5, fixed={"rho": 10.0})
    first = p.data
    assert first["n_evals"] == 8 * 6 and first["history"].size == 6
    p.controls["iters"].value = 10
    assert p.data["history"].size == 11 and p.updates == 2
    p.controls["n_particles"].value = 12
    assert p.data["n_evals"] == 12 * 11
    p.controls["eps"].value = 0.1
    assert p.data["eps"] == pytest.approx(0.1)
    # a large eps pulls the smooth fit and its exact-max/min twin apart
    assert np.max(np.abs(p.data["y_fit"] - p.data["y_gpi"])) > np.max(np.abs(first["y_fit"] - first["y_gpi"]))
    assert id_panel.compute(T, y, 8, 5, 1e-3, fixed={"rho": 10.0})["metrics"] == first["metrics"]  # pure
    p.controls["eps"].value = 1e-3
    p.controls["iters"].value = 5
    p.controls["n_particles"].value = 8
    assert p.data["metrics"] == first["metrics"] and p.data["seed"] == 0
    p.controls["seed"].value = 3  # the seed is a control: another swarm, another path
    assert p.data["seed"] == 3 and not np.array_equal(p.data["history"], first["history"])


def test_a_pso_snapshot_is_the_shorter_run():
    from sma_lab.identify import PSOOptions, pso

    def fun(x):  # a bumpy bowl in 3-D, evaluated for the whole swarm at once
        return np.sum((x - 0.3) ** 2, axis=1) + 0.1 * np.sum(np.sin(9 * x) ** 2, axis=1)

    low, high = -np.ones(3), np.ones(3)
    opts = PSOOptions(n_particles=12, iters=40, stall_iters=1000)
    short = pso(fun, low, high, opts, seed=4)
    long = pso(fun, low, high, PSOOptions(n_particles=12, iters=80, stall_iters=1000), seed=4,
               snapshots=(40,))
    snap = long.snapshots[40]
    assert np.array_equal(snap.x, short.x) and snap.cost == short.cost and snap.n_evals == short.n_evals
    assert np.array_equal(snap.history, short.history) and np.array_equal(snap.pbest, short.pbest)
    assert long.cost <= snap.cost and long.n_iters == 80
    with pytest.raises(ValueError, match="snapshots must lie in"):
        pso(fun, low, high, opts, snapshots=(40,))
    with pytest.raises(ValueError, match="constant inertia"):
        pso(fun, low, high, PSOOptions(iters=80, inertia_end=0.2), snapshots=(40,))


# --- restarts and parameters on a bound ---------------------------------------------------------
def test_restarts_keep_the_best_of_the_seeds_runs(record):
    T, y0 = record
    y = y0 + 0.3 * np.random.default_rng(3).standard_normal(T.size)
    opts = idf.PSOOptions(n_particles=8, iters=15)  # a small swarm: its seeds end in different places
    singles = [idf.fit(T, y, seed=s, options=opts, max_nfev=5) for s in (4, 5, 6)]
    best = idf.fit(T, y, seed=4, options=opts, max_nfev=5, restarts=3)
    assert [r["seed"] for r in best.restarts] == [4, 5, 6]
    assert [r["mse"] for r in best.restarts] == pytest.approx([f.cost for f in singles])
    winner = min(singles, key=lambda f: f.cost)
    assert best.seed == winner.seed and best.params == winner.params and best.cost == winner.cost
    assert len({round(f.cost, 9) for f in singles}) > 1  # the test has a choice to make
    assert best.to_dict()["restarts"] == [dict(r) for r in best.restarts]
    with pytest.raises(ValueError, match="restarts"):
        idf.fit(T, y, seed=None, options=opts, restarts=2)
    with pytest.raises(ValueError, match="restarts"):
        idf.fit(T, y, seed=0, options=opts, restarts=0)


def test_a_parameter_pinned_by_the_box_is_reported_on_its_bound(record):
    T, y = record
    d = idf.bounds_preset((T.min(), T.max()), (y.min(), y.max()), rho=10.0).as_dict()
    true_c = THETA[HYSTERESIS_NAMES.index("c")]
    d["c"] = (0.0, 0.5 * true_c)  # the data want c = Table 1's, the box stops it at half
    res = idf.fit(T, y, fixed={"rho": 10.0}, bounds=idf.Bounds.from_dict(d),
                  options=idf.PSOOptions(n_particles=20, iters=40), seed=0)
    assert "c (upper)" in res.on_bound
    free = idf.fit(T, y, fixed={"rho": 10.0}, options=idf.PSOOptions(n_particles=20, iters=40), seed=0)
    assert not any(n.startswith("c ") for n in free.on_bound)


def test_a_bound_the_data_do_not_set_is_extended_and_the_fit_continued_from_where_it_stopped(record):
    T, y = record
    d = idf.bounds_preset((T.min(), T.max()), (y.min(), y.max()), rho=10.0).as_dict()
    true_c = THETA[HYSTERESIS_NAMES.index("c")]
    d["c"] = (0.0, 0.5 * true_c)  # the data want Table 1's c: the box stops it at half
    box = idf.Bounds.from_dict(d)
    kw = {"fixed": {"rho": 10.0}, "bounds": box, "options": idf.PSOOptions(n_particles=20, iters=40),
          "seed": 0}
    pinned = idf.fit(T, y, **kw)
    assert "c (upper)" in pinned.on_bound and pinned.extensions == () and pinned.bounds == box
    ext = idf.fit(T, y, **kw, extend=3)
    first = ext.extensions[0]
    assert first["round"] == 1 and any(m.startswith("c (upper)") for m in first["extended"])
    assert not any(n.startswith("c ") for n in ext.on_bound)  # c ends inside the extended box
    assert ext.cost < pinned.cost and ext.params.c > 0.5 * true_c
    assert ext.bounds.as_dict()["c"][1] > 0.5 * true_c  # the box the last round searched
    assert ext.provenance()["extensions"] == [dict(e) for e in ext.extensions]
    assert ext.seed == 0 and first["seed"] == 1  # the restart it descends from; the continuation's
    with pytest.raises(ValueError, match="extend"):
        idf.fit(T, y, **kw, extend=-1)


def test_the_models_own_bounds_are_never_extended():
    from sma_lab.identify.fit import MODEL_BOUNDS, _extendable, _extended

    box = idf.bounds_preset((20.0, 110.0), (80.0, 153.0), rho=10.0)
    wider, moved = _extended(box, ["b0 (upper)", "b3 (lower)"])
    lo, hi = box.as_dict()["b0"]
    assert wider.as_dict()["b0"] == (lo, hi + (hi - lo))  # moved out by the box's width
    lo3, hi3 = box.as_dict()["b3"]
    assert wider.as_dict()["b3"] == (lo3 - (hi3 - lo3), hi3)
    assert moved[0].startswith("b0 (upper)") and len(moved) == 2
    # amplitudes and slopes > 0, thresholds and the weights' decay >= 0: the model's, not the box's
    assert {("a0", "lower"), ("b0", "lower"), ("a1", "lower"), ("b1", "lower"), ("c", "lower"),
            ("tau", "lower")} <= MODEL_BOUNDS
    # what the extension loop moves: the box's sides only
    assert _extendable(["tau (lower)", "b0 (upper)", "c (lower)", "b3 (lower)", "a1 (lower)"]) == \
        ["b0 (upper)", "b3 (lower)"]
    assert _extendable(["c (upper)", "tau (upper)"]) == ["c (upper)", "tau (upper)"]


def test_the_rigs_controller_model_ends_inside_its_box():
    # No parameter on its bound: the rig's identification run ended with b0 on the preset's 4 s;
    # continued in a wider box it ends inside at the same fit (0.456 -> 0.455 N/m) and the same holds
    ident = pipeline.identify_rig()
    fit = ident.sgpi_fit
    assert fit["on_bound"] == [] and fit["extensions"]
    assert fit["extensions"][0]["extended"][0].startswith("b0 (upper)")
    assert ident.sgpi_rmse < 0.46


def test_table_2s_headline_fit_takes_the_best_of_its_restarts_and_ends_inside_its_box():
    from sma_lab.io import load_rig_csv

    rec = load_rig_csv()
    res = idf.fit(rec.temperature_degC, rec.stiffness_N_per_m, "sgpi", fixed=idf.PAPER_FIXED, seed=0,
                  restarts=idf.HEADLINE_RESTARTS)
    # seed 0 alone ends in a worse basin with b0 and tau on their bounds (0.81 N/m)
    first = res.restarts[0]
    assert first["on_bound"] and first["mse"] > res.cost
    assert res.on_bound == () and res.metrics["rmse"] < 0.7
