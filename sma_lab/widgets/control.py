"""The panel of notebook 06 (the offset-free EKF-MPC against the PI, on three plants).

``tracking_data`` is the pure compute function the panel and the tests drive; the figures it
shows are sma_lab.viz.control's.

Speed: each move of a control re-runs a short staircase (three steps, ``step_s`` = 8 s per level
by default) with the real-time-iteration solver (one QP per sample, sma_lab.control.rti) beside
the PI; the plants' set-ups (a rig's identification, several seconds) and the PI's relay tuning are made
once per plant and cached, so a move takes well under 1.5 s after the first one of a plant.
"""

from __future__ import annotations

from .. import pipeline as pl
from .._checks import check_choice
from ..control.pid import StiffnessPID
from ..control.tuning import ziegler_nichols
from ..loop import Scenario, run, solve_time_stats
from ..viz.control import draw_figure12
from . import Panel

PANEL_LEVELS = (80.0, 110.0, 140.0, 100.0)
PLANTS = ("paper", "rig", "thick_wire")
DISTURBANCE_CHOICES = ("both", "output", "input", "none")

_SETUPS: dict = {}
_PI: dict = {}


def panel_setup(plant: str, seed: int = 0):
    """The set-up of a panel plant, made once: 'paper', 'rig' (the default bench) or 'thick_wire'
    (sma_lab/data/rigs/thick_wire.json: 0.8 mm wire, 350 g, a band 14 degC higher).

    Parameters
    ----------
    plant : str
        One of PLANTS.
    seed : int
        Noise seed.

    Returns
    -------
    sma_lab.pipeline.Setup
        The set-up (cached).
    """
    check_choice("plant", plant, PLANTS)
    key = (plant, int(seed))
    if key not in _SETUPS:
        if plant == "paper":
            _SETUPS[key] = pl.paper_setup(seed=seed)
        elif plant == "rig":
            _SETUPS[key] = pl.rig_setup(seed=seed)
        else:
            from ..plants.rig import shipped_rig

            _SETUPS[key] = pl.rig_setup(shipped_rig(plant), seed=seed)
    return _SETUPS[key]


def panel_pi(plant: str, seed: int = 0):
    """The panel's PI: the relay experiment on the plant and the Ziegler-Nichols PI rule
    (ZN_RULES["pi"]), no fine-tune (cached per plant).

    Parameters
    ----------
    plant : str
        One of PLANTS.
    seed : int
        Noise seed.

    Returns
    -------
    sma_lab.control.pid.PIDGains
        Kp [A^2 per N/m], Ti [s].
    """
    key = (plant, int(seed))
    if key not in _PI:
        from ..control.tuning import RELAY_D, RELAY_H_NOISE, RELAY_U_BIAS, RELAY_Y_SET, relay_experiment

        setup = panel_setup(plant, seed)
        p = setup.plant_factory()
        y_set = pl.scaled_levels((setup.limits.y_min, setup.limits.y_max), (RELAY_Y_SET,))[0]
        relay = relay_experiment(p, y_set, RELAY_U_BIAS * p.limits.u_max, RELAY_D * p.limits.u_max,
                                 RELAY_H_NOISE * p.sensors.y_std)
        _PI[key] = ziegler_nichols(relay.Ku, relay.Pu, "pi")
    return _PI[key]


