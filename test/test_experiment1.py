"""Experiment 1 in simulation (each shoe's expert trajectory on every shoe), its placements and
config, and the ``ptpnet judge`` / ``ptpnet experiments`` verbs."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from ptpnet_core import se3
from ptpnet_core.cli import main
from ptpnet_core.cli.judge import parse_pose, read_trajectory
from ptpnet_core.errors import ConfigError
from ptpnet_core.experiment1 import (
    Experiment1Config,
    load_experiment1_config,
    nominal_pose,
    placements,
    run_experiment1,
)
from ptpnet_core.expert import load_expert_config, plan_expert, shoe_sdf
from ptpnet_core.hook import load_hook
from ptpnet_core.judge import judge_pick, load_judge_config
from ptpnet_core.shoe import ShoeGoal
from ptpnet_core.shoegen import make_shoe


@pytest.fixture(autouse=True)
def private_sdf_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PTPNET_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def held_goal(shoe, hook, config) -> np.ndarray:
    """A goal position where a straight lift with the finger along +x picks ``shoe``: the
    centre of the largest patch of picking positions on a 1 cm grid ahead of and below the
    annotated goal (which the finger holds only by its tip)."""
    sdf = shoe_sdf(shoe, config.sdf_voxel_m)
    g = shoe.goal.position
    offsets = [(dx, dz) for dx in np.arange(0.0, 0.061, 0.01) for dz in np.arange(0.0, -0.041,
                                                                               -0.01)]
    ok = []
    for dx, dz in offsets:
        p = g + np.array([dx, 0.0, dz])
        path = np.stack([se3.make_transform(np.eye(3), p),
                         se3.make_transform(np.eye(3), p + np.array([0.0, 0.0, 0.2]))])
        if judge_pick(shoe, np.eye(4), path, hook, config, sdf=sdf).success:
            ok.append((dx, dz))
    assert ok, f"no picking goal near the annotation of {shoe.name}"
    ok = np.array(ok)
    support = [(np.abs(ok - o) <= 0.0101).all(axis=1).sum() for o in ok]
    dx, dz = ok[int(np.argmax(support))]
    return g + np.array([dx, 0.0, dz])


def matrix_of(result) -> np.ndarray:
    return np.array([[result.matrix[t][s] for s in result.shoes] for t in result.shoes])


def assert_discriminative(rates: np.ndarray) -> None:
    """The paper's pattern: each trajectory picks its own shoe, and mostly not the others."""
    off = rates[~np.eye(len(rates), dtype=bool)]
    assert (np.diag(rates) >= 0.9).all(), rates
    assert (off <= 0.5).sum() >= len(off) / 2, rates


@pytest.mark.slow
def test_each_trajectory_picks_its_own_shoe_and_mostly_not_the_others():
    # The shoes' goals moved to where the hook holds them (see held_goal); the high heel is
    # left out because its forefoot, 6-7 cm below the heel seat, needs a pitched finger that
    # the expert's goal pose (finger along the annotated direction) does not give.
    hook, judge_config = load_hook(), load_judge_config()
    names = ("oxford_000", "pump_000", "sneaker_000")
    shoes, trajectories = {}, {}
    for name in names:
        family = name.rsplit("_", 1)[0]
        shoe = make_shoe(family, 0)
        goal = ShoeGoal(held_goal(shoe, hook, judge_config), shoe.goal.finger_direction)
        shoes[name] = dataclasses.replace(shoe, goal=goal)
        plan = plan_expert(shoes[name], load_expert_config(), 0)
        assert plan.success, plan.reason
        trajectories[name] = plan.waypoints_S
    config = dataclasses.replace(load_experiment1_config(), shoes=names)
    result = run_experiment1(config, judge_config, hook, trials=3, seed=0,
                             trajectories=trajectories, shoes=shoes)
    assert_discriminative(matrix_of(result))
    for traj in names:
        for name in names:
            assert sum(result.counts[traj][name].values()) == 3
            assert result.counts[traj][name].get("picked", 0) == round(
                3 * result.matrix[traj][name])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "the catalogue's goals do not all let the hook hold its shoe: at the time of writing "
    "high_heel_000's own plan slips off (8 mm of finger under the vamp, 15 mm needed) and "
    "sneaker_000's holds about 15 mm, so placement errors drop it; see docs/judge.md"))
