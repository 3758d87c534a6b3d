"""sma_lab.bench.run (sma-lab bench): one JSON per benchmark and a summary; a partial run keeps the others."""

import json
import types

import pytest

from sma_lab.bench import run


@pytest.fixture
def fake_ekf(monkeypatch):
    stub = types.SimpleNamespace(run=lambda quick: {"median_us": 1.0, "quick": quick})
    real = run.importlib.import_module
    monkeypatch.setattr(run.importlib, "import_module",
                        lambda name: stub if name == "sma_lab.bench.bench_ekf" else real(name))


def test_a_partial_run_updates_its_benchmark_and_keeps_the_others(tmp_path, fake_ekf):
    (tmp_path / "summary.json").write_text(json.dumps({"benchmarks": {"bench_mpc": {"kept": True},
                                                                     "bench_ekf": {"median_us": 9.0}}}))
    assert run.main(["--out", str(tmp_path), "--only", "ekf", "--quick"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["benchmarks"]["bench_mpc"] == {"kept": True}
    assert summary["benchmarks"]["bench_ekf"]["median_us"] == 1.0
    assert json.loads((tmp_path / "bench_ekf.json").read_text())["quick"] is True


def test_a_partial_run_refuses_to_replace_a_file_that_is_not_a_summary(tmp_path, fake_ekf):
    (tmp_path / "summary.json").write_text("my notes, not JSON")
    with pytest.raises(ValueError, match="not a benchmark summary"):
        run.main(["--out", str(tmp_path), "--only", "ekf"])
    assert (tmp_path / "summary.json").read_text() == "my notes, not JSON"


def test_an_unknown_benchmark_name_is_refused_naming_the_known_ones(tmp_path):
    with pytest.raises(ValueError, match=r"unknown benchmark idnetify \(known: .*identify"):
        run.main(["--out", str(tmp_path), "--only", "idnetify"])
    assert not (tmp_path / "summary.json").exists()


def test_sma_lab_bench_passes_its_options_to_the_runner(tmp_path, monkeypatch):
    from sma_lab import cli

    seen = []
    monkeypatch.setattr(run, "main", lambda argv: seen.append(argv) or 0)
    assert cli.main(["bench", "--out", str(tmp_path), "--only", "ekf", "--only", "mpc", "--quick"]) == 0
    assert seen == [["--out", str(tmp_path), "--only", "ekf", "--only", "mpc", "--quick"]]


def test_the_mpc_benchmark_judges_each_goal_on_the_interpreted_and_the_compiled_rows():
    from sma_lab.bench.bench_mpc import goals_met

    out = {"goals": {"ipopt_median_ms": 1.5, "speedup_vs_do_mpc": 3.0, "rti_median_ms": 0.3,
                     "table5_run_s": 15.0},
           "sma_lab_ipopt": {"median_ms": 2.0}, "sma_lab_ipopt_compiled": {"median_ms": 1.4},
           "sma_lab_rti": {"median_ms": 0.31}, "sma_lab_rti_compiled": {"skipped": "no C compiler"},
           "speedup_vs_do_mpc": 10.0, "table5_run_s": 15.0}
    m = goals_met(out)
    assert m["ipopt_median_ms"] == {"interpreted": False, "compiled": True}
    assert m["rti_median_ms"] == {"interpreted": False, "compiled": None}  # skipped: not judged
    assert m["speedup_vs_do_mpc"] == {"interpreted": True, "compiled": None}  # at least 3x
    assert m["table5_run_s"] == {"interpreted": True, "compiled": None}  # on the goal is within it
