"""Self-checks for the course's exercises that do not give the answer away.

An exercise's ``# SELF-CHECK`` cell calls :func:`check` with the exercise's key and the student's
values::

    from sma_lab.selfcheck import check
    check("02.2", eps_star=eps_star, rtol=0.05)

``check`` compares each value with the instructor's, stored in ``sma_lab/data/answers.json``
only as salted SHA-256 hashes of the *quantised* value: a float x is reduced to the integer
``round(x / atol)`` (or, with ``rtol``, to ``round(log|x| / log(1 + rtol))`` and its sign), an
integer, a bool or a string is used as it is; arrays and dicts are hashed element by element
(their shape and keys are stored in clear). A value passes when its quantised form, or one of its
two neighbours, has the stored hash, i.e. when it is within about one to two steps of the answer.
On success it prints ``Exercise 2 passed``; otherwise it raises :class:`SelfCheckError` (an
AssertionError) naming the value that is not right yet, never the expected value. A self-check
cell run before its exercise has defined the answer says so in one line (in IPython, see
:func:`install_name_hint`) instead of showing a ``NameError``'s traceback.

The stored hashes are made from the instructor notebooks, not typed in: ``sma-lab answers``
runs the exercise sections of the instructor notebooks with the environment variable
``SMA_LAB_RECORD_ANSWERS`` pointing to the answer file, and in that mode ``check`` records instead
of comparing. The hashing keeps the answer out of the student's files; it is a deterrent, not a
lock (a small integer answer can be found by trying candidates, as it could by guessing).
"""

from __future__ import annotations

import builtins
import hashlib
import json
import linecache
import math
import os
import re
from pathlib import Path

import numpy as np

RECORD_ENV = "SMA_LAB_RECORD_ANSWERS"
ANSWERS_ENV = "SMA_LAB_ANSWERS"
_SALT = "sma-lab/selfcheck/v1"
DEFAULT_ATOL = 1e-6


class SelfCheckError(AssertionError):
    """A self-check found a value that is not right yet (the message names it)."""

    def _render_traceback_(self) -> list[str]:
        # IPython shows what this returns instead of the traceback: the student's mistake is the
        # message, not the package's frames it passed through
        return [f"SelfCheckError: {self}"]


_CHECK_KEY = re.compile(r"""check\(\s*["']([0-9a-z]+\.[0-9]+)["']""")


def _name_hint(shell, etype, value, tb, tb_offset=None) -> None:
    """IPython's handler for a NameError (it shows the error itself): one line when a self-check
    cell's own code names an answer its exercise has not defined yet, the usual traceback for any
    other NameError."""
    last = tb
    while last.tb_next is not None:
        last = last.tb_next
    frame = last.tb_frame
    # the cell's top-level code, not a function the check calls (a NameError there is a bug in it)
    source = "".join(linecache.getlines(frame.f_code.co_filename))
    if frame.f_code.co_name == "<module>" and frame.f_globals is shell.user_ns and "# SELF-CHECK" in source:
        key = _CHECK_KEY.search(source)
        which = exercise_label(key.group(1)) if key else "the exercise"
        name = getattr(value, "name", None) or "an answer"
        shell._showtraceback(etype, value, [
            f"NameError: `{name}` is not defined yet: {which} is not done. Run its cell above (it stops "
            f"with NotImplementedError until your code replaces that line), then this check."])
    else:
        shell.showtraceback((etype, value, tb), tb_offset=tb_offset)


def install_name_hint() -> bool:
    """Show a self-check run before its exercise as one line instead of a NameError's traceback.

    Installed when this module is imported in IPython (a self-check cell imports it before it names
    the answers). It takes IPython's custom-exception slot only if that slot is free (or already
    this handler), so a handler of the user's own stays.

    Returns
    -------
    bool
        True when the handler is in place (False outside IPython or when the slot is taken).
    """
    # IPython puts get_ipython in the builtins of the code it runs: no import of IPython here, so the
    # self-checks stay free of the notebook machinery (and work the same in plain Python)
    shell = getattr(builtins, "get_ipython", lambda: None)()
    if shell is None or not hasattr(shell, "set_custom_exc"):
        return False
    if tuple(shell.custom_exceptions) == (NameError,) and getattr(shell, "_sma_lab_name_hint", False):
        return True
    if shell.custom_exceptions:
        return False
    shell.set_custom_exc((NameError,), _name_hint)
    shell._sma_lab_name_hint = True
    return True


