"""`sma-lab reproduce`: the model section and the command's exit statuses."""

import json
import subprocess
import sys

import pytest

from sma_lab.cli import main


def test_model_section_numbers_and_figure(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path), "--quick", "--section", "model"]) == 0
    res = json.loads((tmp_path / "results.json").read_text())
    m = res["model"]
    assert res["quick"] is True
    assert m["y0"] == pytest.approx(80.617, abs=0.005)
    assert m["y_min"] == pytest.approx(80.6, abs=0.05)
    assert m["y_max"] == pytest.approx(153.3, abs=0.1)
    assert 0 < m["sgpi_gpi_max_abs_diff"] < 2.0
    png = tmp_path / "model_operators.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_unknown_command_and_missing_out_exit_2():
    for argv in (["frobnicate"], ["reproduce"]):
        r = subprocess.run([sys.executable, "-m", "sma_lab.cli", *argv], capture_output=True, text=True)
        assert r.returncode == 2
        assert "usage" in r.stderr


def test_console_script_is_installed():
    import shutil

    exe = shutil.which("sma-lab") or str(__import__("pathlib").Path(sys.executable).parent / "sma-lab")
    r = subprocess.run([exe, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "reproduce" in r.stdout


def test_unknown_section_exits_2_and_writes_nothing(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--section", "nonsense"]) == 2
    assert "nonsense" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_report_puts_the_paper_beside_the_kit(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path), "--quick", "--section", "model"]) == 0
    page = (tmp_path / "report.html").read_text()
    assert "<td>80.619</td><td>80.617</td>" in page  # the paper's printed value beside the kit's
    assert "the formulas" in page  # with its one-line reason
    assert "<img src='model_operators.png'" in page
    assert "Section 'ekf' was not part of this run" in page


def test_a_partial_run_keeps_the_other_sections(tmp_path):
    (tmp_path / "results.json").write_text(json.dumps({"sma_lab_version": "0", "quick": True,
                                                        "ekf": {"seeds": 3}, "timings_s": {"ekf": 1.0}}))
    assert main(["reproduce", "--out", str(tmp_path), "--quick", "--section", "model"]) == 0
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["ekf"] == {"seeds": 3} and "model" in res
    assert set(res["timings_s"]) == {"ekf", "model"}


@pytest.mark.parametrize("earlier_quick", [True, False])
def test_a_partial_run_of_another_size_is_refused(tmp_path, capsys, earlier_quick):
    """A --section run on a results.json of the other size would mix quick and full sections under
    one "quick" flag: refused in one line, the file as it was."""
    text = json.dumps({"sma_lab_version": "0", "quick": earlier_quick, "ekf": {"seeds": 3},
                       "timings_s": {"ekf": 1.0}})
    (tmp_path / "results.json").write_text(text)
    size = [] if earlier_quick else ["--quick"]
    argv = ["reproduce", "--out", str(tmp_path), "--section", "model", *size]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    was = "a --quick" if earlier_quick else "a full"
    assert len(err) == 1 and f"is from {was} run" in err[0] and "give another --out" in err[0]
    assert (tmp_path / "results.json").read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_report_says_how_each_fit_was_got_and_what_ended_on_a_bound():
    from sma_lab.reproduce.report import _identification

    runs = [{"seed": 0, "mse": 0.66, "on_bound": ["b0 (upper)", "tau (upper)"]},
            {"seed": 1, "mse": 0.34, "on_bound": []}]
    fit = {"rmse": 0.58, "aae": 0.29, "mrde_pct": 4.2, "seed": 1, "restarts": runs, "on_bound": []}
    ext = [{"round": 1, "extended": ["b0 (upper) 4 -> 8"], "mse": 0.21, "on_bound": []}]
    ctrl = {"rmse": 0.46, "seed": 2, "restarts": runs, "on_bound": [], "extensions": ext}
    ident = {"rig": {"sgpi": fit, "gpi": {**fit, "on_bound": ["c (upper)"]}}, "rig_controller_model": ctrl}
    page = _identification({"identification": ident})
    assert "SGPI: the best of 2 swarm runs (seed 1 kept); on a bound of the box: none." in page
    assert "GPI: the best of 2 swarm runs (seed 1 kept); on a bound of the box: c (upper)." in page
    assert ("controllers&#x27; SGPI: the best of 2 swarm runs (seed 2 kept); its box extended where it "
            "ended on a bound (b0 (upper) 4 -&gt; 8); on a bound of the box: none.") in page


def test_report_shows_each_rows_steady_error_input_variation_and_worst_limit_cycle(tmp_path):
    from sma_lab.reproduce.report import write_report

    def row(rmse, lc_max):
        step = {"from": 80.0, "to": 90.0, "overshoot_pct": 1.0, "settling_s": 2.0, "rmse": rmse,
                "steady_error": 0.25, "input_tv": 3.5, "limit_cycle_pp": 0.5, "limit_cycle_pp_max": lc_max}
        return {"steps": [step], "average": {k: v for k, v in step.items() if k not in ("from", "to")},
                "rmse_ci95": [rmse - 0.1, rmse + 0.1], "seeds": 10}

    control = {"paper": {"EKF-MPC": row(3.19, 1.75), "PID": row(3.17, 0.125),
                         "Feedforward": row(3.25, 0.0625)}}
    write_report({"control": {**control, "scenario": {"step_s": 40.0}}}, tmp_path)
    page = (tmp_path / "report.html").read_text()
    assert "limit-cycle window" not in page  # 40 s levels: the window is the hold's
    assert "worst limit cycle, any seed and level [N/m]" in page and "input TV per level [A^2]" in page
    assert "<td>EKF-MPC</td><td>3.19</td><td>3.09</td><td>3.29</td><td>10</td><td>-</td><td>0.25</td>" \
           "<td>3.5</td><td>1.75</td>" in page
    write_report({"control": {**control, "scenario": {"step_s": 10.0}}}, tmp_path)  # a quick run's levels
    page = (tmp_path / "report.html").read_text()
    assert "the limit-cycle window (a level's last 10 s) covers the whole level" in page