def test_paper_experiment1_on_the_catalogue_shoes():
    result = run_experiment1(load_experiment1_config(), load_judge_config(), load_hook(),
                             trials=3, seed=0)
    assert_discriminative(matrix_of(result))


def test_placements_stay_within_the_configured_error():
    config = load_experiment1_config()
    T = placements(config, 200, np.random.default_rng(0))
    T0 = nominal_pose(config)
    d = T[:, :2, 3] - T0[:2, 3]
    assert np.abs(d).max() <= config.position_error_m
    assert np.abs(d).max() > 0.8 * config.position_error_m
    yaw = np.degrees([math.atan2(*(R @ T0[:3, :3].T)[[1, 0], 0]) for R in T[:, :3, :3]])
    assert np.abs(yaw).max() <= config.yaw_error_deg + 1e-9
    assert np.abs(yaw).max() > 0.8 * config.yaw_error_deg
    np.testing.assert_allclose(T[:, 2, 3], 0.0)
    assert se3.is_rotation(T[:, :3, :3]).all()
    # Same seed, same placements: every cell of the matrix sees the same ones.
    np.testing.assert_array_equal(T, placements(config, 200, np.random.default_rng(0)))


def test_experiment1_config_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"experiment1\.trials must be >= 1, got 0"):
        Experiment1Config(trials=0)
    with pytest.raises(ConfigError, match="lists a shoe twice"):
        Experiment1Config(shoes=("pump_000", "pump_000"))
    with pytest.raises(ConfigError, match=r"unknown experiment1 config keys \['trails'\]"):
        Experiment1Config.from_dict({"trails": 3})
    with pytest.raises(ConfigError, match=r"position_error_m must lie in \[0, 0.05\] m"):
        Experiment1Config(position_error_m=0.2)


# -- CLI -------------------------------------------------------------------------------------


def test_judge_verb_prints_the_verdict(tmp_path, capsys):
    shoe = make_shoe("oxford", 0)
    plan = plan_expert(shoe, load_expert_config(), 0)
    assert plan.success, plan.reason
    T_W_S = parse_pose("0.4,-0.1,30")
    waypoints = T_W_S @ plan.waypoints_S
    path = tmp_path / "traj.json"
    path.write_text(json.dumps({"frame": "W", "waypoints": np.round(
        se3.matrices_to_waypoints(waypoints), 5).tolist()}))
    assert main(["judge", "--trajectory", str(path), "--shoe", "oxford_000", "--pose",
                 "0.4,-0.1,30", "--json"]) == 0
    verdict = json.loads(capsys.readouterr().out)
    assert verdict["outcome"] == "picked" and verdict["success"] is True
    # The same motion in S, with the shoe where it was: the same verdict, as a table.
    path.write_text(json.dumps({"waypoints": se3.matrices_to_waypoints(
        se3.invert(T_W_S) @ waypoints).tolist()}))
    assert main(["judge", "--trajectory", str(path), "--shoe", "oxford_000", "--pose",
                 "0.4,-0.1,30"]) == 0
    assert capsys.readouterr().out.startswith("picked: caught")


def test_judge_verb_reports_bad_files_and_poses(tmp_path, capsys):
    path = tmp_path / "traj.json"
    path.write_text(json.dumps({"waypoints": [[0.0] * 11]}))
    with pytest.raises(ConfigError, match=r"'waypoints' must be N lists of 12 numbers, got "
                                          r"shape \(1, 11\)"):
        read_trajectory(path)
    with pytest.raises(ConfigError, match="--pose must be x,y,yaw_deg"):
        parse_pose("1,2")
    path.write_text(json.dumps({"waypoints": [[float("nan")] + [0.0] * 11] * 2}))
    assert main(["judge", "--trajectory", str(path), "--shoe", "oxford_000", "--json"]) == 0
    verdict = json.loads(capsys.readouterr().out)
    assert verdict["outcome"] == "bad_input" and "NaN" in verdict["message"]
    assert main(["experiments", "1", "--trials", "0"]) == 2
    assert "--trials must be >= 1, got 0" in capsys.readouterr().err
