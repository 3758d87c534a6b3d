"""The preview MPC (sma_lab.control.preview): paper mode's receding-horizon NLP on the true state,
causal with no preview, and what seeing the noise a few samples ahead adds."""

from __future__ import annotations

import numpy as np
import pytest

from sma_lab import pipeline as pl
from sma_lab.control.preview import PreviewMPC, PreviewSettings
from sma_lab.loop import Scenario
from sma_lab.plants.paper import PaperPlant
from sma_lab.plants.rig import DEFAULT_RIG, Rig


def _first_input(seed: int, preview: int) -> float:
    plant = PaperPlant(seed=seed)
    plant.reset()
    ctrl = PreviewMPC(plant, pl.paper_setup().limits.y_span, PreviewSettings(horizon=10, preview=preview))
    return ctrl.step(None, 100.0)[0]


def test_without_preview_it_is_causal_and_with_it_it_reads_the_noise_to_come():
    # two plants in the same state (the initial one) whose noise differs: only the noise ahead can
    # tell them apart, and the controller ignores the readings
    assert _first_input(1, 0) == _first_input(2, 0)
    assert _first_input(1, 3) != _first_input(2, 3)


def test_reading_the_noise_ahead_does_not_change_the_plant():
    plant, twin = PaperPlant(seed=3), PaperPlant(seed=3)
    plant.reset(), twin.reset()
    ctrl = PreviewMPC(plant, pl.paper_setup().limits.y_span, PreviewSettings(horizon=10, preview=5))
    u, info = ctrl.step(None, 100.0)
    assert info["success"]
    assert 0.0 <= u <= plant.limits.u_max
    assert plant.step(u).y_meas == twin.step(u).y_meas
    assert np.array_equal(plant.true_state().x, twin.true_state().x)


def test_the_causal_nlp_holds_closer_than_the_pi_and_three_samples_of_foresight_closer_still():
    from sma_lab.studies.control import causal_frontier

    # limit cycles measured on 80 -> 100 N/m, 15 s, seeds 101 / 102 / 4: PI 2.6 / 3.8 / 3.8, causal
    # 0.89 / 0.95 / 0.87, preview 3 0.15 / 0.18 / 0.22 N/m; the causal NLP's input moves 5-6x the PI's
    out = causal_frontier(points=((0, 1e-4), (3, 1e-4)), seeds=[101], scenario=Scenario((80.0, 100.0), 15.0))
    causal, seen = out["points"]
    assert causal["failed_solves"] == 0 and seen["failed_solves"] == 0
    assert causal["limit_cycle_pp"] < 0.5 * out["PID"]["limit_cycle_pp"]
    assert seen["limit_cycle_pp"] < 0.5 * causal["limit_cycle_pp"]
    assert seen["steady_error"] < causal["steady_error"]
    # the causal NLP buys its stillness with movement: several times the PI's
    assert causal["tv_over_pi"] == pytest.approx(causal["input_tv"] / out["PID"]["input_tv"])
    assert causal["tv_over_pi"] > 2.0


def test_it_refuses_a_rig_and_bad_settings():
    with pytest.raises(ValueError, match="needs a PaperPlant"):
        PreviewMPC(Rig(DEFAULT_RIG), 70.0)
    with pytest.raises(ValueError, match="preview must be <= horizon"):
        PreviewSettings(horizon=5, preview=6)
    with pytest.raises(ValueError, match=r"PreviewSettings\.horizon must be an integer >= 2"):
        PreviewSettings(horizon=1)
    with pytest.raises(ValueError, match=r"PreviewSettings\.R must be > 0"):
        PreviewSettings(R=0.0)
    with pytest.raises(ValueError, match="y_span"):
        PreviewMPC(PaperPlant(), -1.0)
    from sma_lab.studies.control import causal_frontier

    with pytest.raises(ValueError, match="at least one seed"):
        causal_frontier(seeds=[])
    with pytest.raises(ValueError, match=r"PreviewSettings\.preview must be an integer >= 0"):
        causal_frontier(points=((-1, 1e-4),), seeds=[101])
