"""The fit metrics of Table 2 (sma_lab.metrics), checked on hand-computed cases."""

import numpy as np
import pytest

from sma_lab.metrics import aae, fit_metrics, mrde_pct, rmse

MEASURED = np.array([0.0, 1.0, 2.0, 3.0])
MODEL = np.array([0.0, 1.0, 2.0, 5.0])  # one error of +2


def test_rmse_aae_mrde_by_hand():
    assert rmse(MEASURED, MODEL) == pytest.approx(np.sqrt(4 / 4))
    assert aae(MEASURED, MODEL) == pytest.approx(2 / 4)
    assert mrde_pct(MEASURED, MODEL) == pytest.approx(2 / 3 * 100)
    assert fit_metrics(MEASURED, MODEL) == {"rmse": rmse(MEASURED, MODEL), "aae": aae(MEASURED, MODEL),
                                            "mrde_pct": mrde_pct(MEASURED, MODEL)}


def test_mrde_divides_by_the_measured_range_not_the_models():
    # swapping the roles changes the range from 3 to 5
    assert mrde_pct(MODEL, MEASURED) == pytest.approx(2 / 5 * 100)


def test_errors_are_symmetric_in_sign_and_rmse_bounds_aae():
    rng = np.random.default_rng(0)
    y0 = rng.normal(size=50)
    e = rng.normal(size=50)
    assert rmse(y0, y0 + e) == pytest.approx(rmse(y0, y0 - e))
    assert aae(y0, y0 + e) <= rmse(y0, y0 + e)
    assert rmse(y0, y0) == 0.0 and mrde_pct(y0, y0) == 0.0


def test_bad_inputs_are_rejected():
    with pytest.raises(ValueError, match="equal-length"):
        rmse(MEASURED, MODEL[:3])
    with pytest.raises(ValueError, match="NaN"):
        aae(MEASURED, np.r_[MODEL[:3], np.nan])
    with pytest.raises(ValueError, match="constant"):
        mrde_pct(np.ones(4), MODEL)
