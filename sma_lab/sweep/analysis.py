"""Analysis of a sweep's table: means with t intervals, paired differences over common random
numbers, scores.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import check_number
from .registry import KINDS


# --- analysis ----------------------------------------------------------------------------------------
def _t_interval(v: np.ndarray, level: float) -> tuple[float, float, float]:
    from scipy import stats

    v = v[np.isfinite(v)]
    n = v.size
    if n == 0:
        return math.nan, math.nan, math.nan
    m = float(v.mean())
    if n < 2:
        return m, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * v.std(ddof=1) / math.sqrt(n))
    return m, m - half, m + half


def summarize(table, by, metric: str = "rmse", level: float = 0.95):
    """Mean and t confidence interval of a metric per group of the ok rows.

    Parameters
    ----------
    table : pandas.DataFrame
        A sweep's table.
    by : sequence of str
        The grouping columns (e.g. ["plant", "noise_scale", "controller"]).
    metric : str
        The metric column.
    level : float
        Confidence level of the interval, in [0.5, 1).

    Returns
    -------
    pandas.DataFrame
        One row per group: the by columns, n, mean, std, ci_low, ci_high.
    """
    import pandas as pd

    by = [by] if isinstance(by, str) else list(by)
    check_number("level", level, lo=0.5, hi=0.999999)
    ok = table[table["status"] == "ok"]
    out = []
    for key, g in ok.groupby(by, dropna=False, sort=True):
        v = g[metric].to_numpy(float)
        m, lo, hi = _t_interval(v, level)
        key = key if isinstance(key, tuple) else (key,)
        out.append({**dict(zip(by, key, strict=True)), "n": int(np.isfinite(v).sum()), "mean": m,
                    "std": float(np.std(v, ddof=1)) if v.size > 1 else math.nan, "ci_low": lo, "ci_high": hi})
    return pd.DataFrame(out, columns=[*by, "n", "mean", "std", "ci_low", "ci_high"])


def paired_difference(table, by, metric: str = "rmse", a: str = "EKF-MPC", b: str = "PID",
                      level: float = 0.95):
    """Controller a minus controller b on a metric, paired over common random numbers.

    Each row of a is paired with the rows of b that have the same values of every knob that
    applies to b except the controllers' own (plant, noise, scenario, seed: the same noise
    realisation), so settings of a alone (Np, eps, ...) share one b row; a b whose own knobs vary
    (kp_scale, ...) gives each a row several partners. Lower is better for the error metrics, so a negative
    difference means a is ahead.

    Parameters
    ----------
    table : pandas.DataFrame
        A sweep's table of closed-loop points with both controllers.
    by : sequence of str
        The columns to report per group (e.g. ["plant", "eps", "Np"]); the seeds are averaged.
    metric : str
        The metric column.
    a, b : str
        The two controllers.
    level : float
        Confidence level of the t interval on the mean difference.

    Returns
    -------
    pandas.DataFrame
        by columns, n (pairs), mean_a, mean_b, diff, ci_low, ci_high, a_ahead (ci_high < 0),
        b_ahead (ci_low > 0).
    """
    import pandas as pd

    by = [by] if isinstance(by, str) else list(by)
    ok = table[table["status"] == "ok"]
    ra, rb = ok[ok["controller"] == a], ok[ok["controller"] == b]
    if ra.empty or rb.empty:
        raise ValueError(f"paired_difference needs ok rows of both {a!r} and {b!r}")
    knobs = KINDS["closed_loop"].knobs
    pair_on = [c for c, k in knobs.items()
               if c in table.columns and k.role != "method" and rb[c].notna().any()]
    merged = ra.merge(rb[[*pair_on, metric]], on=pair_on, suffixes=("_a", "_b"), how="inner")
    if merged.empty:
        raise ValueError(f"no row of {a!r} has a {b!r} row with the same {', '.join(pair_on)}")
    rows = []
    for key, g in merged.groupby(by, dropna=False, sort=True):
        d = (g[f"{metric}_a"] - g[f"{metric}_b"]).to_numpy(float)
        m, lo, hi = _t_interval(d, level)
        key = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(by, key, strict=True)), "n": int(np.isfinite(d).sum()),
                     "mean_a": float(g[f"{metric}_a"].mean()), "mean_b": float(g[f"{metric}_b"].mean()),
                     "diff": m, "ci_low": lo, "ci_high": hi,
                     "a_ahead": bool(hi < 0), "b_ahead": bool(lo > 0)})
    return pd.DataFrame(rows)


