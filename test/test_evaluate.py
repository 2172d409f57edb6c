"""Offline evaluation: figures (Wilson interval, pose errors, IoU), placements, the trial chain
checked with an oracle policy, ``evaluate`` with tiny random models and the ``eval`` verb."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

from ptpnet_core import se3
from ptpnet_core.catalog import scan_names
from ptpnet_core.checkpoint import CheckpointError, save_checkpoint
from ptpnet_core.cli import main
from ptpnet_core.dataset import DatasetConfig, make_dataset
from ptpnet_core.errors import ConfigError, GeometryError, PtpnetError
from ptpnet_core.evaluate import (
    ORACLE_PARTS,
    EvalConfig,
    _shoe_entry,
    dataset_plan_seed,
    evaluate,
    load_eval_config,
    load_setup,
    mask_iou,
    pose_errors,
    run_trials,
    sample_placement,
    shoe_set,
    summarise,
    wilson_interval,
    with_expert_part,
)
from ptpnet_core.judge import Outcome
from ptpnet_core.mask_completion import Completion
from ptpnet_core.models import PtPNet, PtPNetConfig, UNet, UNetConfig
from ptpnet_core.paths import config_dir
from ptpnet_core.refine import Refinement
from ptpnet_core.segment import Segmentation, Window, Zoom
from ptpnet_core.shoegen import make_shoe

# ---------------------------------------------------------------------------------------------
# Figures


def test_wilson_interval_known_values():
    # Wilson (1927) score intervals at 95 %, as tabulated e.g. by Newcombe (1998) and
    # statsmodels' proportion_confint(method="wilson").
    np.testing.assert_allclose(wilson_interval(8, 10), (0.4901625, 0.9433178), atol=1e-6)
    np.testing.assert_allclose(wilson_interval(0, 10), (0.0, 0.2775328), atol=1e-6)
    np.testing.assert_allclose(wilson_interval(81, 263), (0.2553, 0.3662), atol=1e-4)
    assert wilson_interval(10, 10)[1] == 1.0


def test_wilson_interval_properties():
    for n in range(1, 60):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
            mirror = wilson_interval(n - k, n)
            assert lo == pytest.approx(1 - mirror[1], abs=1e-12)
    # More trials at the same rate: a narrower interval.
    widths = [np.subtract(*wilson_interval(n // 2, n)[::-1]) for n in (10, 40, 160)]
    assert widths[0] > widths[1] > widths[2]
    with pytest.raises(ConfigError, match="n >= 1 trials, got 0"):
        wilson_interval(0, 0)
    with pytest.raises(ConfigError, match=r"successes must lie in \[0, n=5\], got 6"):
        wilson_interval(6, 5)


def test_pose_errors_against_a_slow_reference():
    rng = np.random.default_rng(1)
    a = se3.sample_uniform_poses(rng, 200, -np.ones(3), np.ones(3))
    b = se3.sample_uniform_poses(rng, 200, -np.ones(3), np.ones(3))
    dt, dr = pose_errors(a.reshape(20, 10, 4, 4), b.reshape(20, 10, 4, 4))
    for i in range(200):
        trace = np.trace(a[i, :3, :3].T @ b[i, :3, :3])
        angle = math.acos(max(-1.0, min(1.0, (trace - 1) / 2)))
        assert dr.reshape(-1)[i] == pytest.approx(angle, abs=1e-6)
        assert dt.reshape(-1)[i] == pytest.approx(math.dist(a[i, :3, 3], b[i, :3, 3]))
    zero_t, zero_r = pose_errors(a, a)
    assert np.abs(zero_t).max() == 0 and np.abs(zero_r).max() < 1e-6
    with pytest.raises(GeometryError, match="same"):
        pose_errors(a[:3], a[:4])


def test_mask_iou_against_sets():
    rng = np.random.default_rng(2)
    pred, true = rng.random((30, 7, 9)) < 0.4, rng.random((30, 7, 9)) < 0.4
    iou = mask_iou(pred, true)
    for k in range(30):
        p = set(zip(*np.nonzero(pred[k]), strict=True))
        t = set(zip(*np.nonzero(true[k]), strict=True))
        assert iou[k] == pytest.approx(len(p & t) / len(p | t))
    empty = np.zeros((4, 4), bool)
    assert mask_iou(empty, empty) == 1.0 and mask_iou(empty, ~empty) == 0.0


# ---------------------------------------------------------------------------------------------
# Configuration and placements


def test_shipped_config_and_errors_name_the_field():
    config = load_eval_config()
    assert (config.min_depth_m, config.max_depth_m) == (0.4, 1.0)
    for change, message in (({"min_depth_m": 1.2}, r"eval\.min_depth_m \(1\.2\) must be below"),
                            ({"width": 3}, r"eval\.width must be an integer in \[16, 4096\]"),
                            ({"judge_expert": "yes"}, r"eval\.judge_expert must be true or false"),
                            ({"table_size_m": [1.0]}, r"eval\.table_size_m must be two lengths")):
        with pytest.raises(ConfigError, match=message):
            EvalConfig.from_dict(change)
    with pytest.raises(ConfigError, match=r"unknown keys \['trials'\]"):
        EvalConfig.from_dict({"trials": 3})
    with pytest.raises(ConfigError, match=r"eval\.path_bound_m must be"):
        EvalConfig.from_dict({"path_bound_m": 0.0})
    with pytest.raises(ConfigError, match=r"eval\.execute must be true or false"):
        EvalConfig.from_dict({"execute": 1})


def test_the_executed_path_is_bounded_as_the_cells_streamer_bounds_it():
    # `ptpnet eval --execute` stands for the cell's arm only if it times the path as the
    # streamer does.
    from ptpnet_core.kinematics import DEFAULT_PATH_BOUND_M
    from ptpnet_ros.params import load_params_file

    streamer = load_params_file(config_dir() / "trajectory_streamer.yaml", "trajectory_streamer")
    assert load_eval_config().path_bound_m == streamer["max_deviation_m"] == DEFAULT_PATH_BOUND_M


def test_placements_are_upright_in_view_and_in_the_depth_band():
    config = EvalConfig(width=160, height=120)
    setup = load_setup(replace_dataset(config))
    camera, T_W_camera = setup.camera, setup.T_W_camera
    for family in ("pump", "boot"):
        points = make_shoe(family, 0).mesh.vertices
        centres = []
        for k in range(40):
            T_W_shoe = sample_placement(points, camera, T_W_camera, np.random.default_rng(k),
                                        config)
            assert T_W_shoe[2, 3] == 0 and np.allclose(T_W_shoe[:3, 2], [0, 0, 1])
            T_camera_shoe = se3.invert(T_W_camera) @ T_W_shoe
            assert 0.4 <= T_camera_shoe[2, 3] <= 1.0
            uv, _ = camera.project(se3.transform_points(T_camera_shoe, points))
            assert uv[:, 0].min() >= 1.5 and uv[:, 0].max() <= camera.width - 2.5
            assert uv[:, 1].min() >= 1.5 and uv[:, 1].max() <= camera.height - 2.5
            centres.append(camera.project(T_camera_shoe[:3, 3])[0][0])
        # "Anywhere in the image": the origins spread over most of it.
        u, v = np.array(centres).T
        assert np.ptp(u) > 0.5 * camera.width and np.ptp(v) > 0.3 * camera.height
    far = EvalConfig(min_depth_m=5.0, max_depth_m=6.0, max_placement_tries=50)
    with pytest.raises(GeometryError, match=r"no placement .* 5\.0–6\.0 m .* in 50 draws"):
        sample_placement(points, camera, T_W_camera, np.random.default_rng(0), far)


def replace_dataset(config: EvalConfig, root=None) -> EvalConfig:
    return replace(config, dataset=None if root is None else str(root))


# ---------------------------------------------------------------------------------------------
# Trials


def _tiny_dataset_config() -> DatasetConfig:
    """One training shoe (pump_000) and one held-out-family shoe (sneaker_000), 2 views each."""
    data = {
        "seed": 5, "width": 160, "height": 120,
        "rig": {"file": "rig.yaml", "elevations_deg": [40.0], "azimuths_deg": [0.0],
                "stops": 2, "step_deg": 180.0},
        "scenes_per_shoe": 1, "max_distractors": 0,
        # The planner's 2 s wall-clock budget would let the machine's load decide whether a
        # replan reproduces the stored plan (it failed once so): with a budget that
        # does not run out first, the seed and the iteration cap decide (as test_dataset's).
        "planner": {"file": "planner.yaml", "time_limit_s": 60.0},
        "splits": {"train_families": ["pump"], "held_out_family": "sneaker", "n_train": 1,
                   "n_held_out_instances": 0, "n_held_out_family": 1, "include_scans": False},
    }
    return DatasetConfig.from_dict(data, base_dir=config_dir())


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    make_dataset(_tiny_dataset_config(), root, progress=False)
    return root


@pytest.fixture(scope="module")
def eval_config(dataset_root):
    return EvalConfig(dataset=str(dataset_root), width=160, height=120)


def test_shoe_sets_come_from_the_manifest(eval_config):
    setup = load_setup(eval_config)
    assert shoe_set("held-out", setup) == ["sneaker_000"]
    assert shoe_set("train", setup) == ["pump_000"]
    assert shoe_set("scans", setup) == scan_names()
    # Validation: new instances of every training family, in no split (here and in the
    # default splits), and refused where a split holds one.
    for where in (setup, load_setup(replace_dataset(eval_config))):
        validation = shoe_set("validation", where)
        families = where.dataset_config.splits.train_families
        assert len(validation) == 4 * len(families) and "boot_200" in validation
        assert {name.rsplit("_", 1)[0] for name in validation} == set(families)
        assert not set(validation) & {n for split in where.splits.values() for n in split}
    taken = replace(setup, splits={**setup.splits, "train": ["pump_000", "boot_200"]})
    with pytest.raises(ConfigError, match=r"the validation shoes \['boot_200'\] are in"):
        shoe_set("validation", taken)
    with pytest.raises(ConfigError, match=r"unknown shoe set 'test'"):
        shoe_set("test", setup)
    # Without a manifest the dataset config's splits decide: 34 training shoes, no scans in them.
    default = load_setup(replace_dataset(eval_config))
    assert len(shoe_set("train", default)) == 34
    assert set(shoe_set("held-out", default)) >= {"oxford_000"}


def test_expert_plans_are_the_datasets(eval_config):
    # Without the manifest, planned again from the dataset's config with the seed the dataset
    # gives the shoe: the expert is the stored trajectory.
    setup = load_setup(eval_config)
    stored = _shoe_entry("pump_000", setup)
    assert stored.plan_status.startswith("success: from the dataset manifest")
    without = replace(setup, manifest=None, dataset_config=_tiny_dataset_config())
    replanned = _shoe_entry("pump_000", without)
    assert replanned.plan_status.startswith("success")
    np.testing.assert_allclose(replanned.expert_S, stored.expert_S, atol=1e-9)
    assert dataset_plan_seed(5, "pump_000") == setup.manifest.shoes["pump_000"]["plan_seed"]


def test_the_oracle_diagnostic_replaces_the_part_it_names(eval_config):
    # A policy whose goal and lift are 10 cm off misses; with the expert's goal (--oracle goal)
    # it picks, and its errors stay its own. One whose approach runs 10 cm under the table
    # fails; with the expert's approach it picks.
    setup = load_setup(eval_config)
    expert_S = _shoe_entry("pump_000", setup).expert_S
    off = se3.make_transform(np.eye(3), [0.1, 0.0, 0.0])
    down = se3.make_transform(np.eye(3), [0.0, 0.0, -0.1])

    def wrong_goal(frame, mask):
        T = expert_S.copy()
        T[-2:] = off @ T[-2:]
        return frame.T_camera_shoe @ T

    def wrong_approach(frame, mask):
        T = expert_S.copy()
        T[1:-2] = down @ T[1:-2]
        return frame.T_camera_shoe @ T

    for policy, part in ((wrong_goal, "goal"), (wrong_approach, "approach")):
        alone = run_trials(policy, None, ["pump_000"], 2, 7, eval_config, setup, progress=False)
        assert summarise(alone)["successes"] == 0
        assert all("oracle" not in r for r in alone)
        helped = run_trials(policy, None, ["pump_000"], 2, 7, eval_config, setup,
                            progress=False, oracle=part)
        assert summarise(helped)["successes"] == 2, [r["message"] for r in helped]
        assert all(r["oracle"] is True for r in helped)
        errors = np.array([r["translation_error_m"] for r in helped])
        np.testing.assert_allclose(errors, np.array([r["translation_error_m"] for r in alone]))
        assert errors.max() == pytest.approx(0.1, abs=1e-9)
    # The other part's oracle leaves the wrong part where it was: still no pick.
    records = run_trials(wrong_goal, None, ["pump_000"], 2, 7, eval_config, setup,
                         progress=False, oracle="approach")
    assert summarise(records)["successes"] == 0

    with pytest.raises(ConfigError, match=r"unknown oracle part 'lift'"):
        run_trials(wrong_goal, None, ["pump_000"], 1, 7, eval_config, setup, progress=False,
                   oracle="lift")
    T = np.tile(np.eye(4), (9, 1, 1))
    assert ORACLE_PARTS == ("goal", "approach")
    with pytest.raises(GeometryError, match=r"the oracle needs a prediction with the expert's"):
        with_expert_part(T[:8], T, "goal")
    np.testing.assert_array_equal(with_expert_part(T, 2 * T, "goal")[:7], T[:7])
    np.testing.assert_array_equal(with_expert_part(T, 2 * T, "goal")[7:], 2 * T[7:])
    np.testing.assert_array_equal(with_expert_part(T, 2 * T, "approach")[:7], 2 * T[:7])


def test_execute_judges_the_path_the_arm_executes(eval_config):
    # The expert's plan as the policy, run through the arm's IK and timing: where the arm
    # reaches the shoe, the executed path stays within the path bound of the plan and picks as
    # the plan does; trial 1's placement is out of the arm's reach, so the IK refuses it and
    # says why, and it counts apart. With a loose 2 cm bound the executed hook strays into the
    # shoe on trial 3, which the plan picks: the bound is what keeps the refinement's 3 mm
    # clearance and the judge's 2 mm tolerance from being spent on the way.
    config = replace(eval_config, execute=True)
    setup = load_setup(config)
    assert setup.robot is not None and load_setup(eval_config).robot is None
    expert_S = _shoe_entry("pump_000", setup).expert_S

    def oracle(frame, mask):
        return frame.T_camera_shoe @ expert_S

    records = run_trials(oracle, None, ["pump_000"], 6, 7, config, setup, progress=False,
                         indices=[0, 1, 3])
    assert [r["outcome"] for r in records] == ["picked"] * 3
    assert [r["executed_outcome"] for r in records] == ["picked", "refused", "picked"]
    assert "waypoint 0" in records[1]["executed_message"], records[1]["executed_message"]
    for r in (records[0], records[2]):
        assert 0.0 < r["executed_deviation_m"] <= config.path_bound_m
        assert r["executed_path_s"] > 1.0
    figures = summarise(records)["executed"]
    assert (figures["trials"], figures["refused"], figures["reached"]) == (3, 1, 2)
    assert figures["successes"] == figures["plan_successes"] == 2
    assert figures["max_deviation_mm"] <= 1e3 * config.path_bound_m
    assert summarise(run_trials(oracle, None, ["pump_000"], 6, 7, eval_config, setup,
                                progress=False, indices=[0]))["executed"] is None
    with pytest.raises(ConfigError, match=r"config\.execute needs the arm"):
        run_trials(oracle, None, ["pump_000"], 6, 7, config, load_setup(eval_config),
                   progress=False, indices=[0])

    loose = replace(config, path_bound_m=0.02)
    strayed = run_trials(oracle, None, ["pump_000"], 6, 7, loose, setup, progress=False,
                         indices=[3])[0]
    assert strayed["outcome"] == "picked"
    assert strayed["executed_outcome"] == "penetrates_shoe", strayed["executed_message"]
    assert strayed["executed_deviation_m"] > 0.005


def test_an_oracle_policy_picks_every_time(eval_config):
    # The expert's trajectory given as the prediction, in the camera frame: camera → W through
    # the calibration must land it where the expert's own execution lands, so every trial picks
    # and the errors are zero; the same trajectory moved by 10 cm misses.
    setup = load_setup(eval_config)
    expert_S = _shoe_entry("pump_000", setup).expert_S

    def oracle(frame, mask):
        assert mask is frame.mask
        return frame.T_camera_shoe @ expert_S

    records = run_trials(oracle, None, ["pump_000"], 3, 7, eval_config, setup, progress=False)
    figures = summarise(records)
    assert figures["success_rate"] == 1.0 and figures["outcomes"]["picked"] == 3
    assert figures["translation_error_mm"]["median"] < 1e-6
    assert figures["rotation_error_deg"]["mean"] < 1e-4
    assert figures["expert"]["success_rate"] == 1.0 and figures["unet_iou"] is None

    def shifted(frame, mask):
        T = frame.T_camera_shoe @ expert_S
        T[:, :3, 3] += [0.1, 0.0, 0.0]
        return T

    records = run_trials(shifted, None, ["pump_000"], 2, 7, eval_config, setup, progress=False)
    figures = summarise(records)
    assert figures["successes"] == 0
    assert figures["translation_error_mm"]["mean"] == pytest.approx(100.0, abs=1e-6)
    np.testing.assert_allclose(figures["per_waypoint_error"]["translation_mm"], [100.0] * 9,
                               atol=1e-6)
    np.testing.assert_allclose(figures["per_waypoint_error"]["rotation_deg"], [0.0] * 9,
                               atol=1e-4)

    def gives_up(frame, mask):
        raise PtpnetError("mask is empty")

    # A refinement stands between the prediction and the robot: the trial executes what it
    # returns (here the oracle moved 10 cm: a miss), the errors stay the prediction's (zero).
    def moves_away(T, frame, mask):
        assert mask is frame.mask
        moved = T.copy()
        moved[:, :3, 3] += [0.1, 0.0, 0.0]
        return Refinement(moved, np.tile([0.1, 0.0, 0.0], (len(T), 1)), 0.004, 0.0, 3, True,
                          "moved")

    records = run_trials(oracle, None, ["pump_000"], 2, 7, eval_config, setup, progress=False,
                         refine_fn=moves_away)
    figures = summarise(records)
    assert figures["successes"] == 0 and figures["translation_error_mm"]["mean"] < 1e-6
    assert records[0]["refinement"] == {"applied": True, "intrusion_before_mm": 4.0,
                                        "intrusion_after_mm": 0.0, "max_shift_mm": 100.0,
                                        "rejected": False, "route": None, "routes_tried": 0}
    assert figures["refinement"] == {"trials": 2, "short_of_clearance": 2, "moved": 2,
                                     "still_short": 0, "rejected": 0,
                                     "max_shift_mm_median": 100.0,
                                     "fallback": {"trials": 0, "routed": 0, "picked": 0,
                                                  "routes": []}}

    # The oracle's own trajectory, but a refinement that leaves the hook 2 mm inside a visible
    # point (5 mm short of the 3 mm clearance): not executed, whatever the judge would say.
    def stays_inside(T, frame, mask):
        return Refinement(T.copy(), np.zeros((len(T), 3)), 0.006, 0.005, 30, True, "short")

    records = run_trials(oracle, None, ["pump_000"], 2, 7, eval_config, setup, progress=False,
                         refine_fn=stays_inside)
    figures = summarise(records)
    assert figures["successes"] == 0
    assert figures["outcomes"][Outcome.UNSAFE_APPROACH.value] == 2
    assert records[0]["message"].startswith("not executed: the approach still passes 2.0 mm "
                                            "inside the shoe surface the camera sees")
    assert records[0]["refinement"]["rejected"] is True
    assert figures["refinement"]["rejected"] == 2
    # Allowed 2.5 mm inside, the same trials are executed and pick.
    lenient = replace(eval_config, refine=replace(eval_config.refine,
                                                  reject_penetration_m=0.0025))
    records = run_trials(oracle, None, ["pump_000"], 2, 7, lenient, setup, progress=False,
                         refine_fn=stays_inside)
    assert summarise(records)["successes"] == 2

    # A fallback route in place of a rejected prediction (ptpnet_core.routes): the trial
    # executes the route and the figures count it, beside one whose routes were refused too.
    def reroutes(T, frame, mask):
        return Refinement(T.copy(), np.zeros((len(T), 3)), 0.006, 0.0, 30, False, "rerouted",
                          route="pump_007", routes_tried=3)

    def refused_too(T, frame, mask):
        return Refinement(T.copy(), np.zeros((len(T), 3)), 0.006, 0.005, 30, True, "short",
                          routes_tried=8)

    records = (run_trials(oracle, None, ["pump_000"], 1, 7, eval_config, setup,
                          progress=False, refine_fn=reroutes)
               + run_trials(oracle, None, ["pump_000"], 1, 8, eval_config, setup,
                            progress=False, refine_fn=refused_too))
    assert records[0]["refinement"]["route"] == "pump_007" and records[0]["success"]
    assert records[1]["outcome"] == Outcome.UNSAFE_APPROACH.value
    assert records[1]["refinement"]["routes_tried"] == 8
    assert summarise(records)["refinement"]["fallback"] == {
        "trials": 2, "routed": 1, "picked": 1, "routes": ["pump_007"]}

    records = run_trials(gives_up, lambda f: np.zeros_like(f.mask), ["pump_000"], 1, 7,
                         eval_config, setup, progress=False)
    assert records[0]["outcome"] == Outcome.BAD_INPUT.value and records[0]["iou"] == 0.0
    assert "no trajectory to execute: mask is empty" in records[0]["message"]

    # A completed mask: PtPNet gets (and the trial scores) the completion's mask, the UNet's
    # own is scored beside it.
    def completes(frame):
        return Completion(frame.mask, np.zeros_like(frame.mask), True, True, None, "replaced")

    def sees(frame, mask):
        assert mask.sum() == frame.mask.sum()
        return frame.T_camera_shoe @ expert_S

    records = run_trials(sees, completes, ["pump_000"], 2, 7, eval_config, setup,
                         progress=False)
    figures = summarise(records)
    assert [r["iou"] for r in records] == [1.0, 1.0]
    assert [r["unet_iou"] for r in records] == [0.0, 0.0]
    assert figures["mask_iou"] == 1.0 and figures["unet_iou"] == 0.0
    assert figures["mask_completion"] == {"trials": 2, "applied": 2, "replaced": 2}
    assert figures["success_rate"] == 1.0

    # A segmentation with a second pass: the first pass, the zoomed pass and the completed mask
    # are each scored; PtPNet gets the completed one.
    def zooms(frame):
        half = frame.mask.copy()
        shoe = np.flatnonzero(half)
        half.flat[shoe[: len(shoe) // 2]] = False
        zoom = Zoom(np.zeros(frame.mask.shape, np.float32), (Window(0, 0, 8, 8),), True, "")
        completed = Completion(frame.mask, half, True, False, None, "added")
        return Segmentation(frame.mask, np.zeros_like(frame.mask), half, zoom, completed)

    records = run_trials(sees, zooms, ["pump_000"], 2, 7, eval_config, setup, progress=False)
    figures = summarise(records)
    assert figures["unet_iou"] == 0.0 and figures["mask_iou"] == 1.0
    assert all(0.0 < r["zoom_iou"] < 1.0 for r in records)
    assert records[0]["zoom"] == {"windows": 1, "on_objects": True}
    assert figures["zoom_passes"] == {"trials": 2, "second_pass": 2, "on_objects": 2}
    assert figures["mask_completion"] == {"trials": 2, "applied": 2, "replaced": 0}


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    ptpnet = PtPNetConfig.compact(input_size=(48, 64), features=16, hidden=(32,))
    unet = UNetConfig(input_size=(48, 64), base_channels=8, levels=3)
    save_checkpoint(root / "ptpnet" / "model.pt", PtPNet(ptpnet), ptpnet, 0, {})
    save_checkpoint(root / "unet" / "model.pt", UNet(unet), unet, 0, {})
    return root


def test_evaluate_with_tiny_random_models(eval_config, tiny_models):
    figures = evaluate(tiny_models / "ptpnet", tiny_models / "unet", "held-out", n=2, seed=3,
                       config=eval_config, progress=False)
    for key in ("success_rate", "ci95", "n", "successes", "per_shoe", "per_family", "outcomes",
                "unet_iou", "translation_error_mm", "rotation_error_deg", "expert", "trials",
                "refinement"):
        assert key in figures, key
    assert figures["refine"] and figures["refinement"]["trials"] == 2
    assert figures["completion"] and figures["mask_completion"]["trials"] == 2
    assert figures["zoom"] and figures["zoom_passes"]["trials"] == 2
    assert 0.0 <= figures["zoom_iou"] <= 1.0
    assert all(0.0 <= t["unet_iou"] <= 1.0 and 0.0 <= t["iou"] <= 1.0
               for t in figures["trials"])
    n = figures["n"]
    assert n == 2 and len(figures["trials"]) == 2
    assert figures["success_rate"] * n == figures["successes"]
    lo, hi = figures["ci95"]
    assert lo <= figures["success_rate"] <= hi
    assert sum(figures["outcomes"].values()) == n
    assert set(figures["outcomes"]) == {o.value for o in Outcome}
    assert sum(s["n"] for s in figures["per_shoe"].values()) == n
    assert sum(s["successes"] for s in figures["per_family"].values()) == figures["successes"]
    assert figures["per_shoe"]["sneaker_000"]["family"] == "sneaker"
    assert 0.0 <= figures["unet_iou"] <= 1.0
    assert figures["translation_error_mm"]["n"] == 9 * n
    for trial in figures["trials"]:
        assert len(trial["translation_error_mm"]) == 9 and 0.4 <= trial["depth_m"] <= 1.0
        assert trial["outcome"] in figures["outcomes"]


def test_trials_shared_by_workers_are_the_trials_of_one_process(eval_config, tiny_models):
    # Trial i depends on (seed, i) only: two processes on interleaved parts give every record
    # of one process, in order (the shoes, poses, masks, verdicts and errors).
    one = evaluate(tiny_models / "ptpnet", tiny_models / "unet", "held-out", n=5, seed=3,
                   config=eval_config, progress=False)
    two = evaluate(tiny_models / "ptpnet", tiny_models / "unet", "held-out", n=5, seed=3,
                   config=eval_config, progress=False, workers=2)
    assert two["workers"] == 2 and [t["index"] for t in two["trials"]] == list(range(5))
    for a, b in zip(one["trials"], two["trials"], strict=True):
        for key in ("shoe", "T_W_shoe", "iou", "unet_iou", "outcome", "success", "message"):
            assert a[key] == b[key], key
        np.testing.assert_allclose(a["translation_error_mm"], b["translation_error_mm"],
                                   atol=1e-3)
    assert two["successes"] == one["successes"] and two["outcomes"] == one["outcomes"]
    with pytest.raises(ConfigError, match="workers must be an integer >= 1"):
        evaluate(tiny_models / "ptpnet", tiny_models / "unet", n=2, config=eval_config,
                 progress=False, workers=0)


def test_a_script_without_the_main_guard_gets_a_clear_error(dataset_root, tiny_models,
                                                              tmp_path):
    # Spawned workers import the calling script again; without the guard each one tries to
    # evaluate in turn and dies. The caller is told what happened, not handed a broken pool.
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text(
        "from ptpnet_core.errors import PtpnetError\n"
        "from ptpnet_core.evaluate import EvalConfig, evaluate\n"
        f"config = EvalConfig(dataset={str(dataset_root)!r}, width=160, height=120)\n"
        "try:\n"
        f"    evaluate({str(tiny_models / 'ptpnet')!r}, {str(tiny_models / 'unet')!r}, n=2,\n"
        "             config=config, progress=False, workers=2)\n"
        "except PtpnetError as exc:\n"
        "    print('error:', exc)\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300)
    assert "error: an evaluation worker process died after 0 of 2 trials" in out.stdout, \
        out.stdout + out.stderr[-2000:]
    assert "__main__" in out.stdout


def test_a_part_of_the_trials_is_run_as_among_all(eval_config):
    setup = load_setup(eval_config)
    expert_S = _shoe_entry("pump_000", setup).expert_S

    def sees(frame, mask):
        return frame.T_camera_shoe @ expert_S

    names = ["pump_000", "sneaker_000"]
    every = run_trials(sees, None, names, 4, 5, eval_config, setup, progress=False)
    shoes: dict = {}
    part = run_trials(sees, None, names, 4, 5, eval_config, setup, progress=False,
                      indices=[3, 1], shoe_cache=shoes)
    assert [r["index"] for r in part] == [3, 1] and sorted(shoes) == ["sneaker_000"]
    for r in part:
        assert r == every[r["index"]]
    with pytest.raises(ConfigError, match=r"trial indices must lie in \[0, 4\)"):
        run_trials(sees, None, ["pump_000"], 4, 5, eval_config, setup, progress=False,
                   indices=[4])


def test_missing_models_are_named(eval_config, tiny_models, tmp_path):
    with pytest.raises(CheckpointError, match=r"no unet model at .* --gt-mask"):
        evaluate(tiny_models / "ptpnet", tmp_path, n=1, config=eval_config, progress=False)
    with pytest.raises(CheckpointError, match="holds a 'unet' model, expected a 'ptpnet'"):
        evaluate(tiny_models / "unet", None, n=1, config=eval_config, gt_mask=True,
                 progress=False)


def test_eval_verb(eval_config, tiny_models, tmp_path, capsys):
    import yaml

    # A config outside the config folder, naming the cell's files by absolute paths.
    config = {k: v for k, v in vars(eval_config).items() if k != "base_dir"}
    config["table_size_m"] = list(config["table_size_m"])
    config["refine"] = asdict(config["refine"])
    config["completion"] = asdict(config["completion"])
    config["zoom"] = asdict(config["zoom"])
    for key in ("camera", "calibration", "judge", "hook", "dataset_config", "robot"):
        config[key] = str(config_dir() / config[key])
    path = tmp_path / "eval.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--shoes", "train", "--n", "2",
                 "--gt-mask", "--config", str(path), "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["n"] == 2 and figures["gt_mask"] and figures["unet_iou"] is None
    assert list(figures["per_shoe"]) == ["pump_000"]
    assert figures["refine"] and figures["refinement"]["trials"] == 2
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--shoes", "train", "--n", "1",
                 "--gt-mask", "--config", str(path), "--no-refine", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert not figures["refine"] and figures["refinement"] is None
    assert figures["trials"][0]["refinement"] is None
    assert figures["oracle"] is None
    # The diagnostic: the tiny random network's goal replaced by the expert's.
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--shoes", "train", "--n", "1",
                 "--gt-mask", "--config", str(path), "--oracle", "goal", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["oracle"] == {"part": "goal", "trials": 1, "applied": 1}
    assert figures["trials"][0]["oracle"] is True
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--shoes", "train", "--n", "1",
                 "--gt-mask", "--config", str(path), "--oracle", "approach"]) == 0
    assert "oracle: the expert's approach in 1 of 1 trials" in capsys.readouterr().out
    # On the arm: the tiny network's goal at the camera is out of the UR5's reach.
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--shoes", "train", "--n", "1",
                 "--gt-mask", "--config", str(path), "--no-refine", "--execute", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["path_bound_m"] == 0.001
    assert figures["executed"] == {"trials": 1, "refused": 1, "reached": 0}
    assert "unreachable" in figures["trials"][0]["executed_message"]
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--unet",
                 str(tiny_models / "unet"), "--shoes", "train", "--n", "1", "--config",
                 str(path), "--no-completion", "--no-zoom", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["completion"] is False and figures["mask_completion"] is None
    assert figures["zoom"] is False
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--shoes", "train", "--n", "2",
                 "--gt-mask", "--config", str(path), "--workers", "0"]) == 2
    assert "workers must be an integer >= 1, got 0" in capsys.readouterr().err
    assert figures["zoom_passes"] == {"trials": 1, "second_pass": 0, "on_objects": 0}
    assert figures["unet_iou"] == figures["zoom_iou"] == figures["mask_iou"]
    # The table names each mask step that ran.
    assert main(["eval", "--model", str(tiny_models / "ptpnet"), "--unet",
                 str(tiny_models / "unet"), "--shoes", "train", "--n", "1", "--config",
                 str(path)]) == 0
    out = capsys.readouterr().out
    assert "UNet IoU" in out and "after the second pass" in out
    assert "zoomed second pass: ran in" in out and " of 1 frames" in out
    assert main(["eval", "--model", str(tmp_path / "none"), "--n", "1", "--config",
                 str(path)]) == 2
    assert "no ptpnet model at" in capsys.readouterr().err
