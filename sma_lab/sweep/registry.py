"""The registry of point kinds and their knobs (Knob, Stage, PointKind, KINDS, add_knob), and the
validators the knobs use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .._checks import check_bool, check_choice, check_eps, check_int, check_number, check_seed

# BLAS / OpenMP thread pools of one worker: one thread each, so n workers use n cores
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
ROLES = ("replicate", "plant", "scenario", "method")  # all but "method" key the random numbers
TABLE_NAME = "results"
_UNSET = None

# --- the registry: knobs and point kinds ---------------------------------------------------------
@dataclass(frozen=True)
class Knob:
    """One parameter a grid can set.

    Parameters
    ----------
    name : str
        The key in a grid and the column in the table.
    default : object
        The value when a grid does not set it (None: unset, the knob is then dropped).
    check : callable
        check(name, value) -> the validated, normalised value (ValueError naming ``name``).
    role : str
        'replicate' (the seed), 'plant', 'scenario' or 'method'. Knobs of every role but
        'method' key the point's random numbers (module docstring).
    doc : str
        One line for `sma-lab sweep --example` and the docs (with the unit).
    when : callable, optional
        when(point) -> bool: whether the knob applies to a point (a dict of the knobs set so
        far); None: always.
    """

    name: str
    default: object
    check: object
    role: str
    doc: str
    when: object = None

    def applies(self, point: dict) -> bool:
        """Whether this knob applies to a point (its ``when`` rule)."""
        return self.when is None or bool(self.when(point))


@dataclass
class Stage:
    """Work shared by many points of a kind (e.g. a rig's identification), computed once per key.

    key(point) -> dict or None (None: this point does not need the stage); run(point, *earlier)
    -> a picklable object, given the outputs of the kind's earlier stages for the same point.
    """

    name: str
    key: object
    run: object


@dataclass
class PointKind:
    """A kind of point: its knobs (in column order), shared stages and the point runner.

    run(point, *stage_outputs, seeds) -> dict of metrics, where seeds is the point's
    numpy.random.SeedSequence. check(where, point), optional: raises ValueError for a point whose
    knobs are each valid but not together (so a grid is refused when it is loaded, not point by
    point in the results). cost(point) -> a rough relative run time (any unit, same kind
    only), or None: on Dask the costly points start first, so that a short point, not a long one,
    is what the last busy worker runs while the others wait (longest-first list scheduling,
    _run_on_dask).
    """

    name: str
    run: object
    doc: str
    knobs: dict = field(default_factory=dict)
    stages: tuple = ()
    cost: object = None
    check: object = None


KINDS: dict[str, PointKind] = {}


def add_knob(kind: str, knob: Knob) -> Knob:
    """Register a knob for a point kind (appended to its columns).

    Parameters
    ----------
    kind : str
        A registered point kind.
    knob : Knob
        The knob (its name must be new for that kind).

    Returns
    -------
    Knob
        The knob.
    """
    k = KINDS[check_choice("kind", kind, tuple(KINDS))]
    if knob.name in k.knobs:
        raise ValueError(f"kind {kind!r} already has a knob {knob.name!r}")
    check_choice(f"knob {knob.name!r}: role", knob.role, ROLES)
    k.knobs[knob.name] = knob
    return knob


def _int(lo=None, hi=None):
    return lambda name, v: check_int(name, v, lo=lo, hi=hi)


def _num(**kw):
    return lambda name, v: check_number(name, v, **kw)


def _opt(check):
    """A check that also lets None through (a knob left unset)."""
    return lambda name, v: None if v is None else check(name, v)


def _choice(*choices):
    return lambda name, v: check_choice(name, v, choices)


def _seed(name, v):
    return check_seed(v, name)


def _eps(name, v):
    return check_eps(v, name)


def _bool(name, v):
    return check_bool(name, v)


