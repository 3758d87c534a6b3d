"""sma_lab._cache: entries keyed by arguments and source, damaged entries recomputed, off switch."""

import os
import pickle

from sma_lab import _cache


def test_a_value_is_computed_once_then_read_back(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    calls = []

    def compute():
        calls.append(1)
        return {"a": [1.0, 2.0]}

    assert _cache.cached("t", (1, 2.0), compute) == {"a": [1.0, 2.0]}
    assert _cache.cached("t", (1, 2.0), compute) == {"a": [1.0, 2.0]}
    assert len(calls) == 1
    _cache.cached("t", (1, 3.0), compute)  # other arguments: another entry
    assert len(calls) == 2 and len(list(tmp_path.glob("t-*.pickle"))) == 2


def test_a_damaged_entry_is_recomputed_and_replaced(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    _cache.cached("t", "k", lambda: 1)
    (entry,) = tmp_path.glob("t-*.pickle")
    entry.write_bytes(b"not a pickle")
    assert _cache.cached("t", "k", lambda: 2) == 2
    assert pickle.loads(entry.read_bytes()) == 2


def test_off_computes_every_time_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", "off")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    calls = []
    for _ in range(2):
        _cache.cached("t", "k", lambda: calls.append(1))
    assert len(calls) == 2 and not any(tmp_path.iterdir())


def test_the_key_includes_the_source(tmp_path, monkeypatch):
    monkeypatch.setenv("SMA_LAB_CACHE", str(tmp_path))
    _cache.cached("t", "k", lambda: 1)
    monkeypatch.setattr(_cache, "source_digest", lambda: "another version of the code")
    assert _cache.cached("t", "k", lambda: 2) == 2


def test_processes_starting_together_compute_an_entry_once(tmp_path):
    import subprocess
    import sys

    # each process appends a line to a log when it computes; the computation takes 1 s, so the
    # second process asks for the entry while the first still computes it
    code = ("import sys, time; from sma_lab import _cache\n"
            "def compute():\n"
            "    open(sys.argv[1], 'a').write('computed\\n'); time.sleep(1.0); return 42\n"
            "print(_cache.cached('t', 'k', compute))\n")
    log = tmp_path / "log.txt"
    env = {**os.environ, "SMA_LAB_CACHE": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", code, str(log)], env=env, stdout=subprocess.PIPE,
                              text=True) for _ in range(3)]
    outs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert outs == ["42"] * 3
    assert log.read_text().splitlines() == ["computed"]
