"""The course's figure style, shared by every notebook and the reproduction report."""

from __future__ import annotations

COLORS = {"truth": "0.2", "measured": "#9aa5b1", "gpi": "#d1495b", "sgpi": "#00798c",
          "estimate": "#edae49", "mpc": "#00798c", "pid": "#d1495b", "ff": "#edae49", "ref": "0.4"}


def use_style():
    """Apply the course's matplotlib style (call once at the top of a notebook)."""
    import matplotlib as mpl

    mpl.rcParams.update({
        "figure.dpi": 100, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
        "axes.spines.right": False, "legend.frameon": False, "font.size": 10,
    })


def savefig(fig, path):
    """Save a figure as PNG (creating the folder), returning the path."""
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path
