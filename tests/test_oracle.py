"""The batch simulators against the plants, and the Oracle against the controllers it starts from."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from sma_lab import pipeline as pl
from sma_lab.control.oracle import OracleSettings, oracle_run, piece_edges, search_step
from sma_lab.loop import Scenario, run
from sma_lab.params import PAPER
from sma_lab.plants.batch import batch_simulator
from sma_lab.plants.paper import PaperPlant, batch_step
from sma_lab.plants.rig import DEFAULT_RIG, Rig


def _plants():
    return [PaperPlant(PAPER, seed=7), Rig(DEFAULT_RIG, seed=7),
            Rig(DEFAULT_RIG.with_(C_A=10.0, C_M=8.0), seed=2)]


@pytest.mark.parametrize("plant", _plants(), ids=["paper", "rig", "rig-stress"])
def test_batch_simulator_equals_plant_step_with_the_same_noise(plant):
    rng = np.random.default_rng(0)
    plant.reset()
    for _ in range(40):  # somewhere into a run: heated, partial loops
        plant.step(float(rng.uniform(0.0, 1.0)))
    n = 120
    # inputs that heat, cool, reverse and leave the supply's range (clipped like step clips)
    U = np.vstack([rng.uniform(-0.2, 1.2, n), np.repeat(rng.uniform(0, 1, 6), 20), np.zeros(n), np.ones(n)])
    before = copy.deepcopy(plant)  # the plant as the batch finds it (its noise generator too)
    sim = batch_simulator(plant, n)
    Y = sim.simulate(U)
    for i in range(U.shape[0]):
        twin = copy.deepcopy(plant)
        y = [twin.true_state().y]
        for k in range(n - 1):
            twin.step(float(U[i, k]))
            y.append(twin.true_state().y)
        np.testing.assert_allclose(Y[i], y, rtol=0, atol=1e-12)
    # the batch leaves the plant as it was: the same state, and the same next step (the same noise)
    np.testing.assert_array_equal(np.asarray(plant.true_state().x), np.asarray(before.true_state().x))
    assert plant.step(0.5) == before.step(0.5)


def test_paper_batch_step_is_the_models_step_for_one_state_and_a_batch():
    from sma_lab.models.statespace import StateSpaceModel

    m = StateSpaceModel(PAPER)
    x = m.step(m.initial_state(), 0.7)
    assert np.array_equal(batch_step(m, x, 0.3), m.step(x, 0.3))
    X = np.vstack([x, m.step(x, 1.0)])
    out = batch_step(m, X, np.array([0.3, 0.0]))
    np.testing.assert_allclose(out[0], m.step(X[0], 0.3), atol=1e-12)
    np.testing.assert_allclose(out[1], m.step(X[1], 0.0), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        batch_step(m, np.zeros(5), 0.0)


def test_piece_edges_cover_the_step_finely_first():
    e = piece_edges(400, 16)
    assert e[0] == 0 and e[-1] == 400 and np.all(np.diff(e) > 0)
    assert len(e) - 1 <= 16 and np.diff(e)[0] == 1 and np.diff(e)[-1] > 50
    assert list(piece_edges(3, 16)) == [0, 1, 2, 3]


def test_search_step_is_never_worse_than_its_starts_and_improves_a_bad_one():
    plant = Rig(DEFAULT_RIG, seed=0)
    plant.reset()
    n = 60
    sim = batch_simulator(plant, n)
    starts = [np.zeros(n), np.full(n, 0.5)]
    own = [float(np.sqrt(np.mean((sim.simulate(u[None])[0] - 100.0) ** 2))) for u in starts]
    res = search_step(sim, 100.0, starts, (0.0, 1.0), OracleSettings(iters=8), 0.1)
    assert res["rmse"] <= min(own) + 1e-12
    assert res["rmse"] < 0.9 * min(own)
    assert res["u"].shape == (n,) and np.all((res["u"] >= 0) & (res["u"] <= 1))
    np.testing.assert_allclose(sim.simulate(res["u"][None])[0], res["y"], atol=1e-12)


class _Hold:
    """A controller that holds one input (a poor one, for the Oracle to beat)."""

    name = "Hold"

    def __init__(self, u):
        self.u = u

    def reset(self):
        pass

    def step(self, reading, y_ref):
        return self.u, {}


@pytest.mark.parametrize("mode", ["paper", "rig"])
def test_oracle_is_never_worse_than_any_controller_on_any_step(mode):
    from sma_lab.control.pid import PIDGains, StiffnessPID

    if mode == "paper":
        fac = lambda: PaperPlant(PAPER, seed=3)  # noqa: E731
        levels = (80.0, 100.0, 130.0, 95.0)
    else:
        fac = lambda: Rig(DEFAULT_RIG, seed=3)  # noqa: E731
        levels = (80.0, 105.0, 140.0, 100.0)
    sc = Scenario(levels=levels, step_s=4.0, Ts=0.1)
    lim = fac().limits
    ctrls = {"PID": StiffnessPID(PIDGains(0.05, 1.0), 0.1, lim), "Hold": _Hold(0.4)}
    recs = {n: run(c, fac(), sc) for n, c in ctrls.items()}
    o = oracle_run(fac, recs, OracleSettings(iters=4))
    own = {n: r.metrics()["steps"] for n, r in recs.items()}
    assert len(o["steps"]) == len(levels) - 1
    for j, s in enumerate(o["steps"]):
        for n in recs:
            assert s["rmse"] <= own[n][j]["rmse"] + 1e-9, (n, j)
        assert set(pl.metrics.STEP_KEYS) <= set(s)
    assert o["average"]["rmse"] < min(m["average"]["rmse"] for m in (r.metrics() for r in recs.values()))
    quick = oracle_run(fac, recs, OracleSettings(iters=2, all_starts=False))
    for j, s in enumerate(quick["steps"]):
        assert all(s["rmse"] <= own[n][j]["rmse"] + 1e-9 for n in recs)