def tracking_data(Np: int = 15, Nc: int = 3, Q: float = 1.0, R: float = 0.05, disturbance: str = "output",
                  q_d: float = 0.2, plant: str = "paper", step_s: float = 8.0, seed: int = 0,
                  solver: str = "rti", with_pid: bool = True, tail_tau: float = 0.0,
                  target_weight: float = 0.0) -> dict:
    """EKF-MPC (and the ZN-PI) on a short staircase 80 -> 110 -> 140 -> 100 N/m (scaled into the
    plant's identified range).

    Parameters
    ----------
    Np, Nc : int
        Prediction and control horizons [samples]; Nc > Np is refused (the data hold an
        "error" message instead of a run, and the figure shows it).
    Q, R : float
        Normalised weights on ((y - y_ref)/y_span)^2 and (du/u_span)^2 [-].
    disturbance : str
        The EKF-MPC's disturbance model (sma_lab.control.ekf_mpc.EKFMPC).
    q_d : float
        The disturbance's process noise std per step [N/m].
    plant : str
        'paper', 'rig' or 'thick_wire' (PLANTS).
    step_s : float
        Seconds per level [s].
    seed : int
        Noise seed.
    solver : str
        'rti' (default, fast) or 'ipopt'.
    with_pid : bool
        Also run the PI.
    tail_tau : float
        The cost's tail after the horizon [thermal time constants] (0: none;
        sma_lab.control.mpc.MPCSettings.tail_tau).
    target_weight : float
        The steady-state target's weight, normalised like R [-] (0: none;
        sma_lab.control.mpc.MPCSettings.target_weight; the tuning protocol's structures use
        sma_lab.tuning_protocol.TARGET_WEIGHT).

    Returns
    -------
    dict
        records, metrics (averages), solve-time statistics, settings and plant; or
        {"error": message, "plant": plant} when the settings are refused.
    """
    check_choice("plant", plant, PLANTS)
    check_choice("disturbance", disturbance, DISTURBANCE_CHOICES)
    try:
        # the pipeline's settings (terminal term, increment bounds) with the panel's knobs
        settings = pl.MPC_SETTINGS.with_(Np=int(Np), Nc=int(Nc), Q=float(Q), R=float(R),
                                         tail_tau=float(tail_tau), target_weight=float(target_weight))
    except ValueError as exc:
        return {"error": str(exc), "plant": plant}
    setup = panel_setup(plant, seed)
    levels = pl.scaled_levels((setup.limits.y_min, setup.limits.y_max), PANEL_LEVELS)
    scenario = Scenario(levels=levels, step_s=float(step_s), Ts=setup.preset.thermal.Ts)
    try:  # a pair of knobs the EKF-MPC refuses (e.g. no disturbance model with the tail)
        mpc = pl.make_ekf_mpc(setup, settings, disturbance=disturbance, q_d=float(q_d), solver=solver)
    except ValueError as exc:
        return {"error": str(exc), "plant": plant}
    records = {"EKF-MPC": run(mpc, setup.plant_factory(), scenario)}
    if with_pid:
        records["PI"] = run(StiffnessPID(panel_pi(plant, seed), scenario.Ts, setup.limits),
                            setup.plant_factory(), scenario)
    return {"records": records, "metrics": {n: r.metrics()["average"] for n, r in records.items()},
            "solve": solve_time_stats(records["EKF-MPC"]), "settings": mpc.settings, "plant": plant}


def draw_tracking(fig, d: dict) -> None:
    """The panel's figure: Figure 12 of the short run with the EKF-MPC's numbers, or the refusal.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to draw on.
    d : dict
        tracking_data's result.
    """
    if "error" in d:
        ax = fig.subplots()
        ax.text(0.5, 0.5, "refused: " + d["error"], ha="center", va="center", wrap=True, color="#b00020",
                fontsize=11, transform=ax.transAxes)
        ax.set(xlabel="t [s]", ylabel="stiffness y [N/m]", title="no run: fix the settings")
        return
    draw_figure12(fig, d["records"], f"{d['plant']} plant")
    lines = []
    for name, m in d["metrics"].items():
        lines.append(f"{name}: RMSE {m['rmse']:.2f} N/m, steady {m['steady_error']:.2f} N/m, "
                     f"input TV {m['input_tv']:.2f} A^2, limit cycle {m['limit_cycle_pp']:.2f} N/m")
    s = d["solve"]
    lines.append(f"EKF-MPC solve median {s['median']:.2f} ms, failures {s['failures']}")
    fig.axes[0].text(0.99, 0.04, "\n".join(lines), transform=fig.axes[0].transAxes, ha="right", fontsize=7)


def control_panel(**initial) -> Panel:
    """Widgets: Np, Nc, normalised Q and R (log sliders), the cost's tail, the steady-state target's
    weight, disturbance model and its noise, plant.

    Parameters
    ----------
    **initial
        Initial values of the controls (tracking_data's names).

    Returns
    -------
    Panel
        The panel (call .show() in a notebook).
    """
    import ipywidgets as w

    v = {"Np": 15, "Nc": 3, "Q": 1.0, "R": 0.05, "tail_tau": 0.0, "target_weight": 0.0,
         "disturbance": "output", "q_d": 0.2, "plant": "paper", **initial}
    controls = {
        "Np": w.IntSlider(value=v["Np"], min=2, max=30, description="Np", continuous_update=False),
        "Nc": w.IntSlider(value=v["Nc"], min=1, max=15, description="Nc", continuous_update=False),
        "Q": w.FloatLogSlider(value=v["Q"], min=-2, max=2, description="Q (norm.)", continuous_update=False),
        "R": w.FloatLogSlider(value=v["R"], min=-4, max=1, description="R (norm.)", continuous_update=False),
        "tail_tau": w.FloatSlider(value=v["tail_tau"], min=0.0, max=6.0, step=0.5, description="tail [tau]",
                                  continuous_update=False),
        "target_weight": w.FloatSlider(value=v["target_weight"], min=0.0, max=1.0, step=0.05,
                                       description="target w.", continuous_update=False),
        "disturbance": w.Dropdown(options=list(DISTURBANCE_CHOICES), value=v["disturbance"],
                                  description="disturbance"),
        "q_d": w.FloatLogSlider(value=v["q_d"], min=-3, max=0.5, description="q_d [N/m]",
                                continuous_update=False),
        "plant": w.ToggleButtons(options=list(PLANTS), value=v["plant"], description="plant"),
    }
    return Panel(controls, tracking_data, draw_tracking, figsize=(9, 7))
