"""Panels and figures of notebooks 04 (observability) and 05 (EKF).

Each compute function is pure (parameters -> dict of arrays and numbers) and is what the tests
drive; the draw functions only plot a dict. Notebook 05's panel drives Figure 10, whose data and
drawing live below the widgets (sma_lab.studies.estimation.figure10_data,
sma_lab.viz.draw_figure10).
"""

from __future__ import annotations

import numpy as np

from .. import observability as ob
from ..models.statespace import StateSpaceModel
from ..params import PAPER
from ..studies.estimation import figure10_data
from ..viz import draw_figure10
from . import Panel


# --- notebook 04 ---------------------------------------------------------------------------------
def observability_data(mean: float = 0.5, amplitude: float = 0.5, period: float = 2.0, eps: float = 1e-3,
                       window: int = 30, duration: float = 40.0, rtol: float = 1e-6) -> dict:
    """A sine input u = mean + amplitude sin(2 pi t / period) [A^2] from 20 degC, and the
    observability of the operators (Appendix A, ``window``-step O_w) and of the full state."""
    model = StateSpaceModel(PAPER.with_(eps=float(eps)))
    N = int(round(duration / model.thermal.Ts))
    u = ob.sine_input(N, model.thermal.Ts, mean, amplitude, period)
    x = ob.trajectory(model, u)
    F = ob.jacobians(model, x)
    po = ob.operator_observability(model, x, window=int(window), rtol=rtol)
    ps = ob.state_observability(model, x, window=int(window), rtol=rtol)
    t = np.arange(N) * model.thermal.Ts
    return {"t": t, "u": u, "T": x[:, 0], "y": x[:, 1:] @ model.p, "lam": ob.retention_rates(F),
            "t_win": t[po.k], "rank_w": po.rank, "rank_x": ps.rank, "sv_w": po.sv,
            "forgotten_w": po.forgotten, "n_ops": model.n_ops, "nx": model.nx, "window": int(window),
            "frac_full_w": float(np.mean(po.rank == model.n_ops)),
            "frac_full_x": float(np.mean(ps.rank == model.nx))}


def draw_observability(fig, d: dict) -> None:
    ax = fig.subplots(2, 2, sharex=True).ravel()
    ax[0].plot(d["t"], d["T"], color="0.2")
    ax[0].set(ylabel="T [degC]", title="temperature")
    im = ax[1].imshow(d["lam"].T, aspect="auto", origin="lower", cmap="viridis", vmin=0, vmax=1,
                      extent=[d["t"][0], d["t"][-1], 0.5, d["n_ops"] + 0.5], interpolation="nearest")
    fig.colorbar(im, ax=ax[1], label="lambda_i")
    ax[1].set(ylabel="operator i", title="retention rate (0 saturated, 1 elastic)")
    ax[2].step(d["t_win"], d["rank_w"], where="post", label=f"O_w (operators, {d['window']} steps)")
    ax[2].step(d["t_win"], d["rank_x"], where="post", label="O (full state)")
    ax[2].axhline(d["n_ops"], color="0.5", ls=":")
    ax[2].axhline(d["nx"], color="0.5", ls="--")
    ax[2].set(xlabel="window start [s]", ylabel="numerical rank", ylim=(0, d["nx"] + 0.5))
    ax[2].legend(loc="lower right", fontsize=8)
    sv = np.clip(d["sv_w"], 1e-18, None)
    ax[3].semilogy(d["t_win"], sv, lw=0.8)
    ax[3].set(xlabel="window start [s]", ylabel="singular values of O_w", ylim=(1e-18, 1e3))
    fig.tight_layout()


