"""sma_lab.studies.identification: the scaling valley and the spread of fits over seeds."""

import numpy as np
import pytest

from sma_lab import identify as idf
from sma_lab.models import thermal
from sma_lab.models.hysteresis import SGPI
from sma_lab.params import PAPER
from sma_lab.studies import identification as ids


@pytest.fixture(scope="module")
def record():
    u = np.r_[np.ones(60), np.zeros(100)]
    T = thermal.simulate(PAPER.thermal, u, 20.0)[:-1]
    return T, SGPI(PAPER.hysteresis).simulate(T)


def test_the_valley_is_flat_for_the_gpi_nearly_flat_for_the_sgpi_and_steep_across(record):
    T, y = record
    v = ids.scaling_valley(PAPER.hysteresis, T, y, [0.5, 1.0, 2.0])
    assert v["sgpi"][1] == pytest.approx(0.0, abs=1e-20)  # the record is the SGPI of these parameters
    assert np.ptp(v["gpi"]) <= 1e-9 * v["gpi"].max()       # exactly invariant
    assert v["sgpi"].max() < 0.01 * v["a0_only"].max()     # along the valley vs across it
    assert v["a0_only"][0] > 1.0 and v["a0_only"][2] > 1.0


def test_the_valley_rejects_bad_scales(record):
    T, y = record
    for bad in ([], [1.0, 0.0], [np.nan], [[1.0]]):
        with pytest.raises(ValueError, match="scales"):
            ids.scaling_valley(PAPER.hysteresis, T, y, bad)


def test_seed_spread_flags_a_parameter_held_at_the_top_of_the_box(record):
    T, y = record
    box = idf.bounds_preset((T.min(), T.max()), (y.min(), y.max()), rho=10.0).as_dict()
    box["a0"] = (box["a0"][0], 0.5 * PAPER.hysteresis.a0)  # the truth lies above the box
    opts = idf.PSOOptions(n_particles=20, iters=30)
    box = idf.Bounds.from_dict(box)
    sp = ids.seed_spread(T, y, [0, 1, 2], options=opts, fixed=idf.PAPER_FIXED, bounds=box)
    assert "a0" in sp.at_upper_bound and "rho" not in sp.at_upper_bound
    assert sp.params.shape == (3, 11) and sp.in_best[np.argmin(sp.costs)]
    assert sp.spread_all[8] == 0.0  # rho is held fixed


def test_a_fit_records_the_box_it_searched(record):
    T, y = record
    opts = idf.PSOOptions(n_particles=10, iters=2)
    f = idf.fit(T, y, "gpi", fixed=idf.PAPER_FIXED, options=opts)
    assert f.bounds == idf.bounds_preset((T.min(), T.max()), (y.min(), y.max()), rho=10.0)
    narrow = idf.Bounds.from_dict({**f.bounds.as_dict(), "c": (0.0, 0.01)})
    assert idf.fit(T, y, "gpi", fixed=idf.PAPER_FIXED, options=opts, bounds=narrow).bounds == narrow


def test_seed_spread_needs_two_seeds(record):
    T, y = record
    with pytest.raises(ValueError, match="2 seeds"):
        ids.seed_spread(T, y, [0])


def test_the_best_weights_recover_any_density_of_the_same_operators(record):
    T, _ = record
    hp = PAPER.hysteresis
    model = SGPI(hp)
    _, W = model.simulate(T, return_states=True)
    p_other = np.linspace(2.0, 20.0, model.n_ops)  # a rising density, unlike eq. 12's decaying one
    y = W @ p_other
    out = ids.best_weights(hp, T, y)
    assert out["weights"] == pytest.approx(p_other, rel=1e-6)
    assert out["rmse"] < 1e-8
    assert out["rmse_given"] > 1.0  # the exponential density cannot draw it


def test_the_best_weights_fit_from_start_and_never_lose_to_the_given_ones(record):
    T, y = record
    rng = np.random.default_rng(0)
    y_noisy = y + rng.normal(0.0, 0.5, y.size)
    out = ids.best_weights(PAPER.hysteresis, T, y_noisy, start=100)
    assert out["rmse"] <= out["rmse_given"] + 1e-12
    assert out["weights"].shape == (11,) and np.all(out["weights"] >= 0)
    # fitted on the later samples only, the first 100 do not count
    y_bad_start = y_noisy.copy()
    y_bad_start[:100] += 50.0
    later = ids.best_weights(PAPER.hysteresis, T, y_bad_start, start=100)
    assert later["weights"] == pytest.approx(out["weights"])


def test_the_best_weights_refuse_bad_records(record):
    T, y = record
    with pytest.raises(ValueError, match="same length"):
        ids.best_weights(PAPER.hysteresis, T, y[:-1])
    with pytest.raises(ValueError, match="NaN"):
        ids.best_weights(PAPER.hysteresis, T, np.r_[y[:-1], np.nan])
    with pytest.raises(ValueError, match="start"):
        ids.best_weights(PAPER.hysteresis, T, y, start=T.size)
