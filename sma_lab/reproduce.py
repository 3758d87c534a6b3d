"""`sma-lab reproduce`: regenerate the paper's tables and figures into a folder.

Writes results.json (the contract keys) and report.html (every table beside the paper's).

Each section is a function (out_dir, quick) -> dict that writes its own figures and returns the
JSON-ready numbers; results.json collects them under their contract keys.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from . import __version__
from .params import PAPER, atomic_write_text
from .report import write_report


def model_section(out: Path, quick: bool) -> dict:
    """y0 at T0 = 20 degC with PAPER, and the SGPI vs GPI over a 20 -> 110 -> 20 degC loop."""
    from .hysteresis import GPI, SGPI, triangle_loop

    sgpi = SGPI(PAPER.hysteresis, PAPER.n_ops, PAPER.eps)
    gpi = GPI(PAPER.hysteresis, PAPER.n_ops)
    T = triangle_loop(20.0, 110.0)
    ys, yg = sgpi.simulate(T), gpi.simulate(T)
    _operator_figure(out / "model_operators.png")
    return {
        "y0": float(sgpi.output(sgpi.initial_state(PAPER.T0))),
        "y_min": float(ys.min()),
        "y_max": float(ys.max()),
        "sgpi_gpi_max_abs_diff": float(np.max(np.abs(ys - yg))),
        "loop": {"T_low": 20.0, "T_high": 110.0, "samples": int(T.size), "eps": PAPER.eps},
    }


def _operator_figure(path: Path) -> None:
    """Figure 4 style: one play operator, exact vs smoothed, for a few eps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import savefig
    from .widgets.hysteresis import single_operator

    v = np.concatenate([np.linspace(-1, 1, 400), np.linspace(1, -1, 400)])
    fig, ax = plt.subplots(figsize=(5, 4))
    for eps, style in [(None, "k-"), (0.05, "--"), (0.2, ":")]:
        label = "play (max/min)" if eps is None else f"smoothed, eps={eps}"
        ax.plot(v, single_operator(v, r=0.3, eps=eps), style, label=label)
    ax.set(xlabel="envelope input v", ylabel="operator state w", title="Play operator, r = 0.3")
    ax.legend()
    savefig(fig, path)
    plt.close(fig)


def _lazy(module: str):
    """A section living in another module, imported only when it runs (it may be heavy)."""

    def run(out: Path, quick: bool) -> dict:
        import importlib

        return importlib.import_module(module).reproduce_section(out, quick)

    run.__name__ = f"{module}.reproduce_section"
    return run


# results.json keys -> section functions, in the order of the paper
SECTIONS = {
    "model": model_section,
    "identification": _lazy("sma_lab.identify"),
    "ekf": _lazy("sma_lab.estimation_studies"),
    "control": _lazy("sma_lab.closed_loop"),
}


def reproduce(out, quick: bool = False, sections=None) -> dict:
    """Run the sections (default all) and write out/results.json; returns the results."""
    if sections is not None:
        unknown = sorted(set(sections) - set(SECTIONS))
        if unknown:
            raise ValueError(f"unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"sma_lab_version": __version__, "quick": bool(quick)}
    timings = {}
    previous = out / "results.json"
    if sections is not None and previous.exists():
        # a partial run updates its own sections and keeps the others of an earlier run
        old = json.loads(previous.read_text(encoding="utf-8"))
        results.update({k: v for k, v in old.items() if k in SECTIONS and k not in sections})
        timings.update({k: v for k, v in old.get("timings_s", {}).items() if k not in sections})
    for name, fn in SECTIONS.items():
        if sections is not None and name not in sections:
            continue
        t0 = time.perf_counter()
        results[name] = fn(out, quick)
        timings[name] = round(time.perf_counter() - t0, 3)
    results["timings_s"] = timings
    atomic_write_text(out / "results.json", json.dumps(results, indent=2) + "\n", overwrite=True)
    write_report(results, out)
    return results
