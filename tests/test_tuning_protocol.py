"""The fair tuning protocol: its search (interior points or reported extensions), the stored
tunings and their use, and the multi-seed control schema with the Oracle row."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sma_lab import paper, sweep
from sma_lab import pipeline as pl
from sma_lab import tuning_protocol as tp
from sma_lab.estimation.ekf import PAPER_Q_STD
from sma_lab.models.hysteresis import matched_eps
from sma_lab.params import PAPER


def _fake_table(optimum: dict, calls: list):
    def tuning_table(controller, space, fixed, seeds, score=None, **kw):
        calls.append({k: list(v) for k, v in space.items()})
        rows = []
        for vals in pd.MultiIndex.from_product(list(space.values()), names=list(space)):
            p = dict(zip(space, vals, strict=True))
            s = sum((math.log(p[k]) - math.log(v)) ** 2 for k, v in optimum.items())
            rows.append({**p, "n": len(seeds), "errors": 0, "score_mean": s, "score_ci_low": s,
                         "score_ci_high": s, "rmse_mean": s, "input_tv_mean": 1.0})
        return pd.DataFrame(rows)

    return tuning_table


def test_search_extends_an_edge_and_ends_inside(monkeypatch):
    calls = []
    monkeypatch.setattr(sweep, "tuning_table", _fake_table({"Kp": 8.0, "Ti": 1.0}, calls))
    axes = {"Kp": tp.Axis(1.0, 2.0, 2, 2), "Ti": tp.Axis(1.0, 2.0, 1, 1)}
    res = tp.search("PID", axes, {"plant": "paper"}, [1], None, {}, log=lambda s: None)
    assert res["chosen"]["Kp"] == pytest.approx(8.0) and res["chosen"]["Ti"] == pytest.approx(1.0)
    assert [e["knob"] for e in res["extended"]] == ["Kp"] and res["extended"][0]["direction"] == "up"
    assert res["on_edge"] == []
    tried = sorted({p["Kp"] for p in res["points"]})
    assert tried[0] < res["chosen"]["Kp"] < tried[-1]
    assert len(res["points"]) == len({(p["Kp"], p["Ti"]) for p in res["points"]})  # each point once


def test_a_sweep_whose_every_point_fails_is_ranked_not_raised(monkeypatch):
    # every run of the sweep fails when it runs (here the solver cannot start): the table says so
    kind = sweep.KINDS["closed_loop"]

    def fails(p, *stages, **kw):
        raise RuntimeError("the solver could not start")

    monkeypatch.setattr(kind, "run", fails)
    fixed = {"plant": "paper", "staircase": "tuning", "step_s": 2.0}
    tab = sweep.tuning_table("EKF-MPC", {"Nc": [5]}, fixed, [101], score=sweep.tv_score(0.01, 1.0),
                             serial=True, log=lambda s: None)
    assert list(tab["n"]) == [0] and list(tab["errors"]) == [1] and tab["score_mean"].isna().all()
    assert "could not start" in tab.attrs["points"]["error"].iloc[0]


def test_search_goes_on_past_a_sweep_whose_every_point_failed(monkeypatch):
    calls, good = [], _fake_table({"Kp": 2.0}, [])

    def flaky(controller, space, fixed, seeds, score=None, **kw):
        calls.append(space)
        tab = good(controller, space, fixed, seeds, score, **kw)
        if len(calls) == 2:  # the second sweep: every run failed
            tab["n"], tab["errors"], tab["score_mean"] = 0, len(seeds), float("nan")
            tab.attrs["points"] = pd.DataFrame({"error": ["RuntimeError: worker lost"]})
        return tab

    monkeypatch.setattr(sweep, "tuning_table", flaky)
    lines = []
    res = tp.search("PID", {"Kp": tp.Axis(1.0, 2.0, 1, 1)}, {"plant": "paper"}, [1, 2], None, {},
                    log=lines.append)
    assert any("every run of" in ln and "worker lost" in ln for ln in lines)
    assert res["chosen"]["Kp"] == pytest.approx(2.0)


def test_confirmation_keeps_the_structure_best_over_all_seeds_not_the_luckiest_search(monkeypatch):
    # structure A won its search by 0.05 N/m on four seeds, B is better on the four confirmation seeds
    conf = {0.0: 4.5, 3.0: 4.2}

    def table(controller, space, fixed, seeds, score=None, **kw):
        assert list(seeds) == list(tp.CONFIRM_SEEDS) and list(space) == ["R"]
        return pd.DataFrame([{"R": space["R"][0], "n": len(seeds), "score_mean": conf[fixed["tail_tau"]]}])

    monkeypatch.setattr(sweep, "tuning_table", table)
    tried = [{"structure": {"tail_tau": 0.0}, "chosen": {"tail_tau": 0.0, "R": 0.1}, "score": 4.30},
             {"structure": {"tail_tau": 3.0}, "chosen": {"tail_tau": 3.0, "R": 0.5}, "score": 4.35}]
    tp.confirm("EKF-MPC", tried, {"plant": "paper"}, tp.TUNING_SEEDS, None, {}, log=lambda s: None)
    assert tp.pick(tried) == 1
    assert tried[0]["score_all"] == pytest.approx(4.40) and tried[1]["score_all"] == pytest.approx(4.275)
    assert tried[1]["confirm_score"] == pytest.approx(4.2)


def _screened(lc, tv=(1.0, 1.0)):
    return {"screen": {"lc_worst": lc, "input_tv_levels": list(tv)}}


def test_the_screening_round_keeps_the_best_candidate_that_neither_hunts_nor_chatters():
    tried = [{"score": 4.0, "score_all": 4.1, **_screened(2.2)},              # best, but hunts
             {"score": 4.2, "score_all": 4.2, **_screened(0.4, (3.1, 3.1))},  # varies 1.55x the PI's
             {"score": 4.2, "score_all": 4.3, **_screened(0.4, (1.0, 5.0))},  # 1.5x over the scan: passes
             {"score": 4.1, "score_all": 4.4, **_screened(0.9)},
             {"score": 3.9, "score_all": 4.0, **_screened(None)}]  # every run failed: does not pass
    assert tp.pick(tried, screened=True, tv_ref=(2.0, 2.0)) == 2
    assert tp.pick(tried, screened=True) == 1  # no reference: the limit cycle only
    assert tp.pick(tried) == 4  # no round: the lowest score over all seeds, as before
    assert tp.passes(tried[3], (2.0, 2.0)) and not tp.passes(tried[0]) and not tp.passes(tried[4])
    assert not tp.passes({"screen": {"lc_worst": 0.1, "input_tv_levels": [1.0, None]}}, (1.0, 1.0))
    # one of its two runs failed: the other's numbers cannot vouch for it
    assert not tp.passes({"screen": {"runs": 2, "n": 1, "lc_worst": 0.1, "input_tv_levels": [1.0, 1.0]}})
    assert tp.passes({"screen": {"runs": 2, "n": 2, "lc_worst": 0.1, "input_tv_levels": [1.0, 1.0]}})
    every = [{"score_all": 4.1, "score": 4.0, **_screened(2.0)},
             {"score_all": 4.0, "score": 4.1, **_screened(3.0)}]
    assert tp.pick(every, screened=True) == 1  # none passes: the lowest score, the round recorded


def test_screening_staircase_scans_the_range_both_ways_in_small_steps_on_other_seeds():
    steps = np.diff(tp.SCREEN_LEVELS)
    assert set(np.abs(steps)) == {4.0}  # smaller than any step of Table 5 or of the tuning staircase
    top = int(np.argmax(tp.SCREEN_LEVELS))
    assert np.all(steps[:top] > 0) and np.all(steps[top:] < 0)  # up the range, then down
    lo, hi = min(paper.TABLE5_LEVELS), max(paper.TABLE5_LEVELS)
    assert min(tp.SCREEN_LEVELS) <= lo and max(tp.SCREEN_LEVELS) >= hi  # the scored range, all of it
    assert not set(tp.SCREEN_SEEDS) & set(range(10))
    sc = tp.tuning_scenario(pl.paper_setup(), 5.0, tp.SCREEN_LEVELS)
    assert sc.levels == tp.SCREEN_LEVELS and sc.step_s == 5.0


def test_search_cache_is_keyed_by_the_code_as_well_as_the_grid(monkeypatch, tmp_path):
    # an edited kit must not be handed the scores its previous version left in --cache
    outs = []

    def table(controller, space, fixed, seeds, score=None, **kw):
        outs.append(kw["out"])
        return _fake_table({"Kp": 1.0}, [])(controller, space, fixed, seeds, score)

    monkeypatch.setattr(sweep, "tuning_table", table)
    axes = {"Kp": tp.Axis(1.0, 2.0, 1, 1)}

    def folders(code):
        monkeypatch.setattr("sma_lab._cache.source_digest", lambda: code)
        outs.clear()
        tp.search("PID", axes, {"plant": "paper"}, [1], None, {}, refine=False, log=lambda s: None,
                  cache=tmp_path)
        return list(outs)

    a, a_again, b = folders("a" * 64), folders("a" * 64), folders("b" * 64)
    assert a == a_again and a and all(p.parent == tmp_path for p in a)
    assert not set(a) & set(b)


def test_an_integer_knob_is_searched_and_extended_with_integers(monkeypatch):
    # the sweep's table hands a horizon back as a float (a DataFrame column): the search must pass
    # integers on to the next sweep (an integer knob refuses 3.0) and choose one
    calls = []
    fake = _fake_table({"Nc": 12.0}, calls)

    def table(controller, space, fixed, seeds, score=None, **kw):
        assert all(type(v) is int for v in space["Nc"]), space
        return fake(controller, space, fixed, seeds, score).astype({"Nc": float})

    monkeypatch.setattr(sweep, "tuning_table", table)
    ax = tp.Axis(3, 2.0, 0, 1, lo=1.0, hi=15.0, integer=True)
    assert ax.grid() == [3, 6] and all(type(v) is int for v in ax.grid())
    res = tp.search("EKF-MPC", {"Nc": ax}, {}, [1], None, {}, log=lambda s: None)
    assert res["chosen"]["Nc"] == 12 and type(res["chosen"]["Nc"]) is int
    assert res["extended"][0]["values"] == [12, 15]  # 24 is past the hard bound 15


def test_search_reports_a_point_left_on_a_hard_bound(monkeypatch):
    monkeypatch.setattr(sweep, "tuning_table", _fake_table({"R": 1e3}, []))
    res = tp.search("EKF-MPC", {"R": tp.Axis(1.0, 10.0, 1, 1, hi=100.0)}, {}, [1], None, {},
                    log=lambda s: None)
    assert res["chosen"]["R"] == 100.0 and res["on_edge"] == ["R"]


def test_tuning_staircase_differs_from_the_scored_one_and_scales_into_the_plant():
    assert tp.TUNING_LEVELS != paper.TABLE5_LEVELS
    assert not set(tp.TUNING_SEEDS) & set(range(10))
    sc = tp.tuning_scenario(pl.paper_setup())
    assert sc.levels == tp.TUNING_LEVELS and sc.step_s == tp.TUNING_STEP_S


def test_tv_score_adds_the_stated_penalties():
    t = pd.DataFrame({"rmse": [2.0, 2.0, 2.0], "input_tv": [0.0, 50.0, 0.0],
                      "limit_cycle_pp": [0.0, 0.0, 3.0]})
    s = sweep.tv_score(tp.TV_COST, 2.0)(t)  # no limit-cycle price: the RMSE and the variation / u_max
    assert list(s) == [2.0, 2.0 + 25.0 * tp.TV_COST, 2.0]
    s = sweep.tv_score(tp.TV_COST, 2.0, tp.LC_COST)(t)
    assert list(s) == [2.0, 2.0 + 25.0 * tp.TV_COST, 2.0 + 3.0 * tp.LC_COST]
    # without the price a table need not have the column
    assert list(sweep.tv_score(0.1)(t[["rmse", "input_tv"]])) == [2.0, 7.0, 2.0]
    with pytest.raises(ValueError, match="tv_cost"):
        sweep.tv_score(-1.0)
    with pytest.raises(ValueError, match="lc_cost"):
        sweep.tv_score(0.1, 1.0, float("nan"))


STORED = sorted(tp.TUNING_DIR.glob("*.json"))


@pytest.mark.parametrize("path", STORED, ids=[p.stem for p in STORED])
def test_stored_tunings_hold_their_command_grid_and_an_interior_choice(path):
    doc = json.loads(path.read_text(encoding="utf-8"))  # strict JSON
    assert doc["command"].startswith("sma-lab tune") and not doc["quick"]
    assert doc["staircase"]["levels_paper_range"] == list(tp.TUNING_LEVELS)
    # made by the protocol as it is: its level length and its seeds
    assert doc["staircase"]["step_s"] == tp.TUNING_STEP_S and doc["seeds"] == list(tp.TUNING_SEEDS)
    assert tp._prices(doc) == (tp.TV_COST, tp.LC_COST) and doc["versions"]
    assert doc["screen"], "the stored tunings are made with the screening round"
    assert doc["screen"]["levels_paper_range"] == list(tp.SCREEN_LEVELS)
    assert doc["screen"]["seeds"] == list(tp.SCREEN_SEEDS)
    assert (doc["screen"]["lc_limit"], doc["screen"]["tv_ratio_limit"]) == (tp.LC_LIMIT, tp.TV_RATIO_LIMIT)
    assert set(doc["controllers"]) <= set(tp.CONTROLLERS) and "PID" in doc["controllers"]
    for name, r in doc["controllers"].items():
        assert r["command"].startswith("sma-lab tune")
        assert r["on_edge"] == [], f"{name}: chosen point on the edge of {r['on_edge']}"
        for k, v in r["chosen"].items():
            if k not in r["points"][0]:  # a structure's fixed knob (the MPC's tail), not searched along
                continue
            tried = sorted({p[k] for p in r["points"]})
            assert tried[0] < v < tried[-1], (name, k)
        assert min(p["score_mean"] for p in r["points"]) == pytest.approx(r["score"])
        if name == "EKF-MPC":  # every structure searched and confirmed, the best over all seeds kept
            # the rigs' models are fitted at the paper's eps (identify.fit's default), their filters
            # assume a tenth of the paper's operator noise
            q_w = PAPER_Q_STD[1] * (1.0 if doc["plant"] == "paper" else pl.MPC_Q_W_SCALE_RIG)
            assert [st["structure"] for st in r["structures"]] == list(tp.mpc_structures(PAPER.eps, q_w))
            for st in r["structures"]:
                n1, n2 = len(tp.TUNING_SEEDS), len(tp.CONFIRM_SEEDS)
                mean = (st["score"] * n1 + st["confirm_score"] * n2) / (n1 + n2)
                assert st["score_all"] == pytest.approx(mean)
            # screened: the best that passed is kept, the best of all only if none did
            tv_ref = doc["controllers"]["PID"].get("screen", {}).get("input_tv_levels")
            best = r["structures"][tp.pick(r["structures"], True, tv_ref)]
            assert best["chosen"] == r["chosen"] and best["score"] == pytest.approx(r["score"])
            assert all(st["on_edge"] == [] for st in r["structures"])
    assert tp.load_stored(path.stem)["path"].endswith(f"data/tuning/{path.name}")


@pytest.mark.skipif(not (tp.TUNING_DIR / "paper.json").is_file(), reason="no stored paper tuning")
def test_compare_uses_the_stored_tuning_and_reports_seeds_intervals_and_the_oracle():
    from sma_lab.control.oracle import OracleSettings
    from sma_lab.loop import Scenario

    setup = pl.paper_setup()
    doc = pl.stored_tuning(setup)
    assert doc is not None and doc["path"].endswith("paper.json")
    sc = Scenario(levels=(80.0, 100.0, 120.0), step_s=3.0, Ts=0.1)
    res = pl.compare(setup, sc, seeds=[0, 1], oracle=OracleSettings(iters=2, all_starts=False),
                     oracle_seeds=1)
    assert "paper.json" in res["tuning_source"] and "sma-lab tune" in res["tuning_source"]
    assert res["pid_tuning"].gains.Kp == doc["controllers"]["PID"]["chosen"]["Kp"]
    ch = doc["controllers"]["EKF-MPC"]["chosen"]  # the EKF-MPC ran with the stored knobs, reported so
    assert res["mpc_settings"]["R"] == ch["R"] and res["mpc_settings"]["tail_tau"] == ch["tail_tau"]
    # a structure's steady-state weight reaches the controller (the pipeline's where it has none)
    assert res["mpc_settings"]["Q_terminal"] == ch.get("Q_terminal", pl.MPC_SETTINGS.Q_terminal)
    # and on the model the stored structure chose (its smoothing), reported beside the settings
    assert res["mpc_model_eps"] == ch.get("eps", setup.preset.eps)
    table = pl.control_table(res["metrics"])
    assert set(table) == {"EKF-MPC", "PID", "Feedforward", "Oracle"}
    keys = {"from", "to", "overshoot_pct", "settling_s", "rmse", "steady_error", "input_tv", "limit_cycle_pp"}
    for name, c in table.items():
        assert keys <= set(c["steps"][0]) and keys - {"from", "to"} <= set(c["average"])
        assert c["seeds"] == (1 if name == "Oracle" else 2)
        if name != "Oracle":
            lo, hi = c["rmse_ci95"]
            assert lo <= c["average"]["rmse"] <= hi
            assert c["average"]["rmse"] == pytest.approx(np.mean(c["rmse_seeds"]))
            assert res["oracle_gap"][name]["rmse_minus_oracle"] >= -1e-9
            # the worst seed's limit cycle per level, from the seeds' own records
            per_seed = [recs[name].metrics()["steps"] for recs in res["records_by_seed"]]
            for j, s in enumerate(c["steps"]):
                assert s["limit_cycle_pp_max"] == max(p[j]["limit_cycle_pp"] for p in per_seed)
            assert any(s["limit_cycle_pp_max"] > s["limit_cycle_pp"] for s in c["steps"])  # not the mean
    json.dumps(table, allow_nan=False)


def test_tune_stores_a_document_that_loads_and_regenerates(tmp_path):
    out = tmp_path / "paper.json"
    doc = tp.tune("paper", out=out, quick=True, controllers=("PID",), command="sma-lab tune --quick",
                  cache=tmp_path / "cache", log=lambda s: None)
    assert list((tmp_path / "cache" / "paper" / "PID").glob("*/grid.json"))  # every sweep's points kept
    back = json.loads(out.read_text(encoding="utf-8"))
    assert back["command"] == "sma-lab tune --plant paper --quick" and back["quick"] is True
    assert back["controllers"]["PID"]["command"] == "sma-lab tune --quick"
    assert back["pi_start"]["rule"] == "ZN_RULES['pi']"
    pid = back["controllers"]["PID"]
    assert pid["chosen"] == doc["controllers"]["PID"]["chosen"]
    assert pid["axes"]["Kp"][1] == pytest.approx(back["pi_start"]["Kp"])  # the grid's centre: ZN-PI
    assert pid["on_edge"] == [] or pid["extended"]


def test_tune_refuses_an_out_it_would_lose_before_any_run(tmp_path, capsys):
    from sma_lab.cli import main

    def refused(out, *words):
        before = out.read_bytes()
        rc = main(["tune", "--plant", "paper", "--quick", "--only", "PID", "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and all(w in err for w in words), err
        assert out.read_bytes() == before

    for name, text in (("results.csv", "time_s,k\n0,80\n"), ("list.json", "[1]\n"),
                       ("compare.json", '{"rig": null, "control": {}}\n')):
        (tmp_path / name).write_text(text)
        refused(tmp_path / name, str(tmp_path / name), "not a tuning", "--force")
    (tmp_path / "cache_file").write_text("x")
    rc = main(["tune", "--quick", "--only", "PID", "--out", str(tmp_path / "new.json"), "--cache",
               str(tmp_path / "cache_file")])
    assert rc == 2 and "--cache" in capsys.readouterr().err and not (tmp_path / "new.json").exists()
    other = tmp_path / "other.json"  # a tuning, of another objective: not updated, not replaced
    other.write_text(json.dumps({"rig_params": None, "quick": True, "screen": True, "controllers": {},
                                 "objective": {"tv_cost": 0.3, "lc_cost": 0.0}}))
    refused(other, "another plant, run length or objective", "--force")
    doc = tp.tune("paper", out=other, quick=True, controllers=("PID",), force=True, log=lambda s: None)
    stored = json.loads(other.read_text())["controllers"]["PID"]
    assert stored["chosen"] == doc["controllers"]["PID"]["chosen"]


def test_a_rig_file_becomes_sweep_knobs_even_when_its_bands_move_together():
    from sma_lab.plants.rig import load_rig_params

    for name in ("thick_wire", "slow_sensor"):
        params = load_rig_params(str(tp.TUNING_DIR.parent / "rigs" / f"{name}.json"))
        knobs = tp.rig_knobs(params)
        pt = sweep.expand({"kind": "closed_loop", "fixed": {**knobs, "controller": "PID", "Kp": 0.1,
                                                            "Ti": 1.0}})
        assert sweep._rig_params(pt[0].params) == params


def test_command_line_has_tune_and_compare_seeds(tmp_path, capsys):
    from sma_lab.cli import build_parser, main

    a = build_parser().parse_args(["compare", "--json", "x.json", "--seeds", "3"])
    assert a.seeds == 3 and not a.no_oracle
    t = build_parser().parse_args(["tune", "--plant", "rig", "--workers", "2", "--quick", "--only", "PID"])
    assert (t.plant, t.workers, t.quick, t.only) == ("rig", 2, True, ["PID"])
    assert main(["tune", "--plant", "paper", "--only", "LQR", "--out", str(tmp_path / "t.json")]) == 2
    assert "LQR" in capsys.readouterr().err
    assert main(["compare", "--json", str(tmp_path / "c.json"), "--seeds", "0"]) == 2


def test_compare_prints_each_rows_worst_limit_cycle(tmp_path, monkeypatch, capsys):
    from sma_lab import pipeline
    from sma_lab.cli import main

    def summary(params, **kw):
        row = {"average": {"rmse": 2.5, "limit_cycle_pp_max": 1.25}}
        return {"levels": [80.0, 90.0], "controllers": {"EKF-MPC": row, "PID": {"average": {"rmse": 3.0,
                                                                               "limit_cycle_pp_max": 0.5}}}}

    monkeypatch.setattr(pipeline, "compare_summary", summary)
    assert main(["compare", "--json", str(tmp_path / "c.json")]) == 0
    out = capsys.readouterr().out
    assert "average RMSE EKF-MPC 2.500, PID 3.000 N/m" in out
    assert "worst limit cycle (any seed and level) EKF-MPC 1.25, PID 0.50 N/m" in out


def _shipped(name):
    from sma_lab.plants.rig import load_rig_params

    return load_rig_params(str(tp.TUNING_DIR.parent / "rigs" / f"{name}.json"))


def test_a_tuning_file_is_checked_against_its_rig_and_its_form(tmp_path):
    from sma_lab.plants.rig import DEFAULT_RIG

    stored = json.loads((tp.TUNING_DIR / "thick_wire.json").read_text(encoding="utf-8"))
    good = tmp_path / "t.json"
    good.write_text(json.dumps(stored), encoding="utf-8")
    doc = tp.load_tuning_file(good, _shipped("thick_wire"))
    assert doc["path"] == str(good) and doc["controllers"] == stored["controllers"]
    other = r"t\.json: made for another rig \(.*d_wire 0\.0008 there, 0\.00075 here.*more\)"
    with pytest.raises(ValueError, match=other):
        tp.load_tuning_file(good, DEFAULT_RIG)
    with pytest.raises(ValueError, match=r"made for the plant 'thick_wire', not for paper mode"):
        tp.load_tuning_file(good)
    paper = tmp_path / "paper.json"
    paper.write_text((tp.TUNING_DIR / "paper.json").read_text(encoding="utf-8"), encoding="utf-8")
    assert tp.load_tuning_file(paper)["plant"] == "paper"
    with pytest.raises(ValueError, match="not for a rig"):
        tp.load_tuning_file(paper, DEFAULT_RIG)

    def bad(obj, match):
        f = tmp_path / "bad.json"
        f.write_text(obj if isinstance(obj, str) else json.dumps(obj), encoding="utf-8")
        with pytest.raises(ValueError, match=match):
            tp.load_tuning_file(f, _shipped("thick_wire"))

    bad("{", r"bad\.json: not valid JSON")
    bad([1, 2], "not a tuning document of `sma-lab tune`")
    bad({**stored, "pi_start": {"Ku": 0.1}}, "not a tuning document")
    bad({**stored, "controllers": {"PID": {"chosen": {"Kp": "0.05", "Ti": 4.0}}}}, "not a tuning document")
    bad({**stored, "controllers": {"PID": {"chosen": {"Kp": True, "Ti": 4.0}}}}, "not a tuning document")
    bad({**stored, "controllers": {"LQR": {"chosen": {"K": 1.0}}}}, r"unknown controller\(s\) LQR")
    bad({**stored, "controllers": {"PID": {"chosen": {"Kp": -0.05, "Ti": 4.0}}}}, "Kp > 0 and Ti > 0")


def test_compare_takes_a_tuning_file_and_says_when_there_is_none(tmp_path, monkeypatch, capsys):
    from sma_lab import pipeline
    from sma_lab.cli import main

    seen = []

    def summary(params, **kw):
        seen.append((params, kw["tuning"]))
        return {"levels": [80.0, 90.0], "controllers": {"PID": {"average": {"rmse": 3.0}}},
                "tuning": "mine.json (sma-lab tune ...)"}

    monkeypatch.setattr(pipeline, "compare_summary", summary)
    rigs = tp.TUNING_DIR.parent / "rigs"
    stored = json.loads((tp.TUNING_DIR / "thick_wire.json").read_text(encoding="utf-8"))
    mine = tmp_path / "mine.json"
    mine.write_text(json.dumps(stored), encoding="utf-8")
    assert main(["compare", "--rig", str(rigs / "thick_wire.json"), "--tuning", str(mine),
                 "--json", str(tmp_path / "a.json")]) == 0
    cap = capsys.readouterr()
    assert seen[-1][1]["path"] == str(mine) and "note:" not in cap.err
    assert "tuning: mine.json (sma-lab tune ...)" in cap.out  # which tuning ran, on the terminal too
    # a shipped rig: its stored tuning is found, no note
    assert main(["compare", "--rig", str(rigs / "slow_sensor.json"), "--json", str(tmp_path / "b.json")]) == 0
    assert seen[-1][1] == "stored" and "note:" not in capsys.readouterr().err
    # a rig of one's own: one line on what runs instead of the protocol, and how to tune it
    own = tmp_path / "own.json"
    own.write_text(json.dumps({"m_load": 0.3}), encoding="utf-8")
    assert main(["compare", "--rig", str(own), "--json", str(tmp_path / "c.json")]) == 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the default rig's tuning carried over" in err
    assert f"sma-lab tune --plant {own} --workers 2" in err
    assert f"it writes {tmp_path / 'own.tuning.json'}, which compare then uses" in err
    # a tuning of another rig is refused by name before any run, and nothing is written
    n = len(seen)
    d = tmp_path / "d.json"
    assert main(["compare", "--rig", str(own), "--tuning", str(mine), "--json", str(d)]) == 2
    assert "mine.json: made for another rig" in capsys.readouterr().err
    assert len(seen) == n and not d.exists()
    # what `sma-lab tune --plant own.json` writes beside the rig is found without --tuning ...
    made = dict(stored, rig_params=tp._params_dict(_load(own)))
    (tmp_path / "own.tuning.json").write_text(json.dumps(made), encoding="utf-8")
    assert main(["compare", "--rig", str(own), "--json", str(tmp_path / "e.json")]) == 0
    assert seen[-1][1]["path"] == str(tmp_path / "own.tuning.json") and "note:" not in capsys.readouterr().err
    # ... and refused by name once the rig file no longer matches it (an edited rig), before any run
    own.write_text(json.dumps({"m_load": 0.35}), encoding="utf-8")
    assert main(["compare", "--rig", str(own), "--json", str(tmp_path / "f.json")]) == 2
    err = capsys.readouterr().err
    assert "own.tuning.json: made for another rig (m_load 0.3 there, 0.35 here); it sits beside" in err
    assert f"`sma-lab tune --plant {own}` writes: tune the rig again, or move it away" in err
    assert len(seen) == n + 1 and not (tmp_path / "f.json").exists()


def _load(path):
    from sma_lab.plants.rig import load_rig_params

    return load_rig_params(str(path))


def test_tune_writes_where_no_stored_tuning_is_replaced_by_another_rigs_or_a_smoke_run(tmp_path):
    rigs, stored = tp.TUNING_DIR.parent / "rigs", tp.TUNING_DIR
    assert tp.default_out("paper") == stored / "paper.json"  # the regenerate path of the kit's plants
    assert tp.default_out("thick_wire", rig_file=rigs / "thick_wire.json") == stored / "thick_wire.json"
    mine = tmp_path / "thick_wire.json"  # one's own rig, even under a kit rig's name
    assert tp.default_out("thick_wire", rig_file=mine) == tmp_path / "thick_wire.tuning.json"
    assert tp.beside(mine) == tmp_path / "thick_wire.tuning.json"
    assert tp.default_out("paper", quick=True) == Path("paper.quick.tuning.json")
    assert tp.default_out("rig", quick=True) == Path("rig.quick.tuning.json")
    assert tp.default_out("slow_sensor", True, rigs / "slow_sensor.json") == \
        Path("slow_sensor.quick.tuning.json")
    assert tp.default_out("thick_wire", True, mine) == tmp_path / "thick_wire.quick.tuning.json"


def test_a_quick_tune_leaves_the_stored_tuning_as_it_was(tmp_path, monkeypatch, capsys):
    from sma_lab.cli import main

    stored = (tp.TUNING_DIR / "paper.json").read_bytes()
    monkeypatch.chdir(tmp_path)
    assert main(["tune", "--quick", "--only", "PID"]) == 0
    assert (tp.TUNING_DIR / "paper.json").read_bytes() == stored
    doc = json.loads((tmp_path / "paper.quick.tuning.json").read_text(encoding="utf-8"))
    assert doc["quick"] and list(doc["controllers"]) == ["PID"]
    assert "wrote paper.quick.tuning.json" in capsys.readouterr().out
    assert doc["objective"]["tv_cost"] == tp.TV_COST and doc["objective"]["lc_cost"] == tp.LC_COST
    # every point tried keeps the terms of its score, the limit cycle's too, so any price can be re-scored
    pid = doc["controllers"]["PID"]
    assert pid["limit_cycle_pp"] is not None and pid["limit_cycle_pp"] >= 0
    assert all(p["limit_cycle_pp_mean"] >= 0 and p["input_tv_mean"] >= 0 for p in pid["points"] if p["n"])
    # other prices of input variation and limit cycles: recorded, in the command too, and checked
    # where they enter
    assert main(["tune", "--quick", "--only", "PID", "--tv-cost", "nan", "--out", "bad.json"]) == 2
    assert capsys.readouterr().err.strip() == "sma-lab tune: error: --tv-cost must be finite, got nan"
    assert main(["tune", "--quick", "--only", "PID", "--tv-cost", "-0.1", "--out", "bad.json"]) == 2
    assert capsys.readouterr().err.strip() == "sma-lab tune: error: --tv-cost must be >= 0, got -0.1"
    assert main(["tune", "--quick", "--only", "PID", "--lc-cost", "-1", "--out", "bad.json"]) == 2
    assert capsys.readouterr().err.strip() == "sma-lab tune: error: --lc-cost must be >= 0, got -1.0"
    assert not (tmp_path / "bad.json").exists()
    # a tuning of another objective in the file is not lost: refused before any run, then --force
    before = (tmp_path / "paper.quick.tuning.json").read_bytes()
    assert main(["tune", "--quick", "--only", "Feedforward", "--lc-cost", "1"]) == 2
    assert "another plant, run length or objective" in capsys.readouterr().err
    assert (tmp_path / "paper.quick.tuning.json").read_bytes() == before
    assert main(["tune", "--quick", "--only", "Feedforward", "--lc-cost", "1", "--force"]) == 0
    doc = json.loads((tmp_path / "paper.quick.tuning.json").read_text(encoding="utf-8"))
    assert doc["objective"]["lc_cost"] == 1.0 and doc["command"].endswith("--quick --lc-cost 1")
    assert list(doc["controllers"]) == ["Feedforward"]  # the PID of another objective is not kept
    args = ["tune", "--quick", "--only", "PID", "--tv-cost", "0.3", "--lc-cost", "1", "--force"]
    assert main(args + ["--no-screen"]) == 0
    doc = json.loads((tmp_path / "paper.quick.tuning.json").read_text(encoding="utf-8"))
    assert doc["objective"]["tv_cost"] == 0.3
    assert doc["command"].endswith("--quick --tv-cost 0.3 --lc-cost 1 --no-screen")
    assert list(doc["controllers"]) == ["PID"]
    assert doc["screen"] is None and "screen" not in doc["controllers"]["PID"]
    # the screening round (the default): the chosen point run on the screening staircase, recorded
    # with the staircase
    capsys.readouterr()
    assert main(args) == 0
    assert "screening round's worst limit cycle" in capsys.readouterr().out
    doc = json.loads((tmp_path / "paper.quick.tuning.json").read_text(encoding="utf-8"))
    assert doc["command"].endswith("--lc-cost 1")
    hr = doc["screen"]
    assert hr["levels_paper_range"] == list(tp.SCREEN_LEVELS) and hr["seeds"] == list(tp.SCREEN_SEEDS[:1])
    assert hr["lc_limit"] == tp.LC_LIMIT and hr["step_s"] == 10.0
    h = doc["controllers"]["PID"]["screen"]
    assert h["n"] == 1 and h["lc_worst"] >= 0 and h["rmse_mean"] > 0 and h["tv_reference"] is None
    assert len(h["input_tv_levels"]) == len(tp.SCREEN_LEVELS) - 1 and h["passed"] == (h["lc_worst"] <= 1.0)
    # a document of the other kind of round is not merged into (nor replaced without --force)
    other_round = ["tune", "--quick", "--only", "Feedforward", "--tv-cost", "0.3", "--lc-cost", "1",
                   "--no-screen"]
    assert main(other_round) == 2
    assert main(other_round + ["--force"]) == 0
    doc = json.loads((tmp_path / "paper.quick.tuning.json").read_text(encoding="utf-8"))
    assert list(doc["controllers"]) == ["Feedforward"]


def test_a_stored_quick_document_is_not_taken_for_a_tuning(monkeypatch, tmp_path):
    import importlib.resources

    from sma_lab.plants.rig import DEFAULT_RIG

    setup, rig = pl.paper_setup(), pl.rig_setup()
    doc = json.loads((tp.TUNING_DIR / "paper.json").read_text(encoding="utf-8"))
    assert tp.stored_for(setup)["controllers"] == doc["controllers"]
    assert pl._with_default_rig(None, rig)[0]["carried_over_from"] == "sma_lab/data/tuning/rig.json"
    # a package whose stored documents are quick ones: none of them is taken, by any caller
    (tmp_path / "data" / "tuning").mkdir(parents=True)
    for name in ("paper", "rig"):
        full = json.loads((tp.TUNING_DIR / f"{name}.json").read_text(encoding="utf-8"))
        (tmp_path / "data" / "tuning" / f"{name}.json").write_text(json.dumps({**full, "quick": True}),
                                                                  encoding="utf-8")
    monkeypatch.setattr(importlib.resources, "files", lambda package: tmp_path)
    assert tp.load_stored("paper") is None and tp.load_stored("rig") is None
    assert tp.stored_for(setup) is None and tp.stored_for_rig(DEFAULT_RIG) is None
    assert pl._with_default_rig(None, rig) == (None, "")


def test_compare_summary_runs_the_controllers_of_a_tuning_document(tmp_path):
    stored = json.loads((tp.TUNING_DIR / "thick_wire.json").read_text(encoding="utf-8"))
    stored["controllers"]["PID"]["chosen"]["Kp"] *= 0.5  # not the stored point: this one must run
    f = tmp_path / "half.json"
    f.write_text(json.dumps(stored), encoding="utf-8")
    params = _shipped("thick_wire")
    out = pl.compare_summary(params, quick=True, oracle=False, tuning=tp.load_tuning_file(f, params))
    assert out["pid"]["Kp"] == stored["controllers"]["PID"]["chosen"]["Kp"]
    assert str(f) in out["tuning"] and "carried over" not in out["tuning"]
    assert out["mpc_settings"]["R"] == stored["controllers"]["EKF-MPC"]["chosen"]["R"]
    # a `tune --only PID` document: the controllers it leaves out come from the default rig's tuning
    # (a short staircase: what is checked is which controllers run)
    from sma_lab.loop import Scenario

    stored["controllers"] = {"PID": stored["controllers"]["PID"]}
    f.write_text(json.dumps(stored), encoding="utf-8")
    setup = pl.rig_setup(params)
    res = pl.compare(setup, Scenario(levels=setup.levels[:2], step_s=2.0, Ts=setup.preset.thermal.Ts),
                     tuning=tp.load_tuning_file(f, params))
    assert res["pid_tuning"].gains.Kp == stored["controllers"]["PID"]["chosen"]["Kp"]
    carried = "; Feedforward, EKF-MPC carried over from sma_lab/data/tuning/rig.json"
    assert res["tuning_source"].endswith(carried)
    rig = tp.load_stored("rig")["controllers"]["EKF-MPC"]["chosen"]
    assert all(res["mpc_settings"][k] == v for k, v in rig.items())


def test_a_rig_without_a_tuning_gets_the_default_rigs_carried_over(monkeypatch):
    # the thick wire as if it had no stored tuning (its identification is in the cache already)
    params = _shipped("thick_wire")
    assert tp.stored_for_rig(params) is not None
    monkeypatch.setattr(tp, "stored_for_rig", lambda p: None)
    base = tp.load_stored("rig")
    out = pl.compare_summary(params, quick=True, oracle=False)
    assert "rig.json, carried over to this plant" in out["tuning"]
    mpc = base["controllers"]["EKF-MPC"]["chosen"]
    assert all(out["mpc_settings"][k] == v for k, v in mpc.items())  # the normalised knobs as they are
    # the PI: the default rig's multiples of its ZN-PI start, on this rig's own relay experiment
    start = tp.pi_start(pl.rig_setup(params))
    kp, ti = (base["controllers"]["PID"]["chosen"][k] / base["pi_start"][k] for k in ("Kp", "Ti"))
    assert out["pid"]["Kp"] == pytest.approx(kp * start["Kp"], rel=1e-12)
    assert out["pid"]["Ti_s"] == pytest.approx(ti * start["Ti"], rel=1e-12)
    assert start["Kp"] != pytest.approx(base["pi_start"]["Kp"], rel=1e-3)  # another rig, another start


def test_the_mpc_structures_add_the_model_smoothed_to_its_filters_noise_only_where_that_differs():
    """Paper mode's filter shakes the operators by 0.01 a sample: each structure again with the
    SGPI smoothed to match (eps 2 q / sqrt(pi), 11x the model's); a rig's filter assumes a tenth,
    whose matched eps is the model's own within 13 %: the structures stay as they are."""
    paper_st = tp.structures_for(pl.paper_setup())
    n = len(tp.MPC_STRUCTURES)
    assert paper_st[:n] == tp.MPC_STRUCTURES and len(paper_st) == 2 * n
    for plain, smoothed in zip(paper_st[:n], paper_st[n:], strict=True):
        assert smoothed == {**plain, "eps": pytest.approx(2 * 0.01 / math.sqrt(math.pi))}
    assert matched_eps(0.01) / PAPER.eps > tp.MATCHED_EPS_MIN_RATIO
    assert tp.mpc_structures(1e-3, 0.01 * pl.MPC_Q_W_SCALE_RIG) == tp.MPC_STRUCTURES
    assert tp.mpc_structures(1e-3, 0.0) == tp.MPC_STRUCTURES
    # the bound is on the ratio: a model already as smooth as its filter's noise is left as it is
    assert tp.mpc_structures(0.0113, 0.01) == tp.MPC_STRUCTURES
