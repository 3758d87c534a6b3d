"""A small on-disk cache for long, deterministic computations (a rig's identification run).

A rig's identification (sma_lab.pipeline.identify_rig: the experiment, the thermal fit, a PSO)
takes half a minute and gives the same result for the same rig, seed and code; every notebook,
sweep worker and `sma-lab` command that needs the rig's model would otherwise repeat it. The
cache keys each entry by its arguments and by a digest of the package's source, so an edit to any
module computes afresh; entries are pickles written atomically (sma_lab.io), and an unreadable
entry is recomputed and replaced. Processes that ask for the same entry at once compute it once:
the first holds a lock on it (POSIX flock) while the others wait and then read it.

Where: ``$SMA_LAB_CACHE`` if set, else ``$XDG_CACHE_HOME/sma-lab`` (``~/.cache/sma-lab``).
``SMA_LAB_CACHE=off`` turns the cache off.
"""

from __future__ import annotations

import hashlib
import os
import pickle
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

OFF = ("off", "0", "no", "false", "")


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off (module docstring).

    Returns
    -------
    pathlib.Path or None
        The folder (not necessarily existing yet).
    """
    env = os.environ.get("SMA_LAB_CACHE")
    if env is not None:
        return None if env.strip().lower() in OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "sma-lab"


@lru_cache(maxsize=1)
def source_digest() -> str:
    """sha256 over the package's Python sources (path and content): a code change is a new key.

    Returns
    -------
    str
        The hex digest.
    """
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def cached(name: str, key, compute):
    """compute() through the cache: the stored value for (name, key, source) or a fresh one.

    Parameters
    ----------
    name : str
        What is cached (the entry's file name prefix).
    key : object
        The arguments; their repr must determine the result (dataclasses of numbers do).
    compute : callable
        compute() -> the value (picklable).

    Returns
    -------
    object
        The value.
    """
    folder = cache_dir()
    if folder is None:
        return compute()
    digest = hashlib.sha256(f"{name}|{key!r}|{source_digest()}".encode()).hexdigest()[:32]
    path = folder / f"{name}-{digest}.pickle"
    found, value = _read(path)
    if found:
        return value
    # one process computes an entry, the others wait for it (two notebooks, sweep workers and test
    # workers starting together would otherwise each spend the half minute on the same rig)
    with _exclusive(path.with_suffix(".lock")):
        found, value = _read(path)
        if found:
            return value
        value = compute()
        try:
            from .io import atomic_write_bytes

            atomic_write_bytes(path, pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL), overwrite=True,
                               result=False)
        except OSError:  # a read-only home or a full disk only costs the next run the time
            pass
    return value


def _read(path: Path) -> tuple[bool, object]:
    try:
        with open(path, "rb") as fh:
            return True, pickle.load(fh)
    except FileNotFoundError:
        return False, None
    except Exception:  # a damaged entry (disk full, an older format): compute it again
        return False, None


@contextmanager
def _exclusive(lock: Path):
    """Hold an exclusive advisory lock on the file lock (POSIX flock; released by the OS if the
    holder dies). Where no lock can be taken (Windows, a read-only folder) the caller computes
    without one: at worst two processes compute the same entry."""
    try:
        import fcntl

        lock.parent.mkdir(parents=True, exist_ok=True)
        fh = open(lock, "a")
    except (ImportError, OSError):
        yield
        return
    with fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
