"""Fitting: PSO then refinement (``fit``), the result, an estimator, and fitting a user's file."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import check_int, check_n_ops
from ..metrics import fit_metrics
from ..models.hysteresis import model_for
from ..params import HYSTERESIS_NAMES, HysteresisParams
from .objective import MIN_SAMPLES, Bounds, Objective, bounds_preset, check_magnitude
from .pso import PSOOptions, pso
from .refine import refine

# --- fitting ----------------------------------------------------------------------------------
# Swarm runs of the kit's headline fits (Table 2, a rig's controller model): one swarm can settle
# in a worse basin. On the shipped rig record (rho = 10) seed 0 of five ended at 0.81 N/m RMSE with
# b0 and tau on their bounds, seed 2 at 0.58 with every parameter inside the box; on the thick
# wire's identification run seed 0 at 0.65 N/m, seed 3 at 0.49. A fit takes seconds.
HEADLINE_RESTARTS = 5
# Rounds of box extension of the kit's headline fits (``fit``'s ``extend``). A parameter that ends
# on a bound the data do not set is stopped by the box, not fitted: that side of its box is moved
# out by the box's width and the fit continued from where it stopped (a swarm seeded with it, then
# the refinement), until no such parameter is on a bound. The rigs' identification runs ended with
# the cooling envelope's amplitude b0 on the preset's 4 s; continued, b0 ends inside at 5.7-13.4 s
# with the offset b3 lower, the fit a hair better and the holds within 0.06 N/m of before
# (docs/control_scores.md, 2026-12-25).
EXTEND_ROUNDS = 4
# Bounds that are part of the model, never extended: amplitudes and slopes > 0 (the envelopes rise
# with temperature: the sign symmetry a0 tanh(a1 T + a2) = -a0 tanh(-a1 T - a2) removed), thresholds
# c >= 0 (a play operator's half-width), weights that do not grow with the threshold (tau >= 0),
# and rho's box (the scale's convention; it is fixed unless a caller frees it).
MODEL_BOUNDS = frozenset({("a0", "lower"), ("b0", "lower"), ("a1", "lower"), ("b1", "lower"),
                          ("c", "lower"), ("tau", "lower"), ("rho", "lower"), ("rho", "upper")})


@dataclass
class FitResult:
    """A fitted model: name, parameters, Table 2 metrics on the fitted data, and how it was got.

    cost_pso / cost: MSE after the swarm / after refinement (equal when not refined); history:
    the swarm's best cost per iteration; wall_s: {"pso", "refine"} seconds; bounds: the search
    box the fit used (the data's preset unless one was given); on_bound: the free parameters that
    ended within 0.1 % of the box's width from a bound ("b0 (upper)"); restarts: one {"seed",
    "mse", "on_bound"} per swarm run when several were made (the kept one is ``seed``);
    extensions: one {"round", "seed" (the continuation's swarm), "extended", "mse", "on_bound"}
    per extension of the box (``fit``'s ``extend``), ``bounds`` then being the box the last one
    searched; ``seed`` stays the restart the fit descends from.
    """

    model: str
    params: HysteresisParams
    metrics: dict
    n_samples: int
    seed: int | None
    history: np.ndarray
    cost_pso: float
    cost: float
    n_evals: int
    n_ops: int = 11
    eps: float | None = 1e-3
    fixed: dict = field(default_factory=dict)
    wall_s: dict = field(default_factory=dict)
    bounds: Bounds | None = None
    on_bound: tuple = ()
    restarts: tuple = ()
    extensions: tuple = ()

    def predict(self, T) -> np.ndarray:
        return model_for(self.params, self.n_ops, self.eps).simulate(T)

    def provenance(self) -> dict:
        """How the fit was got, JSON-ready: {"seed" (the run kept), "restarts", "on_bound",
        "extensions"}."""
        return {"seed": self.seed, "restarts": [dict(r) for r in self.restarts],
                "on_bound": list(self.on_bound), "extensions": [dict(e) for e in self.extensions]}

    def to_dict(self) -> dict:
        """JSON-ready: model, parameters, rmse, aae, mrde_pct, n_samples, seed and the details."""
        names = zip(HYSTERESIS_NAMES, self.params.to_array(), strict=True)
        return {"model": self.model, "parameters": {n: float(v) for n, v in names},
                **{k: float(v) for k, v in self.metrics.items()}, "n_samples": self.n_samples,
                "seed": self.seed, "n_ops": self.n_ops, "eps": self.eps, "fixed": self.fixed,
                "mse_pso": self.cost_pso, "mse": self.cost, "n_evals": self.n_evals,
                **self.provenance(), "wall_s": {k: round(v, 3) for k, v in self.wall_s.items()}}


def fit(T, y, model: str = "sgpi", *, n_ops: int = 11, eps: float = 1e-3, bounds: Bounds | None = None,
        fixed=None, options: PSOOptions | None = None, refine_fit: bool | None = None,
        max_nfev: int = 100, seed: int | None = 0, start=None, restarts: int = 1,
        extend: int = 0) -> FitResult:
    """Fit GPI or SGPI to a record: PSO over the free parameters, then (SGPI) refinement.

    Parameters
    ----------
    T : array_like
        Input temperatures [degC] (K samples, time order).
    y : array_like
        Measured output (K,) (e.g. stiffness [N/m] or recovered strain [-]).
    model : str
        'sgpi' or 'gpi'.
    n_ops : int
        Number of play operators.
    eps : float
        SGPI smoothing [operator units].
    bounds : Bounds, optional
        The search box (default bounds_preset of the data).
    fixed : dict, optional
        Search coordinates held constant (default {'rho': normalised_rho(y)}, see
        sma_lab.identify.objective).
    options : PSOOptions, optional
        The swarm's settings.
    refine_fit : bool, optional
        Gradient refinement after the swarm (default True for the SGPI; refining a GPI raises
        ValueError).
    max_nfev : int
        The refinement's evaluation budget.
    seed : int or None
        The swarm's seed.
    start : HysteresisParams or array_like, optional
        Parameter sets (paper coordinates, (m, 11)) placed in the initial swarm, e.g. an SGPI
        fit to warm-start a GPI fit.
    restarts : int
        Independent swarm runs (seeds seed, seed + 1, ...; each refined), the lowest final MSE
        kept (HEADLINE_RESTARTS for the kit's own fits). Needs an integer seed when > 1.
    extend : int
        Rounds of box extension (EXTEND_ROUNDS for the kit's own fits; 0: the box is kept). While
        the kept fit has a parameter on a bound outside MODEL_BOUNDS, that side of the box moves
        out by the box's width and the fit continues from the kept point (one swarm run seeded
        with it, then the refinement); a continuation is kept only where it is no worse.

    Returns
    -------
    FitResult
        The parameters, Table 2 metrics on the record, costs and timings.
    """
    obj = Objective(T, y, model, n_ops, eps, fixed)
    if bounds is None:
        bounds = bounds_preset((obj.T.min(), obj.T.max()), (obj.y.min(), obj.y.max()), n_ops,
                               obj.fixed.get("rho"))
    elif not isinstance(bounds, Bounds):
        raise ValueError("bounds must be a sma_lab.identify.Bounds")
    refine_fit = (model == "sgpi") if refine_fit is None else bool(refine_fit)
    if refine_fit and model != "sgpi":
        raise ValueError("refine_fit: only the SGPI is smooth enough to refine; use refine_fit=False")
    restarts = check_int("restarts", restarts, lo=1)
    extend = check_int("extend", extend, lo=0)
    if restarts > 1 and seed is None:
        raise ValueError("restarts > 1 needs an integer seed (the runs use seed, seed + 1, ...)")
    x0 = None
    if start is not None:
        x0 = obj.free_of(start.to_array() if isinstance(start, HysteresisParams) else start)

    def one_run(s_i, box, start_z):
        res = pso(obj, *_free_box(obj, box), options, s_i, x0=start_z)
        z, cost, wall = res.x, res.cost, {"pso": res.wall_s}
        if refine_fit:
            ref = refine(obj, z, max_nfev=max_nfev, bounds=box)
            wall["refine"] = ref.wall_s
            if ref.cost < cost:  # least_squares never ends worse than its start, but be explicit
                z, cost = ref.x, ref.cost
        return cost, s_i, z, res, wall, _on_bound(obj, z, box)

    runs = [one_run(None if seed is None else int(seed) + i, bounds, x0) for i in range(restarts)]
    best = min(runs, key=lambda r: r[0])
    extensions = []
    for k in range(1, extend + 1):
        sides = _extendable(best[5])
        if not sides:
            break
        bounds, moved = _extended(bounds, sides)
        s_k = None if seed is None else int(seed) + restarts + k - 1
        run = one_run(s_k, bounds, best[2])
        runs.append(run)
        # the box only grew, so the kept point is still inside it: keep whichever is better; the fit
        # keeps the seed of the swarm run it descends from (the continuation's is in its entry)
        if run[0] <= best[0]:
            best = (run[0], best[1]) + run[2:]
        else:
            best = best[:5] + (_on_bound(obj, best[2], bounds),)
        extensions.append({"round": k, "seed": s_k, "extended": moved, "mse": float(best[0]),
                           "on_bound": list(best[5])})
    cost, seed, z, res, wall, edge = best
    wall = {k: sum(r[4].get(k, 0.0) for r in runs) for k in wall}
    summary = (tuple({"seed": r[1], "mse": float(r[0]), "on_bound": list(r[5])} for r in runs[:restarts])
               if restarts > 1 else ())
    params = HysteresisParams.from_array(obj.full(z))
    y_fit = model_for(params, n_ops, obj.eps).simulate(obj.T)
    return FitResult(model, params, fit_metrics(obj.y, y_fit), int(obj.T.size), seed, res.history,
                     res.cost, cost, obj.n_evals, check_n_ops(n_ops), obj.eps, obj.fixed, wall, bounds,
                     edge, summary, tuple(extensions))


def _side(entry: str) -> tuple:
    """("b0", "upper") from an on_bound entry "b0 (upper)"."""
    name, side = entry.split(" (")
    return name, side.rstrip(")")


def _extendable(on_bound) -> list:
    """The on_bound entries ("b0 (upper)") on a side the box set, not the model (MODEL_BOUNDS)."""
    return [e for e in on_bound if _side(e) not in MODEL_BOUNDS]


def _extended(bounds: Bounds, entries) -> tuple:
    """The box with each named side moved out by the parameter's box width, and what moved."""
    d = bounds.as_dict()
    moved = []
    for entry in entries:
        name, side = _side(entry)
        lo, hi = d[name]
        width = hi - lo
        d[name] = (lo, hi + width) if side == "upper" else (lo - width, hi)
        old, new = (hi, hi + width) if side == "upper" else (lo, lo - width)
        moved.append(f"{name} ({side}) {old:.4g} -> {new:.4g}")
    return Bounds.from_dict(d), moved


def _free_box(obj: Objective, box: Bounds) -> tuple:
    """(low, high) of the objective's free search coordinates in the box."""
    return np.asarray(box.low)[obj.free], np.asarray(box.high)[obj.free]


def _on_bound(obj: Objective, z, box: Bounds, frac: float = 1e-3) -> tuple:
    """The free parameters within frac of the box's width from a bound, as "name (lower)" or
    "name (upper)"."""
    low, high = _free_box(obj, box)
    tol = frac * (high - low)
    out = []
    for n, v, lo, hi, t in zip(obj.free_names, z, low, high, tol, strict=True):
        if v <= lo + t or v >= hi - t:
            out.append(f"{n} ({'lower' if v <= lo + t else 'upper'})")
    return tuple(out)


class HysteresisRegressor:
    """A scikit-learn-like estimator: ``fit(T, y)`` then ``predict(T)``; ``score`` is R^2.

    Keyword arguments: model, n_ops, eps, bounds, fixed, options, refine_fit and seed, as for
    ``fit`` (its restarts, extensions, start and max_nfev are not taken); after fitting, ``result_``
    is the FitResult and ``params_`` its HysteresisParams. Predictions start from the virgin state
    at T[0].
    """

    def __init__(self, model: str = "sgpi", *, n_ops: int = 11, eps: float = 1e-3, bounds=None, fixed=None,
                 options: PSOOptions | None = None, refine_fit: bool | None = None, seed: int | None = 0):
        self.model, self.n_ops, self.eps, self.bounds, self.fixed = model, n_ops, eps, bounds, fixed
        self.options, self.refine_fit, self.seed = options, refine_fit, seed

    def fit(self, T, y) -> HysteresisRegressor:
        self.result_ = fit(T, y, self.model, n_ops=self.n_ops, eps=self.eps, bounds=self.bounds,
                           fixed=self.fixed, options=self.options, refine_fit=self.refine_fit, seed=self.seed)
        self.params_ = self.result_.params
        return self

    def predict(self, T) -> np.ndarray:
        if not hasattr(self, "result_"):
            raise ValueError("HysteresisRegressor: call fit(T, y) before predict(T)")
        return self.result_.predict(T)

    def score(self, T, y) -> float:
        y = np.asarray(y, dtype=float)
        return float(1.0 - np.sum((y - self.predict(T)) ** 2) / np.sum((y - y.mean()) ** 2))


# --- fitting a user's file (sma-lab fit) ------------------------------------------------------
TIME_COLUMNS = ("time", "time_s", "t")  # a column with one of these names (any case) must increase
# A fit's cost grows with the rows (one pass over time per swarm iteration of the 40 particles,
# about 5 ms per 1000 rows with the compiled loops, 20 ms with numpy's): 5000 rows is a fit of about
# ten seconds at the default budget (9 s compiled, with one extension of the box) and resolves
# several hysteresis loops in detail. Larger files are decimated to at most this many rows (one
# row in k, evenly), with a message; the models are rate-independent, so what matters is the
# loop's shape, not the sampling rate.
MAX_FIT_ROWS = 5000


@dataclass(frozen=True)
class FitColumns:
    """The two columns a file fit uses, checked, in time order, decimated to at most max_rows.

    T [degC] and y (the output, flipped when asked) as fitted; rows_in_file: data rows read;
    row_step: k when one row in k was kept (1: all rows).
    """

    T: np.ndarray
    y: np.ndarray
    rows_in_file: int
    row_step: int


def read_fit_columns(path, input_col: str, output_col: str, *, flip_output: bool = False,
                     time_col: str | None = None, max_rows: int | None = MAX_FIT_ROWS) -> FitColumns:
    """Read and check the columns `sma-lab fit` fits (all checks before any fitting work).

    The row order is the time order. If the file has a time column (time_col, or one named
    time / time_s / t in any case), it must increase strictly over all rows, else the rows are
    not a record and ValueError says at which data row. flip_output fits max(y) - y (strain that
    falls on heating). The input must vary, the output must vary, there must be MIN_SAMPLES rows
    and the values must lie within the fit's numeric range (objective.check_magnitude); reading
    errors (encoding, NaN, a missing column) are reported by sma_lab.io.load_table with line and
    column.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    input_col, output_col : str
        The input (temperature, degC) and output columns.
    flip_output : bool
        Fit max(y) - y.
    time_col : str, optional
        A column that must increase.
    max_rows : int or None
        Keep one row in ceil(rows / max_rows) when the file has more (None: all rows).

    Returns
    -------
    FitColumns
        The columns and how they were taken.
    """
    from ..io import load_table

    if max_rows is not None:
        max_rows = check_int("max_rows", max_rows, lo=MIN_SAMPLES)
    if input_col == output_col:
        raise ValueError(f"{path}: --input and --output name the same column {input_col!r}")
    table = load_table(path)
    for role, col in (("--input", input_col), ("--output", output_col)):
        if col not in table:
            raise ValueError(f"{path}: no column {col!r} for {role}; available: {', '.join(table)}")
    if time_col is None:
        # a column fitted is never taken for time: "T", a temperature, is not the time "t"
        time_col = next((c for c in table if c.lower() in TIME_COLUMNS
                         and c not in (input_col, output_col)), None)
    elif time_col not in table:
        raise ValueError(f"{path}: no time column {time_col!r}; available: {', '.join(table)}")
    if time_col is not None:
        bad = np.flatnonzero(np.diff(table[time_col]) <= 0)
        if bad.size:
            raise ValueError(f"{path}: rows are not in time order: column {time_col!r} does not increase "
                             f"at data row {int(bad[0]) + 2}")
    T, y = table[input_col], table[output_col]
    if T.size < MIN_SAMPLES:
        raise ValueError(f"{path}: {T.size} data rows; need at least {MIN_SAMPLES} to fit")
    for col, role, v in ((input_col, "--input", T), (output_col, "--output", y)):
        if np.ptp(v) <= 0:
            raise ValueError(f"{path}: column {col!r} ({role}) is constant: nothing to identify")
        try:
            check_magnitude(f"column {col!r} ({role})", v)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    n = int(T.size)
    step = 1 if max_rows is None or n <= max_rows else -(-n // max_rows)
    T, y = T[::step].copy(), y[::step].copy()
    if flip_output:
        y = y.max() - y
    return FitColumns(T, y, n, step)


def fit_table(path, input_col: str, output_col: str, model: str = "sgpi", *, flip_output: bool = False,
              time_col: str | None = None, seed: int | None = 0, options: PSOOptions | None = None,
              refine_fit: bool | None = None, max_rows: int | None = MAX_FIT_ROWS,
              extend: int = EXTEND_ROUNDS) -> FitResult:
    """Fit a model to two columns of a whitespace- or comma-separated file with a header.

    The columns are read and checked by read_fit_columns (time order, variation, numeric range,
    decimation to at most max_rows rows), then fitted by fit.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    input_col, output_col : str
        The input (temperature, degC) and output columns.
    model : str
        'sgpi' or 'gpi'.
    flip_output : bool
        Fit max(y) - y (strain that falls on heating).
    time_col : str, optional
        A column that must increase (default: one named time / time_s / t).
    seed : int or None
        The swarm's seed.
    options : PSOOptions, optional
        The swarm's settings.
    refine_fit : bool, optional
        As for fit.
    max_rows : int or None
        The decimation limit (MAX_FIT_ROWS; None: all rows).
    extend : int
        Rounds of box extension, as for fit (default EXTEND_ROUNDS; 0 keeps the preset box).

    Returns
    -------
    FitResult
        The fit (n_samples: the rows fitted).
    """
    cols = read_fit_columns(path, input_col, output_col, flip_output=flip_output, time_col=time_col,
                            max_rows=max_rows)
    return fit(cols.T, cols.y, model, options=options, refine_fit=refine_fit, seed=seed, extend=extend)
