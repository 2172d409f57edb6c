"""The consistent expert: distance, consensus, the choice among plans, and a relabelled dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ptpnet_core import se3
from ptpnet_core.consistent import (
    ConsistencyConfig,
    mean_trajectory,
    plan_candidates,
    relabel_dataset,
    select_consistent,
    trajectory_distance,
)
from ptpnet_core.dataset import DatasetConfig, load_manifest, make_dataset
from ptpnet_core.errors import ConfigError
from ptpnet_core.paths import config_dir


def _path(points, yaw=0.0) -> np.ndarray:
    """(N, 4, 4) poses at ``points`` (N, 3), all turned by ``yaw`` about z."""
    W = np.tile(np.eye(4), (len(points), 1, 1))
    W[:, :3, :3] = se3.rot_z(yaw)
    W[:, :3, 3] = points
    return W


# Two routes from one start to one goal: over the back (x stays behind) or forward and back.
START, GOAL = np.array([-0.25, 0.0, 0.25]), np.array([-0.07, 0.0, 0.07])
S = np.linspace(0.0, 1.0, 9)[:, None]
BEHIND = START + S * (GOAL - START) + np.array([0.0, 0.0, 0.05]) * np.sin(np.pi * S)
FORWARD = START + S * (GOAL - START) + np.array([0.12, 0.0, 0.02]) * np.sin(np.pi * S)


def test_distance_is_mean_of_translation_and_weighted_angle_after_the_start():
    a = _path(BEHIND)
    b = a.copy()
    b[1:, :3, 3] += [0.0, 0.03, 0.0]           # 3 cm sideways, every waypoint but the start
    assert trajectory_distance(a, b, 0.0) == pytest.approx(0.03)
    c = a.copy()
    c[0, :3, 3] += 1.0                          # the start does not count
    assert trajectory_distance(a, c, 0.1) == pytest.approx(0.0)
    d = _path(BEHIND, yaw=0.2)
    assert trajectory_distance(a, d, 0.1) == pytest.approx(0.1 * 0.2)
    assert trajectory_distance(a, d, 0.0) == pytest.approx(0.0)
    # Broadcasts over candidate sets.
    assert trajectory_distance(np.stack([a, b, d]), a, 0.1).shape == (3,)


def test_mean_trajectory_averages_positions_and_keeps_rotations_proper():
    a, b = _path(BEHIND, yaw=0.3), _path(FORWARD, yaw=-0.3)
    m = mean_trajectory(np.stack([a, b]))
    np.testing.assert_allclose(m[:, :3, 3], (BEHIND + FORWARD) / 2)
    assert se3.is_rotation(m[:, :3, :3]).all()
    np.testing.assert_allclose(m[:, :3, :3], np.broadcast_to(np.eye(3), (9, 3, 3)), atol=1e-12)
    with pytest.raises(ConfigError, match="mean_trajectory"):
        mean_trajectory(np.zeros((0, 9, 4, 4)))


def test_the_majority_route_is_chosen_where_a_shoe_has_both():
    rng = np.random.default_rng(0)

    def noisy(points):
        return _path(points + rng.normal(0.0, 0.004, points.shape))

    candidates = {
        # three shoes whose only plan goes behind, one whose only plan goes forward,
        "a": np.stack([noisy(BEHIND)]), "b": np.stack([noisy(BEHIND)]),
        "c": np.stack([noisy(BEHIND)]), "d": np.stack([noisy(FORWARD)]),
        # and two with both routes, the forward one first (the dataset's own plan).
        "e": np.stack([noisy(FORWARD), noisy(BEHIND)]),
        "f": np.stack([noisy(FORWARD), noisy(FORWARD), noisy(BEHIND)]),
        # a test shoe of a family no training shoe has: compared with the reference mean.
        "x": np.stack([noisy(FORWARD), noisy(BEHIND)]),
    }
    family = {n: "boot" for n in "abcdef"} | {"x": "oxford"}
    sel = select_consistent(candidates, family, set("abcdef"), ConsistencyConfig())
    assert sel.choice == {"a": 0, "b": 0, "c": 0, "d": 0, "e": 1, "f": 2, "x": 1}
    assert set(sel.consensus) == {"boot"}
    # The consensus is the mean of the choices, which are 5 behind and 1 forward.
    expected = (5 * BEHIND + FORWARD) / 6
    np.testing.assert_allclose(sel.consensus["boot"][:, :3, 3], expected, atol=0.005)
    assert sel.distance_m["e"] < 0.03 < sel.distance_m["d"]
    assert 1 <= sel.rounds <= ConsistencyConfig().iterations


def test_selection_errors_are_named():
    one = np.stack([_path(BEHIND)])
    with pytest.raises(ConfigError, match="no family"):
        select_consistent({"a": one}, {}, {"a"}, ConsistencyConfig())
    with pytest.raises(ConfigError, match="no reference shoe"):
        select_consistent({"a": one}, {"a": "boot"}, {"b"}, ConsistencyConfig())
    with pytest.raises(ConfigError, match="different numbers of waypoints"):
        select_consistent({"a": one, "b": one[:, :5]}, {"a": "boot", "b": "boot"}, {"a"},
                          ConsistencyConfig())
    with pytest.raises(ConfigError, match=r"candidates must be \(K >= 1"):
        select_consistent({"a": np.zeros((0, 9, 4, 4))}, {"a": "boot"}, {"a"},
                          ConsistencyConfig())
    with pytest.raises(ConfigError, match=r"consistency\.candidates"):
        ConsistencyConfig(candidates=0)
    with pytest.raises(ConfigError, match=r"consistency\.rotation_weight_m"):
        ConsistencyConfig.from_dict({"rotation_weight_m": float("nan")})


# ---------------------------------------------------------------------------------------------
# A tiny dataset relabelled


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("consistent")
    config = DatasetConfig.from_dict({
        "seed": 5, "width": 160, "height": 120,
        "rig": {"file": "rig.yaml", "elevations_deg": [35.0], "azimuths_deg": [0.0],
                "stops": 2, "step_deg": 120.0},
        "planner": {"file": "planner.yaml", "time_limit_s": 60.0},
        "scenes_per_shoe": 1,
        "splits": {"train_families": ["pump"], "held_out_family": "sneaker", "n_train": 2,
                   "n_held_out_instances": 0, "n_held_out_family": 0, "include_scans": False},
        "roll": {"enabled": True, "views_per_shoe": 1},
    }, base_dir=config_dir())
    src = root / "src"
    make_dataset(config, src, workers=1, progress=False)
    before = (src / "manifest.json").read_text()
    out = root / "out"
    summary = relabel_dataset(src, out, ConsistencyConfig(candidates=3), progress=False)
    return src, out, before, summary


def test_relabelled_dataset_reads_back_with_one_of_each_shoes_plans(tiny):
    src, out, before, summary = tiny
    source, relabelled = load_manifest(src), load_manifest(out)
    assert (src / "manifest.json").read_text() == before          # the source is untouched
    assert set(relabelled.shoes) == set(source.shoes) and source.shoes
    assert summary["shoes"] == len(source.shoes)
    assert summary["changed"] == sum(r["consistency"]["chosen"] != 0
                                     for r in relabelled.shoes.values())
    planner = DatasetConfig.from_dict(source.config).planner
    for name, record in relabelled.shoes.items():
        own = source.shoes[name]
        info = record["consistency"]
        assert info["candidates"] >= 1 and 0 <= info["chosen"] < info["candidates"]
        W = se3.waypoints_to_matrices(np.array(record["trajectory_S"]), project=False)
        if info["chosen"] == 0:
            assert info["seed"] == own["plan_seed"]
            np.testing.assert_allclose(record["trajectory_S"], own["trajectory_S"])
        else:
            # The chosen plan is what the expert plans with the recorded seed.
            seeds = dict(plan_candidates(name, planner, info["seed"], 1))
            np.testing.assert_allclose(W, seeds[info["seed"]], atol=1e-9)
        # Every view's label is the chosen trajectory seen from that view; the images are the
        # source's.
        poses = np.load(relabelled.shoe_dir(name) / "poses.npz")
        old = np.load(source.shoe_dir(name) / "poses.npz")
        np.testing.assert_array_equal(poses["T_camera_shoe"], old["T_camera_shoe"])
        for k, roll in enumerate(poses["roll_deg"]):
            if roll == 0.0:
                np.testing.assert_allclose(poses["trajectory_camera"][k],
                                           poses["T_camera_shoe"][k] @ W, atol=1e-9)
            else:
                np.testing.assert_allclose(poses["trajectory_camera"][k][:-1],
                                           poses["T_camera_shoe"][k] @ W[:-1], atol=1e-9)
        views = json.loads((relabelled.shoe_dir(name) / "views.json").read_text())
        for view in views:
            for kind in ("gray", "depth", "mask"):
                a = (relabelled.shoe_dir(name) / kind / f"{view['stem']}.png").read_bytes()
                assert a == (source.shoe_dir(name) / kind / f"{view['stem']}.png").read_bytes()


def test_relabel_refuses_to_overwrite(tiny, tmp_path):
    src, out, _, _ = tiny
    with pytest.raises(ConfigError, match="already holds a dataset"):
        relabel_dataset(src, out, ConsistencyConfig(candidates=1), progress=False)
    with pytest.raises(ConfigError, match="is the source dataset"):
        relabel_dataset(src, src, ConsistencyConfig(candidates=1), progress=False)
    with pytest.raises(ConfigError, match="workers"):
        relabel_dataset(src, tmp_path / "x", ConsistencyConfig(), workers=0, progress=False)


def test_relabel_verb_writes_a_dataset_and_reports_its_choices(tiny, tmp_path, capsys):
    from ptpnet_core.cli import main

    src = tiny[0]
    out = tmp_path / "relabelled"
    # One candidate per shoe: each keeps its own plan, so nothing is re-planned.
    assert main(["dataset", "relabel", str(src), "--out", str(out), "--candidates", "1",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["changed"] == 0 and summary["shoes"] == len(load_manifest(src).shoes)
    relabelled = load_manifest(out)
    for name, record in load_manifest(src).shoes.items():
        np.testing.assert_allclose(relabelled.shoes[name]["trajectory_S"],
                                   record["trajectory_S"])
    assert main(["dataset", "relabel", str(src), "--out", str(out)]) == 2
    assert "already holds a dataset" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# The same tiny dataset relabelled with shared routes (ptpnet_core.route_template)


@pytest.fixture(scope="module")
def templated(tiny):
    from ptpnet_core.route_template import TemplateConfig, template_dataset

    src = tiny[0]
    before = (src / "manifest.json").read_text()
    out = src.parent / "templated"
    summary = template_dataset(src, out, ["pump"], TemplateConfig(), progress=False)
    return src, out, before, summary


def test_templated_dataset_shares_routes_that_pick_their_shoes(templated):
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import make_checker
    from ptpnet_core.judge import densify_waypoints, judge_pick

    src, out, before, summary = templated
    source, relabelled = load_manifest(src), load_manifest(out)
    assert (src / "manifest.json").read_text() == before
    assert set(relabelled.shoes) == set(source.shoes)
    report = summary["families"]["pump"]
    train = set(source.shoes_in("train"))
    assert set(report["templates"]) <= train
    assert sum(report["shoes_per_template"].values()) + report["kept_own_plan"] \
        == report["shoes"] == sum(r["family"] == "pump" for r in source.shoes.values())
    assert summary["changed"] == sum(report["shoes_per_template"].values())
    # The tiny dataset's two pumps share one route (seeded): a borrowed route is checked below.
    assert summary["changed"] >= 1
    planner = DatasetConfig.from_dict(source.config).planner
    for name, record in relabelled.shoes.items():
        own = se3.waypoints_to_matrices(np.array(source.shoes[name]["trajectory_S"]),
                                        project=False)
        W = se3.waypoints_to_matrices(np.array(record["trajectory_S"]), project=False)
        template = record["template"]["template"]
        if template is None:
            np.testing.assert_allclose(W, own, atol=1e-12)
            continue
        assert template in report["templates"]
        # The goal and the lift are the shoe's own; the approach is the template's, moved.
        np.testing.assert_allclose(W[-2:], own[-2:], atol=1e-9)
        shoe = resolve_shoe(name)
        checker = make_checker(shoe, planner)
        cfg = checker.judge_config
        verdict = judge_pick(shoe, np.eye(4), densify_waypoints(W, checker.hook, cfg.max_step_m),
                             checker.hook, cfg, sdf=checker.judge_sdf)
        assert verdict.success, verdict.message
        poses = np.load(relabelled.shoe_dir(name) / "poses.npz")
        for k, roll in enumerate(poses["roll_deg"]):
            if roll == 0.0:
                np.testing.assert_allclose(poses["trajectory_camera"][k],
                                           poses["T_camera_shoe"][k] @ W, atol=1e-9)


def test_template_verb_reports_and_refuses_an_unknown_family(templated, tmp_path, capsys):
    from ptpnet_core.cli import main

    src = templated[0]
    out = tmp_path / "t"
    assert main(["dataset", "template", str(src), "--out", str(out), "--families", "pump",
                 "--max-templates", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["families"]["pump"]["templates"]) <= 1
    assert load_manifest(out).shoes.keys() == load_manifest(src).shoes.keys()
    assert main(["dataset", "template", str(src), "--out", str(tmp_path / "u"),
                 "--families", "clog"]) == 2
    err = capsys.readouterr().err
    assert "clog" in err and "pump" in err
    assert main(["dataset", "template", str(src), "--out", str(out), "--families",
                 "pump"]) == 2
    assert "already holds a dataset" in capsys.readouterr().err
