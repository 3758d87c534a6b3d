"""`sma-lab reproduce` section "ekf": Tables 3 and 4, the Figure 11 convergence times, Figure 10."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..estimation import R_READINGS
from ..models.statespace import StateSpaceModel
from ..studies.estimation import figure10_data, init_study, summarize, table3_study, table4_study
from ..viz import draw_figure10, new_figure, savefig


def reproduce_section(out_dir, quick: bool) -> dict:
    """`sma-lab reproduce` section "ekf": Tables 3 and 4 and the Figure 11 convergence times as
    means over seeds (20 seeds, 3 with quick), plus the Figure 10 plot (ekf_figure10.png).

    Excitation read with t as the sample index (paper_excitation); Table 4 and the convergence
    times use R_c = diag(0.5^2, 0.5^2), the reading Table 3 fits; P0 = default_P0()."""
    model = StateSpaceModel()
    n = 3 if quick else 20
    seeds = range(n)
    t3 = {key: summarize(table3_study(model, seeds, r)) for key, r in R_READINGS.items()}
    t4 = table4_study(model, seeds)
    ini = init_study(model, seeds)
    _figure10(model, Path(out_dir) / "ekf_figure10.png")

    def mean(v):
        return float(np.mean(v))

    return {
        "seeds": n,
        "table3": {key: {k: v["mean"] for k, v in s.items() if k != "w_norm"} for key, s in t3.items()},
        "table4": {f"{q:g}": {k: mean([r[k] for r in rows]) for k in ("T", "y", "w_norm")}
                   for q, rows in t4.items()},
        "init_convergence_s": {f"{g:g}": mean(ts) for g, ts in ini.items()},
    }


def _figure10(model: StateSpaceModel, path) -> None:
    """Figure 10 (seed 0, R std 0.5) as a PNG at path."""
    fig = new_figure(figsize=(10, 7))  # no pyplot, no backend switch (sma_lab.viz)
    draw_figure10(fig, figure10_data(model, seed=0, r_std=0.5))
    savefig(fig, path)
