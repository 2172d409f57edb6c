"""Experiment 1 in simulation (each shoe's expert trajectory on every shoe), its placements and
config, and the ``ptpnet judge`` / ``ptpnet experiments`` verbs."""

from __future__ import annotations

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
from ptpnet_core.expert import load_expert_config, plan_expert
from ptpnet_core.hook import load_hook
from ptpnet_core.judge import load_judge_config
from ptpnet_core.shoegen import make_shoe


@pytest.fixture(autouse=True)
def private_sdf_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PTPNET_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def matrix_of(result) -> np.ndarray:
    return np.array([[result.matrix[t][s] for s in result.shoes] for t in result.shoes])


def assert_discriminative(rates: np.ndarray) -> None:
    """The paper's pattern: each trajectory picks its own shoe, and mostly not the others."""
    off = rates[~np.eye(len(rates), dtype=bool)]
    assert (np.diag(rates) >= 0.9).all(), rates
    assert (off <= 0.5).sum() >= len(off) / 2, rates


@pytest.mark.slow
def test_paper_experiment1_on_the_catalogue_shoes():
    # The paper's pattern with the expert's own goals: each trajectory picks its own shoe
    # despite the placement errors, and mostly fails on the others.
    result = run_experiment1(load_experiment1_config(), load_judge_config(), load_hook(),
                             trials=3, seed=0)
    assert all(status.startswith("success") for status in result.plan_status.values()), \
        result.plan_status
    rates = matrix_of(result)
    assert_discriminative(rates)
    # Not every trajectory picks every shoe: the shoes and the judge tell them apart.
    assert (rates < 1).any()
    for traj in result.shoes:
        for name in result.shoes:
            assert sum(result.counts[traj][name].values()) == 3
            assert result.counts[traj][name].get("picked", 0) == round(
                3 * result.matrix[traj][name])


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
