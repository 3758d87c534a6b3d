"""The kit as an installed package: build the wheel, install it into a fresh virtual environment
outside the source tree, and run `sma-lab reproduce --quick`, `sma-lab fit` on a shipped file and
`sma-lab bench --help` there.

The fresh environment holds only the wheel; the third-party dependencies are read from the test's
own environment (a path file), so the test needs no download beyond the wheel's build backend and
still proves that nothing of the source tree (data, benchmarks) is needed at run time.
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _copy_source(dst: Path) -> Path:
    """The project's files without the environment, caches and build output."""
    skip = {".venv", ".git", "build", "dist", "site", "student", "results", "test-output", "__pycache__",
            ".pytest_cache", ".ruff_cache", ".hypothesis", ".ipynb_checkpoints"}
    shutil.copytree(ROOT, dst, ignore=lambda d, names: [n for n in names
                                                        if n in skip or n.endswith(".egg-info")])
    return dst


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    src = _copy_source(base / "src")
    wheels = base / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels),
                    str(src)], check=True, capture_output=True, text=True)
    wheel = next(wheels.glob("sma_lab-*.whl"))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    # the dependencies of the running environment, after the fresh one's own site-packages (which
    # gets the wheel); its editable finder for the source tree is not loaded from a path file
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(site),
                    str(wheel)], check=True, capture_output=True, text=True)
    work = base / "work"
    work.mkdir()
    environ = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    environ["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{environ.get('PATH', '')}"
    environ["MPLBACKEND"] = "Agg"

    def run(*args, timeout=600):
        return subprocess.run([str(py), "-m", "sma_lab.cli", *args], cwd=work, env=environ,
                              capture_output=True, text=True, timeout=timeout)

    return {"py": py, "run": run, "work": work, "env": environ, "site": site}


def test_the_installed_package_is_the_wheel_and_carries_its_data(installed):
    code = ("import sma_lab, sma_lab.io as io; from sma_lab import tuning_protocol as tp, selfcheck; "
            "print(sma_lab.__file__); print(io.RIG_CSV.is_file()); print(len(io.load_flexinol(100)['T'])); "
            "print(all(sorted(tp.load_stored(n)['controllers']) == ['EKF-MPC', 'Feedforward', 'PID'] "
            "for n in ('paper', 'rig'))); print(len(selfcheck._load(selfcheck.answers_path())) > 20)")
    out = subprocess.run([str(installed["py"]), "-c", code], cwd=installed["work"], env=installed["env"],
                         capture_output=True, text=True, check=True)
    where, has_csv, n, tunings, answers = out.stdout.split()
    assert Path(where).is_relative_to(installed["site"]), where
    assert not Path(where).is_relative_to(ROOT)
    assert has_csv == "True" and n == "499"
    assert tunings == "True" and answers == "True"  # the stored tunings and the hashed answers ride along


def test_fit_on_a_shipped_file_from_the_installed_package(installed):
    site = installed["site"]
    data = site / "sma_lab" / "data" / "niti-flexinol" / "filtered_data_100MPa.txt"
    r = installed["run"]("fit", str(data), "--input", "Temperature", "--output", "Strain", "--flip-output",
                         "--iters", "20", "--particles", "12", "--json", "fit.json")
    assert r.returncode == 0, r.stderr
    doc = json.loads((installed["work"] / "fit.json").read_text())
    assert doc["model"] == "sgpi" and doc["n_samples"] == 499 and doc["rmse"] > 0


def test_reproduce_quick_from_the_installed_package(installed):
    # the sections that read the shipped data; the control section runs in-process in
    # tests/test_closed_loop.py (its stored tunings are checked above)
    r = installed["run"]("reproduce", "--out", "results", "--quick", "--section", "model", "--section",
                         "identification", "--section", "ekf", timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads((installed["work"] / "results" / "results.json").read_text())
    assert res["quick"] is True
    assert {"model", "identification", "ekf"} <= set(res)
    ctrl = res["identification"]["rig_controller_model"]  # beside Table 2: the rig MPC's own fit
    assert ctrl["fitted_against"] == "spring"
    assert 0 < ctrl["rmse"] < res["identification"]["rig"]["sgpi"]["rmse"]  # 0.46 vs 0.81 N/m
    # the best of several swarm runs, each reported with what ended on a bound (quick Table 2: one run)
    assert len(ctrl["restarts"]) > 1 and ctrl["seed"] in [r["seed"] for r in ctrl["restarts"]]
    # continued where it ended on a bound (b0 on the preset's 4): no worse than its best restart
    last = ctrl["extensions"][-1]
    assert last["mse"] == pytest.approx(ctrl["rmse"] ** 2, rel=1e-6) and last["on_bound"] == []
    assert min(r["mse"] for r in ctrl["restarts"]) >= last["mse"]
    assert "on_bound" in ctrl and res["identification"]["rig"]["sgpi"]["restarts"] == []
    assert (installed["work"] / "results" / "report.html").is_file()


def test_bench_runs_from_the_installed_package(installed):
    r = installed["run"]("bench", "--help")
    assert r.returncode == 0 and "--only" in r.stdout
    r = installed["run"]("bench", "--only", "nosuch", "--out", "b")
    assert r.returncode == 2 and "known: ekf, identify, mpc" in r.stderr
