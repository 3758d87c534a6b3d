"""Points: a grid expanded into points (kind + knobs), their content-keyed ids and seeds, and the
running of one point or one stage (on a worker or here).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import check_choice, check_int, check_number, check_seed
from ..io import read_json
from .registry import KINDS, PointKind


# --- points ---------------------------------------------------------------------------------------
def _canonical(obj) -> str:
    return json.dumps(_strict(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _strict(obj):
    """obj with every non-finite float as None: the kit writes strict JSON (no NaN, no Infinity)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    return obj


_ROW_TEXT = ("point", "kind", "status", "error")


def _row_from_json(row: dict) -> dict:
    """A point file read back: the metrics written as null (NaN, infinite) are NaN again."""
    knobs = KINDS[row["kind"]].knobs if row.get("kind") in KINDS else ()
    return {k: (math.nan if v is None and k not in _ROW_TEXT and k not in knobs else v)
            for k, v in row.items()}


def _digest(obj) -> str:
    return hashlib.sha256(_canonical(obj).encode("utf-8")).hexdigest()


def seed_int(seeds: np.random.SeedSequence) -> int:
    """A plain integer seed (63 bits) for APIs that take an int, drawn from a SeedSequence.

    Parameters
    ----------
    seeds : numpy.random.SeedSequence
        The sequence.

    Returns
    -------
    int
        The seed, >= 0.
    """
    return int(seeds.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class Point:
    """One point of a grid: its kind and knobs (defaults filled in, irrelevant knobs dropped).

    id: the first 16 hex digits of the SHA-256 of the kind and knobs (the file name of its
    result); noise_key: the knobs that key its random numbers (all but the method knobs).
    """

    kind: str
    params: dict

    @property
    def id(self) -> str:
        return _digest({"kind": self.kind, **self.params})[:16]

    @property
    def noise_key(self) -> dict:
        knobs = KINDS[self.kind].knobs
        return {"kind": self.kind, **{k: v for k, v in self.params.items() if knobs[k].role != "method"}}

    def seed_sequence(self) -> np.random.SeedSequence:
        """The point's SeedSequence: entropy = SHA-256 of its noise key (module docstring)."""
        return np.random.SeedSequence(int(_digest(self.noise_key), 16))


def _resolve(kind: PointKind, given: dict, where: str, used: set) -> dict:
    """Validate the knobs given for a point, fill defaults, drop those that do not apply."""
    p = {}
    for name, knob in kind.knobs.items():  # registry order: controller/plant come before their knobs
        v = given.get(name, knob.default)
        v = knob.check(f"{where}: {name}", v)
        if not knob.applies(p):
            continue
        if name in given:
            used.add(name)
        if v is not None:
            p[name] = v
    if kind.check is not None:
        kind.check(where, p)
    return p


def _draw(space: dict, rng: np.random.Generator, where: str) -> dict:
    out = {}
    for name, spec in space.items():
        if not (isinstance(spec, dict) and len(spec) == 1):
            raise ValueError(f"{where}.space.{name} must be one of {{'uniform': [lo, hi]}}, {{'log_uniform': "
                             f"[lo, hi]}}, {{'int': [lo, hi]}}, {{'choice': [...]}}, got {spec!r}")
        (how, arg), = spec.items()
        if how == "choice":
            if not isinstance(arg, list) or not arg:
                raise ValueError(f"{where}.space.{name}.choice must be a non-empty list")
            out[name] = arg[int(rng.integers(len(arg)))]
            continue
        check_choice(f"{where}.space.{name}", how, ("uniform", "log_uniform", "int", "choice"))
        if not (isinstance(arg, list) and len(arg) == 2):
            raise ValueError(f"{where}.space.{name}.{how} must be [lo, hi], got {arg!r}")
        lo, hi = (check_number(f"{where}.space.{name}.{how}", v) for v in arg)
        if not lo < hi:
            raise ValueError(f"{where}.space.{name}.{how} needs lo < hi, got {arg!r}")
        if how == "uniform":
            out[name] = float(rng.uniform(lo, hi))
        elif how == "log_uniform":
            if lo <= 0:
                raise ValueError(f"{where}.space.{name}.log_uniform needs lo > 0, got {lo!r}")
            out[name] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        else:
            out[name] = int(rng.integers(int(lo), int(hi) + 1))
    return out


GRID_KEYS = ("kind", "fixed", "vary", "seeds", "sample", "parts", "name", "description")


def _seeds(v, where: str) -> list:
    if isinstance(v, list):
        if not v:
            raise ValueError(f"{where}.seeds must not be empty")
        return [check_seed(s, f"{where}.seeds[{i}]") for i, s in enumerate(v)]
    return list(range(check_int(f"{where}.seeds (a count or a list)", v, lo=1)))


def expand(grid: dict) -> list[Point]:
    """The points of a grid, in grid order, each once (module docstring for the format).

    Parameters
    ----------
    grid : dict
        {"kind", "fixed", "vary", "seeds", "sample", "parts"} (all optional but some way to make
        at least one point; kind defaults to "closed_loop").

    Returns
    -------
    list of Point
        The distinct points; ValueError naming the grid entry for an unknown knob, a bad value,
        or a knob that applies to no point.
    """
    if not isinstance(grid, dict):
        raise ValueError(f"a grid must be a JSON object, got {type(grid).__name__}")
    points, seen, used, offered = [], set(), set(), set()

    def one(g: dict, where: str, inherit: dict):
        unknown = sorted(set(g) - set(GRID_KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown entry {', '.join(map(repr, unknown))} "
                             f"(known: {', '.join(GRID_KEYS)})")
        kind_name = g.get("kind", inherit.get("kind", "closed_loop"))
        kind = KINDS[check_choice(f"{where}.kind", kind_name, tuple(KINDS))]
        for label in ("fixed", "vary"):
            if not isinstance(g.get(label, {}), dict):
                raise ValueError(f"{where}.{label} must be an object of knobs, got "
                                 f"{type(g[label]).__name__}")
        fixed = {**inherit.get("fixed", {}), **g.get("fixed", {})}
        vary = g.get("vary", {})
        both = sorted(set(g.get("fixed", {})) & set(vary))
        if both:  # one of the two would be dropped without a word
            raise ValueError(f"{where}: knob {', '.join(map(repr, both))} both fixed and varied; give it "
                             "in one of them")
        for label, d in (("fixed", fixed), ("vary", vary)):
            bad = sorted(set(d) - set(kind.knobs))
            if bad:
                raise ValueError(f"{where}.{label}: unknown knob {', '.join(map(repr, bad))} for kind "
                                 f"{kind.name!r} (known: {', '.join(kind.knobs)})")
        for name, values in vary.items():
            if not isinstance(values, list) or not values:
                raise ValueError(f"{where}.vary.{name} must be a non-empty list of values")
        if "seed" in vary or "seed" in fixed:
            raise ValueError(f"{where}: give the seeds as 'seeds' (a count or a list), not as a knob")
        seeds = _seeds(g.get("seeds", inherit.get("seeds", 1)), where)
        draws = [{}]
        if "sample" in g:
            s = g["sample"]
            if not isinstance(s, dict) or set(s) - {"n", "seed", "space"} or "space" not in s \
                    or not isinstance(s["space"], dict):
                raise ValueError(f"{where}.sample must be {{'n': N, 'seed': S, 'space': {{knob: spec}}}}")
            bad = sorted(set(s["space"]) - set(kind.knobs))
            if bad:
                raise ValueError(f"{where}.sample.space: unknown knob {', '.join(map(repr, bad))}")
            rng = np.random.default_rng(check_seed(s.get("seed", 0), f"{where}.sample.seed"))
            draws = [_draw(s["space"], rng, f"{where}.sample")
                     for _ in range(check_int(f"{where}.sample.n", s.get("n", 1), lo=1))]
        offered.update(fixed, vary, *draws)
        names = list(vary)
        for combo in itertools.product(*(vary[n] for n in names)):
            for d in draws:
                for seed in seeds:
                    given = {**fixed, **dict(zip(names, combo, strict=True)), **d, "seed": seed}
                    pt = Point(kind.name, _resolve(kind, given, where, used))
                    if pt.id not in seen:
                        seen.add(pt.id)
                        points.append(pt)

    if "parts" in grid:
        parts = grid["parts"]
        if not isinstance(parts, list) or not parts:
            raise ValueError("grid.parts must be a non-empty list of grids")
        if set(grid) & {"vary", "sample"}:
            raise ValueError("grid: with 'parts', put 'vary' and 'sample' inside the parts")
        top = {k: grid[k] for k in ("kind", "fixed", "seeds") if k in grid}
        unknown = sorted(set(grid) - set(GRID_KEYS))
        if unknown:
            raise ValueError(f"grid: unknown entry {', '.join(map(repr, unknown))} "
                             f"(known: {', '.join(GRID_KEYS)})")
        for i, part in enumerate(parts):
            if not isinstance(part, dict) or "parts" in part:
                raise ValueError(f"grid.parts[{i}] must be a grid object without parts of its own")
            one(part, f"grid.parts[{i}]", top)
    else:
        one(grid, "grid", {})
    idle = sorted(offered - used - {"seed"})
    if idle:
        raise ValueError(f"grid: knob {', '.join(map(repr, idle))} applies to no point of the grid "
                         "(e.g. Np to a PID, rig.<field> to the paper's plant)")
    return points


def example_grid() -> dict:
    """A small grid to start from (`sma-lab sweep --example`): EKF-MPC at two horizons against the
    PID on the paper's plant, two seeds, 10 s per level (6 closed-loop runs, under a minute on
    2 workers of a quiet 2-core machine).

    Returns
    -------
    dict
        The grid.
    """
    return {"name": "example", "description": "EKF-MPC at two horizons against the PID, paper mode",
            "kind": "closed_loop", "fixed": {"plant": "paper", "step_s": 10.0},
            "vary": {"controller": ["EKF-MPC", "PID"], "Np": [8, 15]}, "seeds": 2}


def load_grid(path) -> dict:
    """A grid from a JSON file, checked by expanding it.

    Parameters
    ----------
    path : str or pathlib.Path
        The JSON file.

    Returns
    -------
    dict
        The grid; ValueError naming the file for a missing file, bad JSON or a bad grid.
    """
    path = Path(path)
    grid = read_json(path, "grid file")  # a missing file, a folder, bad bytes or bad JSON: one line
    try:
        expand(grid)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    return grid


# --- running one point (on a worker or here) ---------------------------------------------------------
class _StageFailed:
    """A stage that raised: every point depending on it is recorded with this error."""

    def __init__(self, stage: str, error: str):
        self.stage, self.error = stage, error


def _error_text(e: BaseException) -> str:
    msg = str(e).splitlines()[0] if str(e) else ""
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def run_stage(kind: str, stage: int, params: dict, *earlier):
    """Run stage number ``stage`` of a kind for a point (a task of its own on a cluster).

    Parameters
    ----------
    kind : str
        The point kind.
    stage : int
        Index into the kind's stages.
    params : dict
        A point's knobs (any point with this stage's key).
    *earlier : object
        The outputs of the earlier stages.

    Returns
    -------
    object
        The stage's output, or a marker of its failure (the points record the error).
    """
    st = KINDS[kind].stages[stage]
    failed = next((e for e in earlier if isinstance(e, _StageFailed)), None)
    if failed is not None:
        return failed
    try:
        return st.run(params, *earlier)
    except Exception as e:  # noqa: BLE001 - recorded in every dependent row
        return _StageFailed(st.name, _error_text(e))


def run_point(kind: str, params: dict, *stage_outputs) -> dict:
    """One point's row: its knobs, status ('ok' or 'error'), error text, metrics, time_wall_s, time_cpu_s.

    Parameters
    ----------
    kind : str
        The point kind.
    params : dict
        The point's knobs (as Point.params).
    *stage_outputs : object
        The outputs of the kind's stages for this point (None where a stage does not apply).

    Returns
    -------
    dict
        The row. An exception inside the point is caught and recorded, never raised.
    """
    pt = Point(kind, dict(params))
    row = {"point": pt.id, "kind": kind, **pt.params, "status": "ok", "error": ""}
    t0, c0 = time.perf_counter(), time.thread_time()
    failed = next((s for s in stage_outputs if isinstance(s, _StageFailed)), None)
    if failed is not None:
        row.update(status="error", error=f"{failed.stage}: {failed.error}")
    else:
        try:
            row.update(KINDS[kind].run(pt.params, *stage_outputs, seeds=pt.seed_sequence()))
        except Exception as e:  # noqa: BLE001 - a failing point is data, the sweep goes on
            row.update(status="error", error=_error_text(e))
    row["time_wall_s"] = time.perf_counter() - t0
    # the CPU time of this thread: below the wall time where the point waited for a core
    row["time_cpu_s"] = time.thread_time() - c0
    return row


def _stage_keys(pt: Point) -> list:
    """(stage index, digest or None) for the stages of a point."""
    out = []
    for st in KINDS[pt.kind].stages:
        key = st.key(pt.params)
        out.append(None if key is None else _digest({"kind": pt.kind, "stage": st.name, **key}))
    return out


