"""Robustness of the EKF-MPC against the PID (notebook 07): the grid, and its reading in numbers.

The question: over which SGPI smoothing eps of the controller's model, prediction horizons Np
and plant noise levels does the EKF-MPC keep a lower tracking error than the PID, on which
plants, and how sure can we be? Each cell of the study compares the two controllers on the same
noise realisations (sma_lab.sweep: common random numbers), so the seed-by-seed differences
are paired and their t interval is much narrower than the two controllers' own spreads.

``robustness_grid(size)`` is the grid: ``"small"`` (the notebook's default, minutes on two
cores) runs two slices, eps x Np at nominal noise on the paper's plant and noise x plant at the
default eps and Np; ``"full"`` is the class-sized factorial
(10 seeds x 5 eps x 4 Np x 3 noise levels x 3 plants: 1,800 EKF-MPC runs, and the PID once per
plant, noise level and seed). ``verdicts`` turns a paired-difference table into sentences.
"""

from __future__ import annotations

import math

from .._checks import check_choice

# the plants of the study: the paper's model, the default rig, and a rig with a thinner wire
# (softer spring, faster and more sensitive thermal response: sma_lab.plants.rig docstring)
PLANTS = {"paper": {"plant": "paper"}, "rig": {"plant": "rig"},
          "rig, 0.7 mm wire": {"plant": "rig", "rig.d_wire": 0.7e-3}}
NOMINAL = {"eps": 1e-3, "Np": 15, "noise_scale": 1.0}  # the paper's eps and Np; the plant's own noise

SIZES = {
    "small": {"seeds": 2, "step_s": 5.0, "eps": [1e-3, 1e-2], "Np": [5, 15], "noise_scale": [1.0, 2.0],
              "plants": ["paper", "rig"], "heat_plants": ["paper"], "factorial": False},
    "full": {"seeds": 10, "step_s": 40.0, "eps": [1e-4, 1e-3, 3e-3, 1e-2, 3e-2], "Np": [5, 10, 15, 20],
             "noise_scale": [0.5, 1.0, 2.0], "plants": list(PLANTS), "heat_plants": list(PLANTS),
             "factorial": True},
}


def robustness_grid(size: str = "small") -> dict:
    """The robustness study as a sweep grid (sma_lab.sweep).

    Parameters
    ----------
    size : str
        'small' (two slices through the design, the notebook's default) or 'full' (the factorial).

    Returns
    -------
    dict
        The grid: parts per plant; the controller varies over EKF-MPC and PID (the PID points
        ignore eps and Np, so each runs once per plant, noise level and seed).
    """
    s = SIZES[check_choice("size", size, tuple(SIZES))]
    parts = []
    for name in s["plants"]:
        plant = PLANTS[name]
        if s["factorial"]:
            parts.append({"fixed": plant, "vary": {"controller": ["EKF-MPC", "PID"], "eps": s["eps"],
                                                   "Np": s["Np"], "noise_scale": s["noise_scale"]}})
            continue
        if name in s["heat_plants"]:
            parts.append({"fixed": {**plant, "noise_scale": NOMINAL["noise_scale"]},
                          "vary": {"controller": ["EKF-MPC", "PID"], "eps": s["eps"], "Np": s["Np"]}})
        parts.append({"fixed": {**plant, "eps": NOMINAL["eps"], "Np": NOMINAL["Np"]},
                      "vary": {"controller": ["EKF-MPC", "PID"], "noise_scale": s["noise_scale"]}})
    return {"name": f"robustness-{size}", "description": "EKF-MPC against PID over eps, Np, noise and plants",
            "kind": "closed_loop", "fixed": {"step_s": s["step_s"]}, "seeds": s["seeds"], "parts": parts}


def plant_labels(table):
    """A plant name per row of a sweep table: the PLANTS key it matches, else 'rig (...)'.

    Parameters
    ----------
    table : pandas.DataFrame
        A closed-loop sweep table.

    Returns
    -------
    pandas.Series
        The labels.
    """
    rig_cols = [c for c in table.columns if c.startswith("rig.")]

    def label(row):
        set_ = {c: row[c] for c in rig_cols if row[c] == row[c] and row[c] is not None}
        for name, spec in PLANTS.items():
            if spec["plant"] == row["plant"] and set_ == {k: v for k, v in spec.items() if k != "plant"}:
                return name
        return f"{row['plant']} (" + ", ".join(f"{k[4:]}={v:g}" for k, v in set_.items()) + ")"

    return table.apply(label, axis=1)


def verdicts(diff, by, a: str = "EKF-MPC", b: str = "PID", metric: str = "RMSE") -> list[str]:
    """One sentence per row of a paired-difference table (sma_lab.sweep.paired_difference).

    Parameters
    ----------
    diff : pandas.DataFrame
        The paired differences (columns diff, ci_low, ci_high, n, a_ahead, b_ahead).
    by : sequence of str
        The columns that name a row.
    a, b : str
        The controllers compared (a - b).
    metric : str
        The metric's name in the sentences.

    Returns
    -------
    list of str
        "where: a ahead / b ahead / no clear winner, difference d [lo, hi] N/m over n seeds".
    """
    out = []
    for _, r in diff.iterrows():
        where = ", ".join(f"{k}={_fmt(r[k])}" for k in by)
        if r["a_ahead"]:
            who = f"{a} ahead"
        elif r["b_ahead"]:
            who = f"{b} ahead"
        else:
            who = "no clear winner"
        ci = ("no interval (one seed)" if not math.isfinite(r["ci_low"])
              else f"95% CI [{r['ci_low']:+.3f}, {r['ci_high']:+.3f}]")
        out.append(f"{where}: {who}; {metric} {a} - {b} = {r['diff']:+.3f} N/m, {ci}, {int(r['n'])} seeds")
    return out


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)
