"""The goal-follow probe (``ptpnet_core.probe``): it must read 1 for a policy that finds the
opening and 0 for one that ignores it."""

from __future__ import annotations

import numpy as np
import pytest

from ptpnet_core import evaluate, probe
from ptpnet_core.errors import ConfigError
from ptpnet_core.shoegen import make_shoe, move_opening_and_insole, params_of


def test_the_moved_shoes_move_their_goal_as_asked():
    from ptpnet_core.shoegen import shoe_from_params

    base = make_shoe("sneaker", 100)
    params = params_of(base)
    forward = shoe_from_params(
        "sneaker", move_opening_and_insole(params, shift_frac=0.02 / params.length_m), "f")
    raised = shoe_from_params("sneaker", move_opening_and_insole(params, insole_raise_m=0.015),
                              "r")
    # The opening's centre (the goal) moves with the opening, the insole lifts it.
    assert forward.goal.position[0] - base.goal.position[0] == pytest.approx(0.02, abs=0.004)
    assert raised.goal.position[2] - base.goal.position[2] == pytest.approx(0.015, abs=0.002)
    assert abs(raised.goal.position[0] - base.goal.position[0]) < 0.004


class _Policy:
    """Predicts the 9 waypoints at the goal of the shoe last rendered (an oracle that finds the
    opening), or at a fixed point of the shoe frame (a policy that ignores it)."""

    def __init__(self, oracle: bool):
        self.oracle = oracle
        self.shoe = None
        self.T_camera_shoe = None

    def predict(self, gray, depth_m, mask, K):
        goal = self.shoe.goal.position if self.oracle else np.array([0.0, 0.0, 0.06])
        T_S_E = np.tile(np.eye(4), (9, 1, 1))
        T_S_E[:, :3, 3] = goal
        return self.T_camera_shoe @ T_S_E


@pytest.mark.parametrize(("oracle", "follow"), [(True, 1.0), (False, 0.0)])
def test_follow_is_one_for_a_policy_that_finds_the_opening(monkeypatch, oracle, follow):
    policy = _Policy(oracle)
    render = evaluate.trial_frame

    def recording_frame(shoe, rng, config, setup):
        T_W_shoe, frame = render(shoe, rng, config, setup)
        policy.shoe, policy.T_camera_shoe = shoe, frame.T_camera_shoe
        return T_W_shoe, frame

    monkeypatch.setattr(evaluate, "trial_frame", recording_frame)
    figures = probe.goal_follow(policy, ["pump_100"], n=1)
    assert figures["opening_follow"] == pytest.approx(follow, abs=1e-6)
    assert figures["insole_follow"] == pytest.approx(follow, abs=1e-6)
    row = figures["per_shoe"]["pump_100"]
    assert row["opening"]["true_shift_mm"] > 15 and row["insole"]["true_shift_mm"] > 10


def test_only_plain_generated_shoes_are_probed():
    with pytest.raises(ConfigError, match="pump_v001"):
        probe.goal_follow(_Policy(True), ["pump_v001"], n=1)
    with pytest.raises(ConfigError, match="n must be"):
        probe.goal_follow(_Policy(True), ["pump_100"], n=0)
