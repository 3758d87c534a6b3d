"""Figures and the panel of notebook 06 (EKF-MPC vs PID vs feedforward).

``tracking_data`` is the pure compute function the panel and the tests drive; the draw functions
only plot dicts of arrays or LoopRecords.
"""

from __future__ import annotations

import numpy as np

from .. import closed_loop as cl
from .. import estimation as es
from ..controllers.mpc import MPCSettings
from ..model import StateSpaceModel
from ..plotting import COLORS
from . import Panel

STYLE = {"EKF-MPC": COLORS["mpc"], "PID": COLORS["pid"], "Feedforward": COLORS["ff"],
         "EKF-RTI-MPC": "#30638e"}
PANEL_LEVELS = (80.0, 110.0, 150.0, 100.0)


# --- Figure 12 --------------------------------------------------------------------------------
def draw_figure12(fig, records: dict, title: str = "") -> None:
    """Figure 12: (a) true stiffness of each controller against the reference, (b) its error,
    (c) the input u = I^2. records: {name: LoopRecord} on the same scenario."""
    ax = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1.2, 1]})
    first = next(iter(records.values()))
    ax[0].step(first.t, first.y_ref, where="post", color=COLORS["ref"], ls="--", lw=1, label="reference")
    for name, r in records.items():
        c = STYLE.get(name)
        ax[0].plot(r.t, r.y_true, color=c, lw=1, label=name)
        ax[1].plot(r.t, r.y_true - r.y_ref, color=c, lw=0.8)
        ax[2].plot(r.t, r.u, color=c, lw=0.8)
    ax[0].set(ylabel="stiffness y [N/m]", title=f"(a) tracking{', ' + title if title else ''}")
    ax[0].legend(fontsize=8, ncol=len(records) + 1, loc="upper left")
    ax[1].set(ylabel="error [N/m]", title="(b) tracking error", ylim=(-15, 15))
    ax[2].set(ylabel="u = I^2 [A^2]", xlabel="t [s]", ylim=(-0.05, 1.05))
    fig.tight_layout()


