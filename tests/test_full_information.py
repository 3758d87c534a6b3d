"""The full-information limit (sma_lab.control.full_information): every sample's input optimised
with the paper plant's state and noise to come known."""

from __future__ import annotations

import numpy as np
import pytest

from sma_lab import pipeline as pl
from sma_lab.control.full_information import FullInfoSettings, _Replay, full_information_run
from sma_lab.control.pid import PIDGains, StiffnessPID
from sma_lab.loop import Scenario, run
from sma_lab.params import PAPER
from sma_lab.plants.paper import PaperPlant
from sma_lab.plants.rig import DEFAULT_RIG, Rig

SCN = Scenario(levels=(80.62, 100.0, 92.0), step_s=15.0)  # a heating step and a cooling one, 15 s held


def _records(seed: int) -> tuple:
    setup = pl.paper_setup()
    factory = pl.reseeded(setup, seed)
    pid = StiffnessPID(PIDGains(0.044, 1.5), setup.preset.thermal.Ts, setup.limits)
    recs = {"PI": run(pid, factory(), SCN)}
    held = np.full(recs["PI"].u.size, float(np.mean(recs["PI"].u)))
    recs["held"] = run(_Replay(held), factory(), SCN)  # the PI's mean input, held throughout
    return factory, recs


def test_its_replay_is_the_nlps_and_it_holds_the_noisy_levels_far_stiller_than_feedback():
    factory, recs = _records(seed=4)
    res = full_information_run(factory, recs)  # raises if the replay is not what the NLP predicted
    rec, m = res["record"], res["metrics"]
    assert [lv["status"] for lv in res["levels"]].count("start kept") == 0
    for lv in res["levels"]:
        assert lv["sse"] <= lv["sse_start"]
    # the first level starts where every run starts: the optimum can be no worse than either run there
    n = SCN.samples_per_level
    def sse(y):
        return np.sum((y[1:n + 1] - SCN.levels[0]) ** 2)

    for r in recs.values():
        assert sse(rec.y_true) <= sse(r.y_true)
    assert np.all((rec.u >= 0.0) & (rec.u <= 1.0))
    # the operators' random walk moves a level the PI holds by more than 1 N/m; knowing it in
    # advance, the input cancels it to a few tenths
    pi = recs["PI"].metrics()
    for mine, theirs in zip(m["steps"], pi["steps"], strict=True):
        assert mine["limit_cycle_pp"] < 0.5 < 1.0 < theirs["limit_cycle_pp"]
        assert mine["steady_error"] < theirs["steady_error"]


def test_it_refuses_a_plant_that_is_not_the_model_and_bad_settings():
    rig = Rig(DEFAULT_RIG, seed=0)
    _, recs = _records(seed=0)
    with pytest.raises(ValueError, match="PaperPlant"):
        full_information_run(lambda: rig, recs)
    with pytest.raises(ValueError, match="at least one"):
        full_information_run(lambda: PaperPlant(PAPER), {})
    with pytest.raises(ValueError, match="tol"):
        FullInfoSettings(tol=0.0)
    with pytest.raises(ValueError, match="homotopy_eps"):
        FullInfoSettings(homotopy_eps=-1.0)


def test_a_ctrl_c_while_ipopt_iterates_stops_the_solve():
    """IPOPT on a 40 s level runs for seconds; CasADi would turn a Ctrl-C there into a failed solve
    (sma_lab._signals): it must come out as a KeyboardInterrupt instead."""
    import os
    import signal
    import threading
    import time

    from sma_lab.control.full_information import solve_level
    from sma_lab.plants.batch import PaperBatch

    plant = PaperPlant(PAPER, seed=2)
    plant.reset()
    batch = PaperBatch(plant, 401)

    def interrupt():
        time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        solve_level(batch, 120.0, np.zeros(400),
                    FullInfoSettings(tol=1e-14, max_iter=100000, homotopy_eps=None))
    assert time.perf_counter() - t0 < 30
