"""`sma-lab reproduce`: regenerate the paper's tables and figures into a folder.

Writes results.json (the contract keys) and report.html (every table beside the paper's).

Each section is a module of this package with reproduce_section(out_dir, quick) -> dict that
draws its own figures into out_dir and returns the JSON-ready numbers; results.json collects them
under their contract keys. A section may take more options as keywords (the control section's
``compiled``), named in its entry's ``options``. ``reproduce`` hands the sections a staging folder
and puts their figures in place only once every section has finished (``reproduce`` docstring).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from .. import __version__
from .._signals import deferred_signals
from ..io import atomic_write_text, check_output_dir, json_text, publish, read_json
from .report import write_report


def _lazy(module: str, options: tuple = ()):
    """A section living in another module, imported only when it runs (it may be heavy); options:
    the keyword options its reproduce_section takes besides (out_dir, quick)."""

    def run(out: Path, quick: bool, **opts) -> dict:
        import importlib

        return importlib.import_module(module).reproduce_section(out, quick, **opts)

    run.__name__ = f"{module}.reproduce_section"
    run.options = tuple(options)
    return run


# results.json keys -> section functions, in the order of the paper
SECTIONS = {
    "model": _lazy("sma_lab.reproduce.model"),
    "identification": _lazy("sma_lab.reproduce.identification"),
    "ekf": _lazy("sma_lab.reproduce.estimation"),
    "control": _lazy("sma_lab.reproduce.control", options=("compiled",)),
}


def _earlier_run(out: Path) -> dict | None:
    """The results.json of an earlier run in out (None when there is none), checked before any work:
    the run replaces results.json and report.html, and only its own may be replaced, so a file
    another program (or a person) wrote there is refused."""
    res, rep = out / "results.json", out / "report.html"
    old = None
    if res.is_file():
        try:
            old = read_json(res, "results.json")
        except ValueError as e:
            raise ValueError(f"{e}; move it away or give another --out") from None
        if not isinstance(old, dict) or "sma_lab_version" not in old:
            what = "a JSON object without sma_lab_version" if isinstance(old, dict) else type(old).__name__
            raise ValueError(f"{res}: not the results.json of sma-lab reproduce (expected its JSON object, "
                             f"with sma_lab_version; got {what}); move it away or give another --out")
    if rep.is_file():
        try:
            head = rep.read_text(encoding="utf-8", errors="replace")[:400]
        except OSError as e:
            raise ValueError(f"{rep}: cannot be read ({e}); move it away or give another --out") from None
        if "<title>sma-lab report</title>" not in head:
            raise ValueError(f"{rep}: not a report of sma-lab reproduce; move it away or give another --out")
    return old


def reproduce(out, quick: bool = False, sections=None, log=None, compiled: bool = False) -> dict:
    """Run the sections (default all) and write out/results.json, the figures and report.html.

    Nothing is written until every section has finished: the sections draw their figures into a
    hidden staging folder inside out, and only then are the figures, results.json and
    report.html put in place (each atomically, with Ctrl-C and SIGTERM held for those few
    milliseconds). An interrupted or failed run therefore leaves every file of an earlier run
    byte-identical, and removes its staging folder. Where the run will write, and an earlier
    results.json that a partial run (sections given) would extend, are checked before any work.

    Parameters
    ----------
    out : str or pathlib.Path
        The output folder (created if missing).
    quick : bool
        Small budgets for a smoke run (recorded in the JSON).
    sections : sequence of str, optional
        Run only these sections and keep the others of an earlier results.json.
    log : callable, optional
        Called with one line of progress per section (e.g. print).
    compiled : bool
        The control section's MPCs as compiled machine code (MPCSettings.compiled: the same
        numbers, less time per solve; a problem not yet in the cache compiles first, ~1 min).

    Returns
    -------
    dict
        The results (the content of results.json).
    """
    say = log if log is not None else (lambda msg: None)
    if sections is not None:
        unknown = sorted(set(sections) - set(SECTIONS))
        if unknown:
            raise ValueError(f"unknown section(s) {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    out = check_output_dir(out, "--out")
    old = _earlier_run(out)
    results = {"sma_lab_version": __version__, "quick": bool(quick)}
    timings = {}
    if sections is not None and old is not None:
        # a partial run updates its own sections and keeps the others of an earlier run, of the same size
        if "quick" in old and bool(old["quick"]) != bool(quick):
            was, now = ("a --quick", "a full") if old.get("quick") else ("a full", "a --quick")
            raise ValueError(f"{out / 'results.json'} is from {was} run, and {now} --section run would mix "
                             f"the two in it: run every section, or give another --out")
        if not isinstance(old.get("timings_s", {}), dict):
            raise ValueError(f"{out / 'results.json'}: timings_s must be a JSON object; move the file away "
                             "or run all sections")
        results.update({k: v for k, v in old.items() if k in SECTIONS and k not in sections})
        timings.update({k: v for k, v in old.get("timings_s", {}).items() if k not in sections})
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=out, prefix=".reproduce-"))
    try:
        for name, fn in SECTIONS.items():
            if sections is not None and name not in sections:
                continue
            say(f"reproduce: section {name} ...")
            t0 = time.perf_counter()
            opts = {"compiled": True} if compiled and "compiled" in getattr(fn, "options", ()) else {}
            results[name] = fn(stage, quick, **opts)
            timings[name] = round(time.perf_counter() - t0, 3)
            say(f"reproduce: section {name} done in {timings[name]:.1f} s")
        results["timings_s"] = timings
        text = json_text(results)  # strict JSON, checked before anything is replaced
        with deferred_signals():
            for f in sorted(stage.iterdir()):
                publish(f, out / f.name)
            atomic_write_text(out / "results.json", text, overwrite=True)
            write_report(results, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return results