def answers_path() -> Path:
    """The answer file in use.

    Returns
    -------
    pathlib.Path
        ``$SMA_LAB_ANSWERS`` if set, else the file shipped in ``sma_lab/data``.
    """
    env = os.environ.get(ANSWERS_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "data" / "answers.json"


def exercise_label(key: str) -> str:
    """``"02.3"`` -> ``"Exercise 3"`` (the notebook prefix is left out of the pass line)."""
    return f"Exercise {key.rsplit('.', 1)[-1]}"


def _leaves(name, value):
    """Flatten a value into (path, leaf) pairs and a clear-text structure description."""
    if isinstance(value, dict):
        keys = sorted(value, key=repr)
        out = []
        for k in keys:
            sub, _ = _leaves(f"{name}[{k!r}]", value[k])
            out += sub
        return out, {"dict": [repr(k) for k in keys]}
    if isinstance(value, str | bool | int | float | np.generic) or value is None:
        return [(name, value)], {"shape": []}
    arr = np.asarray(value)
    if arr.dtype == object:
        raise SelfCheckError(f"{name}: cannot check a value of type {type(value).__name__}")
    return [(f"{name}[{i}]", v) for i, v in enumerate(arr.ravel().tolist())], {"shape": list(arr.shape)}


def _kind(leaf) -> str:
    if leaf is None:
        return "none"
    if isinstance(leaf, str):
        return "str"
    if isinstance(leaf, bool | np.bool_):
        return "bool"
    if isinstance(leaf, int | np.integer):
        return "int"
    if isinstance(leaf, float | np.floating):
        return "float"
    raise SelfCheckError(f"cannot check a value of type {type(leaf).__name__}")


def _token(leaf, kind: str, mode: str, step: float) -> list[str]:
    """The quantised form(s) of a leaf: the value's own and, for floats, its two neighbours."""
    if kind != "float":
        return [f"{kind}:{leaf}"]
    x = float(leaf)
    if not math.isfinite(x):
        return [f"float:{x}"]
    if mode == "rel":
        if x == 0.0:
            return ["rel:0"]
        k = round(math.log(abs(x)) / math.log1p(step))
        sign = "+" if x > 0 else "-"
        return [f"rel:{sign}{k + d}" for d in (0, -1, 1)]
    k = round(x / step)
    return [f"abs:{k + d}" for d in (0, -1, 1)]


def _hash(key: str, path: str, token: str) -> str:
    return hashlib.sha256(f"{_SALT}|{key}|{path}|{token}".encode()).hexdigest()[:20]


def _tol(tol, name):
    if isinstance(tol, dict):
        return tol.get(name)
    return tol


def _entry(key, name, value, atol, rtol) -> dict:
    r = _tol(rtol, name)
    mode, step = ("rel", float(r)) if r is not None else ("abs", float(_tol(atol, name) or DEFAULT_ATOL))
    if step <= 0:
        raise ValueError(f"{name}: the tolerance must be > 0, got {step}")
    leaves, structure = _leaves(name, value)
    kinds = [_kind(v) for _, v in leaves]
    return {**structure, "mode": mode, "step": step, "kinds": kinds,
            "hashes": [_hash(key, p, _token(v, k, mode, step)[0])
                       for (p, v), k in zip(leaves, kinds, strict=True)]}


def _load(path: Path) -> dict:
    if not path.exists():
        return {}
    return json.loads(path.read_text(encoding="utf-8"))


def _record(key: str, values: dict, atol, rtol) -> None:
    path = Path(os.environ[RECORD_ENV])
    table = _load(path)
    table[key] = {name: _entry(key, name, v, atol, rtol) for name, v in values.items()}
    table = dict(sorted(table.items()))
    from .io import atomic_write_text

    text = json.dumps(table, indent=1, sort_keys=True, allow_nan=False)
    atomic_write_text(path, text + "\n", overwrite=True)


def _compare(key: str, name: str, value, stored: dict) -> str | None:
    """None when the value matches, else a message that does not reveal the answer."""
    try:
        leaves, structure = _leaves(name, value)
        kinds = [_kind(v) for _, v in leaves]
    except SelfCheckError as e:
        return str(e)
    if "dict" in stored:
        if structure.get("dict") != stored["dict"]:
            return f"`{name}` should be a dict with the keys {', '.join(stored['dict'])}"
    elif structure.get("shape") != stored["shape"]:
        want = tuple(stored["shape"])
        got = tuple(structure.get("shape", ()))
        return f"`{name}` should have shape {want}, it has shape {got}"
    bad = 0
    for (path, leaf), kind, want_kind, want in zip(leaves, kinds, stored["kinds"], stored["hashes"],
                                                   strict=True):
        if want_kind == "float" and kind in ("int", "bool") and not isinstance(leaf, bool | np.bool_):
            kind, leaf = "float", float(leaf)
        if want_kind == "int" and kind == "float" and float(leaf).is_integer():
            kind, leaf = "int", int(leaf)
        if kind != want_kind:
            return f"`{path}` should be a {want_kind}, it is a {kind}"
        if want not in (_hash(key, path, t) for t in _token(leaf, kind, stored["mode"], stored["step"])):
            bad += 1
    if bad:
        where = "" if len(leaves) == 1 else f" ({bad} of {len(leaves)} entries)"
        return f"`{name}` is not right yet{where}"
    return None


def check(key: str, *, atol=None, rtol=None, quiet: bool = False, **values) -> bool:
    """Check an exercise's values against the stored (hashed) answer and print a pass line.

    Parameters
    ----------
    key : str
        The exercise, ``"<notebook prefix>.<number>"``, e.g. ``"02.2"`` or ``"01b.1"``.
    atol : float or dict, optional
        Absolute quantisation step of float values (one for all, or per name); default 1e-6.
    rtol : float or dict, optional
        Relative step instead (per name or for all): the check works on log|x|.
    quiet : bool
        Do not print the pass line.
    **values
        The student's values by name (numbers, bools, strings, arrays, dicts of them).

    Returns
    -------
    bool
        True (a wrong value raises instead).

    Raises
    ------
    SelfCheckError
        If a value is missing from the answer file or does not match (the message names the
        value, never the expected one).
    """
    if not values:
        raise ValueError("check() needs at least one value to check")
    if os.environ.get(RECORD_ENV):
        _record(key, values, atol, rtol)
        if not quiet:
            print(f"{exercise_label(key)} recorded")
        return True
    table = _load(answers_path())
    if key not in table:
        raise SelfCheckError(f"no stored answer for exercise {key}: run `sma-lab answers` (instructors)")
    stored = table[key]
    missing = sorted(set(stored) - set(values))
    if missing:
        raise SelfCheckError(f"{exercise_label(key)}: check() also needs {', '.join(missing)}")
    wrong = []  # every value that is not right yet, so that one run says all of them
    for name, value in values.items():
        if name not in stored:
            raise SelfCheckError(f"{exercise_label(key)}: `{name}` is not part of this exercise")
        msg = _compare(key, name, value, stored[name])
        if msg is not None:
            wrong.append(msg)
    if wrong:
        raise SelfCheckError(f"{exercise_label(key)}: {'; '.join(wrong)}")
    if not quiet:
        print(f"{exercise_label(key)} passed")
    return True


def passed(key: str, **kwargs) -> bool:
    """Like :func:`check`, quietly, returning False instead of raising.

    Parameters
    ----------
    key : str
        The exercise key.
    **kwargs
        The values and tolerances, as for :func:`check`.

    Returns
    -------
    bool
        Whether every value matches.
    """
    try:
        return check(key, quiet=True, **kwargs)
    except SelfCheckError:
        return False


def ok(label: str) -> None:
    """Print the pass line of a self-check that asserts properties itself (no stored answer).

    Parameters
    ----------
    label : str
        The exercise key (``"04.1"``) or label.
    """
    print(f"{exercise_label(label) if '.' in label else label} passed")


install_name_hint()