def save_figure12(records: dict, path, title: str = ""):
    """Draw Figure 12 into a PNG (headless)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plotting import savefig

    fig = plt.figure(figsize=(9, 7))
    draw_figure12(fig, records, title)
    path = savefig(fig, path)
    plt.close(fig)
    return path


def draw_solve_times(fig, records: dict) -> None:
    """Histogram of the MPC solve time per step [ms] (log-spaced bins), one per MPC record."""
    ax = fig.subplots()
    all_ms = np.concatenate([np.asarray(r.info["solve_time_s"]) * 1e3 for r in records.values()])
    bins = np.geomspace(max(all_ms.min(), 1e-3), all_ms.max() * 1.01, 50)
    for name, r in records.items():
        ms = np.asarray(r.info["solve_time_s"]) * 1e3
        ax.hist(ms, bins=bins, alpha=0.6, color=STYLE.get(name),
                label=f"{name}: median {np.median(ms):.2f} ms")
    ax.set(xscale="log", xlabel="solve time per step [ms]", ylabel="steps")
    ax.axvline(17.0, color="0.3", ls=":", label="paper: 17 ms (MATLAB)")
    ax.legend(fontsize=8)
    fig.tight_layout()


# --- the panel --------------------------------------------------------------------------------
def tracking_data(Np: int = 15, Nc: int = 5, Q: float = 1.0, R: float = 1.0, noise_scale: float = 1.0,
                  eps: float = 1e-3, plant: str = "paper", step_s: float = 15.0, seed: int = 0,
                  with_pid: bool = True) -> dict:
    """EKF-MPC (and the tuned PID) on a short staircase 80 -> 110 -> 150 -> 100 N/m.

    Np, Nc, Q, R: MPC settings; noise_scale multiplies the standard deviations of Q_c and R_c
    (plant and EKF; 0 is noise-free); eps: the SGPI smoothing of the controller's model (the
    paper-mode plant keeps eps = 1e-3, so other values are a model mismatch); plant: "paper" or
    "rig" (model identified from the rig). Returns the records' arrays and their metrics.
    """
    if plant not in ("paper", "rig"):
        raise ValueError(f"plant must be 'paper' or 'rig', got {plant!r}")
    Nc = min(int(Nc), int(Np))
    scale = max(float(noise_scale), 1e-6)  # the EKF needs a nonzero R
    scenario = cl.Scenario(levels=PANEL_LEVELS, step_s=float(step_s))
    if plant == "paper":
        noise = es.NoiseSpec.from_std(0.1 * scale, 0.01 * scale, 0.25 * scale, 0.25 * scale)
        setup = cl.paper_setup(noise, seed=seed)
    else:
        setup = cl.rig_setup(seed=seed)
    preset = setup.preset.with_(eps=float(eps))
    settings = MPCSettings(Np=int(Np), Nc=Nc, Q=float(Q), R=float(R))
    records = {"EKF-MPC": cl.run(cl.EKFMPC(StateSpaceModel(preset), setup.noise, settings),
                                 setup.plant_factory(), scenario)}
    if with_pid:
        tuning = _panel_pid(plant, seed)
        records["PID"] = cl.run(cl.StiffnessPID(tuning.gains, scenario.Ts), setup.plant_factory(), scenario)
    return {"records": records, "metrics": {n: r.metrics()["average"] for n, r in records.items()},
            "solve": cl.solve_time_stats(records["EKF-MPC"]), "settings": settings, "plant": plant}


_PID_CACHE: dict = {}


def _panel_pid(plant: str, seed: int):
    """The PID tuned once per plant (relay + ZN + fine-tune on the default scenario)."""
    key = (plant, seed)
    if key not in _PID_CACHE:
        setup = cl.paper_setup(seed=seed) if plant == "paper" else cl.rig_setup(seed=seed)
        _PID_CACHE[key] = cl.tune_pid(setup.plant_factory)
    return _PID_CACHE[key]


def draw_tracking(fig, d: dict) -> None:
    draw_figure12(fig, d["records"], f"{d['plant']} plant")
    m = d["metrics"]["EKF-MPC"]
    s = d["solve"]
    fig.axes[0].text(0.99, 0.04, f"EKF-MPC: RMSE {m['rmse']:.2f} N/m, overshoot {m['overshoot_pct']:.1f} %, "
                     f"solve median {s['median']:.2f} ms, failures {s['failures']}",
                     transform=fig.axes[0].transAxes, ha="right", fontsize=8)


def control_panel(**initial) -> Panel:
    """Widgets: Np, Nc, Q, R (log sliders), noise scale, eps (log), plant."""
    import ipywidgets as w

    v = {"Np": 15, "Nc": 5, "Q": 1.0, "R": 1.0, "noise_scale": 1.0, "eps": 1e-3, "plant": "paper", **initial}
    style = {"description_width": "initial"}
    controls = {
        "Np": w.IntSlider(value=v["Np"], min=3, max=30, description="Np", continuous_update=False),
        "Nc": w.IntSlider(value=v["Nc"], min=1, max=15, description="Nc", continuous_update=False),
        "Q": w.FloatLogSlider(value=v["Q"], min=-2, max=2, description="Q", continuous_update=False),
        "R": w.FloatLogSlider(value=v["R"], min=-2, max=3, description="R", continuous_update=False),
        "noise_scale": w.FloatSlider(value=v["noise_scale"], min=0.0, max=3.0, step=0.25,
                                     description="noise x", continuous_update=False, style=style),
        "eps": w.FloatLogSlider(value=v["eps"], min=-4, max=-1, description="eps", continuous_update=False),
        "plant": w.ToggleButtons(options=["paper", "rig"], value=v["plant"], description="plant"),
    }
    return Panel(controls, tracking_data, draw_tracking, figsize=(9, 7))


# --- Table 5 beside the paper's -----------------------------------------------------------------
def table5_text(metrics: dict, title: str = "") -> str:
    """Table 5 as text: for every controller and step, paper | kit for the four metrics.

    metrics: {controller: steps_summary(...)} (closed_loop.compare()["metrics"])."""
    from .. import paper_results as P

    cols = P.TABLE5_COLUMNS
    head = f"{'controller':<12}{'step':<11}" + "".join(f"{c + ' paper|kit':>26}" for c in cols)
    lines = [title, head, "-" * len(head)] if title else [head, "-" * len(head)]
    for ctrl in ("EKF-MPC", "PID", "Feedforward"):
        if ctrl not in metrics:
            continue
        m = metrics[ctrl]
        rows = [(f"{s['from']:.0f}->{s['to']:.0f}", P.TABLE5[ctrl][i], s) for i, s in enumerate(m["steps"])]
        rows.append(("average", P.TABLE5_AVERAGE[ctrl], m["average"]))
        for label, paper, kit in rows:
            cells = "".join(f"{paper[j]:>13.2f} |{kit[c]:>10.2f}" for j, c in enumerate(cols))
            lines.append(f"{ctrl:<12}{label:<11}{cells}")
    return "\n".join(lines)
