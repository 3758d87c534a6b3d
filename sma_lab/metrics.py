"""Error metrics.

Fit metrics exactly as the paper's Table 2 defines them, with y0 the measured and y the model
output (both N/m, or the data's own unit):

    RMSE = sqrt(mean((y0 - y)^2))      AAE = mean(|y0 - y|)
    MRDE = max|y - y0| / (max y0 - min y0) x 100 %
"""

from __future__ import annotations

import numpy as np


def _pair(y_measured, y_model):
    y0 = np.asarray(y_measured, dtype=float)
    y = np.asarray(y_model, dtype=float)
    if y0.shape != y.shape or y0.ndim != 1 or y0.size == 0:
        raise ValueError(f"measured and model outputs must be equal-length 1-D arrays, got {y0.shape} and {y.shape}")
    if not (np.all(np.isfinite(y0)) and np.all(np.isfinite(y))):
        raise ValueError("outputs contain NaN or inf")
    return y0, y


def rmse(y_measured, y_model) -> float:
    """Root mean square error (Table 2)."""
    y0, y = _pair(y_measured, y_model)
    return float(np.sqrt(np.mean((y0 - y) ** 2)))


def aae(y_measured, y_model) -> float:
    """Average absolute error (Table 2)."""
    y0, y = _pair(y_measured, y_model)
    return float(np.mean(np.abs(y0 - y)))


def mrde_pct(y_measured, y_model) -> float:
    """Maximum relative deviation error in % of the measured range (Table 2)."""
    y0, y = _pair(y_measured, y_model)
    span = float(np.max(y0) - np.min(y0))
    if span <= 0:
        raise ValueError("MRDE needs a measured output that is not constant")
    return float(np.max(np.abs(y - y0)) / span * 100.0)


def fit_metrics(y_measured, y_model) -> dict:
    """{"rmse", "aae", "mrde_pct"} of a fit."""
    return {"rmse": rmse(y_measured, y_model), "aae": aae(y_measured, y_model),
            "mrde_pct": mrde_pct(y_measured, y_model)}