def observability_panel(**initial) -> Panel:
    """Widgets: input mean, amplitude and period, eps (log slider), window length."""
    import ipywidgets as w

    v = {"mean": 0.5, "amplitude": 0.5, "period": 2.0, "eps": 1e-3, "window": 30, **initial}
    style = {"description_width": "initial"}
    controls = {
        "mean": w.FloatSlider(value=v["mean"], min=0.0, max=1.0, step=0.05, description="u mean",
                              style=style),
        "amplitude": w.FloatSlider(value=v["amplitude"], min=0.0, max=0.5, step=0.05, description="amplitude",
                                   style=style),
        "period": w.FloatLogSlider(value=v["period"], base=10, min=-0.5, max=1.7, step=0.05,
                                   description="period [s]", style=style),
        "eps": w.FloatLogSlider(value=v["eps"], base=10, min=-5, max=-1, step=0.25, description="eps",
                                style=style),
        "window": w.IntSlider(value=v["window"], min=5, max=60, step=1, description="window", style=style),
    }
    return Panel(controls=controls, compute=observability_data, draw=draw_observability, figsize=(11, 6))


# --- notebook 05 ---------------------------------------------------------------------------------
def ekf_panel_data(r_std: float = 0.5, q_std_w: float = 0.01, ratio: float = 1.0, T_guess: float = 20.0,
                   seed: int = 0) -> dict:
    """One run of the paper's EKF experiment with the filter's Q_a/R_a ratio as the one tuning knob.

    Only the ratio of Q_a to R_a shapes the estimates (scale both, and P0, by the same factor and
    the gain, hence every estimate, is unchanged); the ratio is split evenly here,
    Q_a = sqrt(ratio) Q and R_a = R / sqrt(ratio), so ratio = 1 is the matched filter. The
    split changes P and the NIS, not the estimates (notebook 05 shows it).

    Parameters
    ----------
    r_std : float
        True measurement noise std of both sensors [degC and N/m].
    q_std_w : float
        True process noise std of the operator states [operator units per sample].
    ratio : float
        (Q_a/R_a) / (Q/R): the filter's process-to-measurement ratio relative to the truth's, > 0.
    T_guess : float
        The filter's initial temperature guess [degC].
    seed : int
        Noise seed.

    Returns
    -------
    dict
        As sma_lab.studies.estimation.figure10_data, plus "ratio".
    """
    ratio = float(ratio)
    if not (np.isfinite(ratio) and ratio > 0):
        raise ValueError(f"ratio must be a finite number > 0, got {ratio!r}")
    d = figure10_data(seed=seed, r_std=r_std, q_std_w=q_std_w, q_scale=np.sqrt(ratio),
                      r_scale=1 / np.sqrt(ratio), T_guess=T_guess)
    d["ratio"] = ratio
    return d


def ekf_panel(**initial) -> Panel:
    """Widgets: the true measurement and operator process noise, the filter's Q_a/R_a ratio (one
    knob: only the ratio changes the estimates) and its initial temperature guess.

    Parameters
    ----------
    **initial
        Initial values of r_std, q_std_w, ratio, T_guess (ekf_panel_data).

    Returns
    -------
    Panel
        The panel; its data as from ekf_panel_data.
    """
    import ipywidgets as w

    v = {"r_std": 0.5, "q_std_w": 0.01, "ratio": 1.0, "T_guess": 20.0, **initial}
    style = {"description_width": "initial"}
    controls = {
        "r_std": w.FloatSlider(value=v["r_std"], min=0.05, max=2.0, step=0.05, description="meas. std",
                               style=style),
        "q_std_w": w.FloatLogSlider(value=v["q_std_w"], base=10, min=-4, max=-1, step=0.25,
                                    description="w process std", style=style),
        "ratio": w.FloatLogSlider(value=v["ratio"], base=10, min=-4, max=4, step=0.5,
                                  description="Q_a/R_a (x true ratio)", style=style),
        "T_guess": w.FloatSlider(value=v["T_guess"], min=0.0, max=100.0, step=5.0, description="T guess",
                                 style=style),
    }
    return Panel(controls=controls, compute=ekf_panel_data, draw=draw_figure10, figsize=(10, 7))
