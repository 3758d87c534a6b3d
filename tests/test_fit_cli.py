"""`sma-lab fit`: fits a user's file, writes the JSON, and rejects bad files with exit status 2."""

import json

import numpy as np
import pytest

from sma_lab.cli import main
from sma_lab.io import DATA_DIR

FLEXINOL_100 = DATA_DIR / "niti-flexinol" / "filtered_data_100MPa.txt"
SMALL = ["--particles", "16", "--iters", "25"]  # the defaults are tested for speed in the benchmark


def _table(path, T, y, extra=None, sep=" "):
    cols = {"Temperature": T, "Strain": y, **(extra or {})}
    lines = [sep.join(cols)] + [sep.join(f"{v:.6g}" for v in row) for row in zip(*cols.values(), strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _loop(n=60):
    T = np.r_[np.linspace(30, 140, n // 2), np.linspace(140, 30, n - n // 2)]
    return T, 0.02 * (1 + np.tanh((T - 80) / 10))


def test_fit_flexinol_recovered_strain_writes_the_contract_json(tmp_path, capsys):
    out = tmp_path / "fit.json"
    rc = main(["fit", str(FLEXINOL_100), "--input", "Temperature", "--output", "Strain", "--flip-output",
               "--json", str(out), "--seed", "3", *SMALL])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert {"model", "parameters", "rmse", "aae", "mrde_pct", "n_samples", "seed"} <= set(doc)
    assert doc["model"] == "sgpi" and doc["seed"] == 3 and doc["n_samples"] == 499
    assert doc["flip_output"] is True
    strain = np.loadtxt(FLEXINOL_100, skiprows=1)[:, 1]
    assert 0 < doc["rmse"] < 0.1 * np.ptp(strain)  # a loop, not a constant
    assert "rmse" in capsys.readouterr().out


def test_gpi_and_comma_separated_files_with_a_time_column_are_accepted(tmp_path):
    T, y = _loop()
    f = _table(tmp_path / "loop.csv", T, y, {"time_s": np.arange(T.size) * 0.1}, sep=",")
    out = tmp_path / "gpi.json"
    assert main(["fit", str(f), "--input", "Temperature", "--output", "Strain", "--model", "gpi",
                 "--json", str(out), *SMALL]) == 0
    assert json.loads(out.read_text())["model"] == "gpi"


def _fails(capsys, argv, *words):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


def test_missing_column_nan_and_too_few_samples_exit_2(tmp_path, capsys):
    T, y = _loop()
    good = _table(tmp_path / "good.txt", T, y)
    out = str(tmp_path / "o.json")
    _fails(capsys, ["fit", str(good), "--input", "Temp", "--output", "Strain", "--json", out], "'Temp'")
    nan = tmp_path / "nan.txt"
    nan.write_text(good.read_text().replace(f"{y[5]:.6g}", "nan", 1))
    _fails(capsys, ["fit", str(nan), "--input", "Temperature", "--output", "Strain", "--json", out], "NaN")
    few = _table(tmp_path / "few.txt", T[:8], y[:8])
    _fails(capsys, ["fit", str(few), "--input", "Temperature", "--output", "Strain", "--json", out],
           "at least")
    flat = _table(tmp_path / "flat.txt", np.full(T.size, 50.0), y)
    _fails(capsys, ["fit", str(flat), "--input", "Temperature", "--output", "Strain", "--json", out],
           "constant")
    assert not (tmp_path / "o.json").exists()


def test_rows_out_of_time_order_exit_2(tmp_path, capsys):
    T, y = _loop()
    t = np.arange(T.size) * 0.1
    t[[20, 21]] = t[[21, 20]]
    f = _table(tmp_path / "shuffled.txt", T, y, {"time": t})
    _fails(capsys, ["fit", str(f), "--input", "Temperature", "--output", "Strain", "--json",
                    str(tmp_path / "o.json")], "time order", "row 22")


def test_a_temperature_named_T_is_not_taken_for_the_time_column(tmp_path, capsys):
    T, y = _loop()
    f = tmp_path / "Tk.csv"
    np.savetxt(f, np.c_[T, y], fmt="%.6g", delimiter=",", header="T,k", comments="")
    argv = ["fit", str(f), "--input", "T", "--output", "k", "--json", str(tmp_path / "o.json"), *SMALL]
    assert main(argv) == 0
    t = np.arange(T.size) * 0.1  # with a time column "t" beside it, that one is checked
    t[[20, 21]] = t[[21, 20]]
    np.savetxt(f, np.c_[t, T, y], fmt="%.6g", delimiter=",", header="t,T,k", comments="")
    _fails(capsys, ["fit", str(f), "--input", "T", "--output", "k", "--json", str(tmp_path / "p.json")],
           "column 't' does not increase")


def test_a_semicolon_separated_file_is_named_as_such(tmp_path, capsys):
    T, y = _loop()
    f = _table(tmp_path / "semi.csv", T, y, sep=";")
    _fails(capsys, ["fit", str(f), "--input", "Temperature", "--output", "Strain", "--json",
                    str(tmp_path / "o.json")], "one header field", "commas or whitespace")


def test_existing_json_is_kept_unless_force(tmp_path, capsys):
    T, y = _loop()
    f = _table(tmp_path / "loop.txt", T, y)
    out = tmp_path / "o.json"
    out.write_text("keep me")
    argv = ["fit", str(f), "--input", "Temperature", "--output", "Strain", "--json", str(out), *SMALL]
    _fails(capsys, argv, "exists", "--force")
    assert out.read_text() == "keep me"
    assert main(argv + ["--force"]) == 0
    assert json.loads(out.read_text())["n_samples"] == T.size


def test_bad_budget_is_a_usage_error(tmp_path, capsys):
    T, y = _loop()
    f = _table(tmp_path / "loop.txt", T, y)
    _fails(capsys, ["fit", str(f), "--input", "Temperature", "--output", "Strain", "--json",
                    str(tmp_path / "o.json"), "--particles", "1"], "--particles", ">= 2")


def test_a_negative_extend_is_a_usage_error_and_extensions_are_reported(tmp_path, capsys):
    T, y = _loop()
    f = _table(tmp_path / "loop.txt", T, y)
    base = ["fit", str(f), "--input", "Temperature", "--output", "Strain", *SMALL]
    _fails(capsys, [*base, "--json", str(tmp_path / "o.json"), "--extend", "-1"], "--extend")
    assert not (tmp_path / "o.json").exists()
    out = tmp_path / "kept.json"
    assert main([*base, "--json", str(out), "--extend", "0"]) == 0
    assert json.loads(out.read_text())["extensions"] == []  # the preset box, kept


@pytest.mark.parametrize("missing", ["--input", "--json"])
def test_required_options(tmp_path, missing):
    argv = ["fit", str(FLEXINOL_100), "--input", "Temperature", "--output", "Strain", "--json", "x.json"]
    i = argv.index(missing)
    with pytest.raises(SystemExit) as e:
        main(argv[:i] + argv[i + 2:])
    assert e.value.code == 2
