"""The course's figures: the style shared by every notebook and the reproduction report, and the
draw_* functions that turn a study's data (dicts of arrays, loop records) into a figure.

A draw function takes a matplotlib Figure and draws on it; it never creates windows, so the same
function serves a notebook (pyplot's inline figure), a widget panel (an image) and the report
(``new_figure`` + ``savefig``, without pyplot or a backend switch). Per topic: sma_lab.viz.control
(Figure 12, Table 5 as text), sma_lab.viz.sweep (the sweeps' heat maps and intervals),
sma_lab.viz.figcheck (the figure rule the notebook tests enforce); Figure 10 is here.
"""

from __future__ import annotations

from .figcheck import unlabelled_axes  # noqa: F401  (the figure rule the notebook tests enforce)

COLORS = {"truth": "0.2", "measured": "#9aa5b1", "gpi": "#d1495b", "sgpi": "#00798c",
          "estimate": "#edae49", "mpc": "#00798c", "pid": "#d1495b", "ff": "#edae49", "ref": "0.4"}


def use_style():
    """Apply the course's matplotlib style (call once at the top of a notebook)."""
    import matplotlib as mpl

    mpl.rcParams.update({
        "figure.dpi": 100, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
        "axes.spines.right": False, "legend.frameon": False, "font.size": 10,
    })


def new_figure(figsize=(9, 4)):
    """A matplotlib Figure that belongs to no window (for files: no pyplot, no backend switch).

    Parameters
    ----------
    figsize : tuple of float
        (width, height) [inch].

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def savefig(fig, path):
    """Save a figure as PNG (creating the folder), returning the path.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or pathlib.Path
        The PNG file.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def loop_arrows(ax, x, y, n: int = 6, color=None, size: float = 14.0, **kwargs):
    """Draw direction arrows along a curve (a hysteresis loop: which way it is travelled).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes holding the curve.
    x, y : array_like
        The curve, in the order it is travelled.
    n : int
        Number of arrows, spread evenly along the curve's length (in axes units).
    color : color, optional
        Arrow colour (default: the axes' last line colour).
    size : float
        Arrow-head size [points].
    **kwargs
        Passed to ``ax.annotate``'s ``arrowprops``.

    Returns
    -------
    list
        The annotations drawn.
    """
    import numpy as np

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.size < 3 or n < 1:
        return []
    if color is None:
        color = ax.get_lines()[-1].get_color() if ax.get_lines() else "0.2"
    sx = np.ptp(x) or 1.0
    sy = np.ptp(y) or 1.0
    seg = np.hypot(np.diff(x) / sx, np.diff(y) / sy)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] == 0:
        return []
    out = []
    for target in (np.arange(n) + 0.5) / n * s[-1]:
        k = int(np.clip(np.searchsorted(s, target), 1, x.size - 1))
        j = min(k + 1, x.size - 1)
        while j < x.size - 1 and x[j] == x[k - 1] and y[j] == y[k - 1]:
            j += 1
        props = {"arrowstyle": "-|>", "color": color, "lw": 0, "mutation_scale": size, "shrinkA": 0,
                 "shrinkB": 0, **kwargs}
        out.append(ax.annotate("", xy=(x[j], y[j]), xytext=(x[k - 1], y[k - 1]), arrowprops=props))
    return out


def legend_outside(ax, loc: str = "right", **kwargs):
    """A legend beside the axes (right) or below them, where it cannot hide a curve.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes.
    loc : {"right", "below"}
        Where to put it.
    **kwargs
        Passed to ``ax.legend``.

    Returns
    -------
    matplotlib.legend.Legend
        The legend.
    """
    if loc == "below":
        ncol = kwargs.pop("ncol", 3)
        return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=ncol, **kwargs)
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), **kwargs)


def draw_figure10(fig, d: dict) -> None:
    """Figure 10 on fig: (a) temperature [degC], (b) stiffness [N/m], measured, true and the
    EKF's estimate, (c) the operator-state error norm, over t [s]. d: a dict as from
    sma_lab.studies.estimation.figure10_data (keys t, T, T_meas, T_hat, y, y_meas, y_hat, w_err)."""
    c = {"truth": "0.15", "measured": "#9aa5b1", "estimate": "#d1495b"}  # this figure's own shades
    ax = fig.subplots(3, 1, sharex=True)
    ax[0].plot(d["t"], d["T_meas"], ".", ms=2, color=c["measured"], label="measured")
    ax[0].plot(d["t"], d["T"], color=c["truth"], lw=1.2, label="true")
    ax[0].plot(d["t"], d["T_hat"], color=c["estimate"], lw=1, label="EKF")
    ax[0].set(ylabel="T [degC]", title="(a) temperature")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(d["t"], d["y_meas"], ".", ms=2, color=c["measured"])
    ax[1].plot(d["t"], d["y"], color=c["truth"], lw=1.2)
    ax[1].plot(d["t"], d["y_hat"], color=c["estimate"], lw=1)
    ax[1].set(ylabel="y [N/m]", title="(b) stiffness")
    ax[2].plot(d["t"], d["w_err"], color=c["estimate"], lw=1)
    ax[2].set(xlabel="t [s]", ylabel="|w_hat - w|", title="(c) operator-state error norm")
    fig.tight_layout()
