"""Figures of the control comparison: Figure 12, the MPC's solve times, Table 5 as text."""

from __future__ import annotations

import numpy as np

from . import COLORS, new_figure, savefig

STYLE = {"EKF-MPC": COLORS["mpc"], "PID": COLORS["pid"], "Feedforward": COLORS["ff"],
         "EKF-RTI-MPC": "#30638e", "Oracle": "0.15"}


# --- Figure 12 --------------------------------------------------------------------------------
def draw_figure12(fig, records: dict, title: str = "", zoom=None, zoom_s: float = 1.5) -> None:
    """Figure 12: (a) true stiffness of each controller against the reference, (b) its error,
    (c) the input u = I^2. records: {name: LoopRecord} on the same scenario.

    zoom: times [s] of reference steps to magnify in insets of (a) (up to 3), each showing
    zoom_s [s] after the step (the transients the RMSE is made of); None: no insets.
    """
    ax = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1.2, 1]})
    first = next(iter(records.values()))
    ax[0].step(first.t, first.y_ref, where="post", color=COLORS["ref"], ls="--", lw=1, label="reference")
    u_hi = 0.0
    for name, r in records.items():
        c = STYLE.get(name, STYLE.get("PID") if name == "PI" else None)
        ax[0].plot(r.t, r.y_true, color=c, lw=1, label=name)
        ax[1].plot(r.t, r.y_true - r.y_ref, color=c, lw=0.8)
        ax[2].plot(r.t, r.u, color=c, lw=0.8)
        u_hi = max(u_hi, float(np.nanmax(r.u)))
    ax[0].set(ylabel="stiffness y [N/m]", xlabel="t [s]",
              title=f"(a) tracking{', ' + title if title else ''}")
    ax[0].legend(fontsize=8, ncol=len(records) + 1, loc="upper left")
    ax[1].set(ylabel="error [N/m]", xlabel="t [s]", title="(b) tracking error", ylim=(-15, 15))
    ax[2].set(ylabel="u = I^2 [A^2]", xlabel="t [s]", ylim=(-0.05 * max(u_hi, 1e-9), 1.05 * max(u_hi, 1e-9)))
    for a in ax[:2]:
        a.tick_params(labelbottom=True)
    fig.tight_layout()
    for j, t0 in enumerate(list(zoom or [])[:3]):
        ins = ax[0].inset_axes([0.30 + 0.235 * j, 0.06, 0.2, 0.42])
        for name, r in records.items():
            sl = (r.t >= t0 - 0.3) & (r.t <= t0 + zoom_s)
            c = STYLE.get(name, STYLE.get("PID") if name == "PI" else None)
            ins.plot(r.t[sl], r.y_true[sl], color=c, lw=1)
        sl = (first.t >= t0 - 0.3) & (first.t <= t0 + zoom_s)
        ins.step(first.t[sl], first.y_ref[sl], where="post", color=COLORS["ref"], ls="--", lw=0.8)
        ins.set_xlabel("t [s]", fontsize=6)
        ins.set_ylabel("y [N/m]", fontsize=6)
        ins.tick_params(labelsize=6)
        ins.set_title(f"step at {t0:g} s", fontsize=6)


def save_figure12(records: dict, path, title: str = ""):
    """Draw Figure 12 into a PNG (no window).

    Parameters
    ----------
    records : dict
        {name: LoopRecord} on the same scenario.
    path : str or pathlib.Path
        The PNG file.
    title : str
        Added to panel (a)'s title.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    fig = new_figure((9, 7))
    draw_figure12(fig, records, title)
    return savefig(fig, path)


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


# --- Table 5 beside the paper's -----------------------------------------------------------------
def table5_text(metrics: dict, title: str = "") -> str:
    """Table 5 as text: for every controller and step, paper | kit for the four metrics.

    metrics: {controller: steps_summary(...)} (pipeline.compare()["metrics"])."""
    from .. import paper as P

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
