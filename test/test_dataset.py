"""Splits, a tiny generated dataset read back, the torch Dataset and the ``dataset`` verb."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ptpnet_core.augment import AugmentConfig
from ptpnet_core.catalog import PAPER_SHOES, parse_generated_name
from ptpnet_core.dataset import (
    DatasetConfig,
    RigDataset,
    generate_shoe,
    load_dataset_config,
    load_manifest,
    make_dataset,
    read_view,
)
from ptpnet_core.errors import ConfigError, ShoeFormatError
from ptpnet_core.paths import config_dir
from ptpnet_core.se3 import invert, waypoints_to_matrices
from ptpnet_core.splits import SplitConfig, Splits, check_splits, make_splits

SCANS = ("11pro_SL_TRX_FG", "adizero_F50_TRX_FG_LEA")


# ---------------------------------------------------------------------------------------------
# Splits


def test_default_splits_follow_the_paper():
    config = load_dataset_config().splits
    splits = make_splits(config, SCANS)
    assert len(splits.train) == 34 and len(set(splits.train)) == 34
    assert len(splits.held_out_instances) == 8
    train_families = {parse_generated_name(n)[0] for n in splits.train}
    assert "oxford" not in train_families and len(train_families) == 5
    assert {parse_generated_name(n)[0] for n in splits.held_out_instances} <= train_families
    assert all(parse_generated_name(n)[0] == "oxford" for n in splits.held_out_family)
    assert {"high_heel_000", "pump_000", "sneaker_000"} <= set(splits.train)
    assert "oxford_000" in splits.held_out_family
    assert set(PAPER_SHOES) <= set(splits.train) | set(splits.held_out_family)
    assert set(splits.scans) == set(SCANS) and not set(SCANS) & set(splits.train)
    everything = [name for _, name in splits.items()]
    assert len(everything) == len(set(everything))
    assert make_splits(config, SCANS) == splits


def test_varied_training_shoes_join_train_only():
    base = load_dataset_config().splits
    config = SplitConfig(**{**base.to_dict(), "n_train_varied": 7})
    splits = make_splits(config, SCANS)
    plain = make_splits(base, SCANS)
    assert splits.train[:len(plain.train)] == plain.train
    varied = splits.train[len(plain.train):]
    assert varied == ("high_heel_v000", "pump_v000", "sneaker_v000", "boot_v000", "loafer_v000",
                      "high_heel_v001", "pump_v001")
    assert all(parse_generated_name(n).varied for n in varied)
    for split in ("held_out_instances", "held_out_family", "scans"):
        assert getattr(splits, split) == getattr(plain, split)
    with pytest.raises(ConfigError, match="n_train_varied"):
        SplitConfig(**{**base.to_dict(), "n_train_varied": -1})


def test_splits_are_deterministic_and_by_instance_for_many_configs():
    rng = np.random.default_rng(0)
    families = ("high_heel", "pump", "sneaker", "boot", "loafer", "oxford")
    for _ in range(25):
        held = families[int(rng.integers(6))]
        train_families = tuple(f for f in families if f != held and rng.random() < 0.8) or \
            (next(f for f in families if f != held),)
        config = SplitConfig(held_out_family=held, train_families=train_families,
                             n_train=int(rng.integers(1, 60)),
                             n_held_out_instances=int(rng.integers(0, 12)),
                             held_out_first_seed=200, n_held_out_family=int(rng.integers(0, 5)))
        splits = make_splits(config, SCANS)
        assert splits == make_splits(config, SCANS)
        assert len(splits.train) == config.n_train
        assert all(parse_generated_name(n)[0] in train_families for n in splits.train)
        assert not set(splits.train) & set(splits.held_out_instances)
        counts = [sum(parse_generated_name(n)[0] == f for n in splits.train)
                  for f in train_families]
        assert max(counts) - min(counts) <= 1


def test_scans_never_train():
    # A scan folder whose name looks like a generated training shoe must not slip in.
    with pytest.raises(ConfigError, match=r"real scans .*pump_001.* training split"):
        make_splits(SplitConfig(), ("pump_001",))
    with pytest.raises(ConfigError, match="scans are for evaluation only"):
        check_splits(Splits(("sneaker_000", "11pro_SL_TRX_FG"), (), (), SCANS), SCANS)
    with pytest.raises(ConfigError, match="held-out family"):
        check_splits(Splits(("oxford_004",), (), ("oxford_000",), ()), ())


def test_split_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="held_out_family 'pump' is also among"):
        SplitConfig(held_out_family="pump")
    with pytest.raises(ConfigError, match="held_out_first_seed"):
        SplitConfig(held_out_first_seed=3)
    with pytest.raises(ConfigError, match="train_families"):
        SplitConfig(train_families=("clog",))
    with pytest.raises(ConfigError, match="unknown keys"):
        SplitConfig.from_dict({"n_test": 3})


# ---------------------------------------------------------------------------------------------
# A tiny dataset


def _tiny_config(**changes) -> DatasetConfig:
    base = load_dataset_config()
    data = {
        "seed": 5, "width": 160, "height": 120,
        "rig": {"file": "rig.yaml", "elevations_deg": [35.0], "azimuths_deg": [0.0],
                "stops": 3, "step_deg": 120.0},
        "planner": {"file": "planner.yaml", "time_limit_s": 60.0},
        "scenes_per_shoe": 2,
        "splits": {"train_families": ["pump"], "held_out_family": "sneaker", "n_train": 1,
                   "n_held_out_instances": 0, "n_held_out_family": 1, "include_scans": False},
        "roll": {"enabled": True, "views_per_shoe": 2},
    }
    config = DatasetConfig.from_dict(data, base_dir=config_dir())
    assert config.camera == base.camera
    return replace(config, **changes)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    config = _tiny_config()
    manifest = make_dataset(config, root, workers=1, progress=False)
    return root, config, manifest


def test_manifest_round_trip(tiny):
    root, config, manifest = tiny
    data = json.loads((root / "manifest.json").read_text())
    assert data["format"] == "ptpnet-dataset" and data["version"] == 1
    assert DatasetConfig.from_dict(data["config"], base_dir=config_dir()) == config
    assert manifest.camera == config.camera.resized(160, 120)
    assert manifest.splits == {"train": ["pump_000"], "held_out_instances": [],
                               "held_out_family": ["sneaker_000"], "scans": []}
    assert set(manifest.shoes) | {f["name"] for f in manifest.failures} == \
        {"pump_000", "sneaker_000"}
    assert manifest.counts["views"] == sum(r["views"] for r in manifest.shoes.values())
    for record in manifest.shoes.values():
        assert record["views"] + record["skipped_views"] == 3 + 2
        assert np.shape(record["trajectory_S"]) == (9, 12)


def test_views_load_and_trajectories_are_camera_frame(tiny):
    _, config, manifest = tiny
    assert manifest.shoes, manifest.failures
    for name, record in manifest.shoes.items():
        W_S = waypoints_to_matrices(np.array(record["trajectory_S"]), project=False)
        folder = manifest.shoe_dir(name)
        views = json.loads((folder / "views.json").read_text())
        poses = np.load(folder / "poses.npz")
        assert len(views) == len(poses["T_camera_shoe"]) == record["views"]
        for k, view in enumerate(views):
            images = read_view(manifest, name, view["stem"])
            assert images["gray"].dtype == np.uint8 and images["gray"].shape == (120, 160)
            assert images["mask"].sum() >= config.min_mask_px
            on_shoe = images["depth_m"][images["mask"]]
            assert np.median(on_shoe[on_shoe > 0]) == pytest.approx(0.6, abs=0.15)
            T_cs = poses["T_camera_shoe"][k]
            trajectory = poses["trajectory_camera"][k]
            if view["roll_deg"] == 0.0:
                np.testing.assert_allclose(trajectory, T_cs @ W_S, atol=1e-9)
            else:
                # Rolled: approach rotated with the shoe, the lift straight up from the goal
                # in the table frame.
                np.testing.assert_allclose(trajectory[:-1], T_cs @ W_S[:-1], atol=1e-9)
                up = poses["T_camera_table"][k][:3, 2]
                np.testing.assert_allclose(trajectory[-1, :3, 3] - trajectory[-2, :3, 3],
                                           config.planner.lift_height_m * up, atol=1e-9)
                R_table_shoe = (invert(poses["T_camera_table"][k]) @ T_cs)[:3, :3]
                assert np.degrees(np.arccos(np.clip(R_table_shoe[2, 2], -1, 1))) == \
                    pytest.approx(abs(view["roll_deg"]), abs=1e-6)


def test_rig_dataset_items_and_augmentation(tiny):
    root, _, manifest = tiny
    for split in ("train", "held_out_family"):
        plain = RigDataset(root, split)
        assert len(plain) == sum(manifest.shoes[n]["views"] for n in manifest.shoes_in(split))
    dataset = RigDataset(root, "train")
    item = dataset[0]
    assert item["gray"].shape == (120, 160) and item["gray"].dtype == np.uint8
    assert item["depth_m"].dtype == np.float32 and item["mask"].dtype == bool
    assert item["trajectory"].shape == (9, 4, 4) and item["trajectory"].dtype == np.float32
    assert item["T_camera_shoe"].shape == (4, 4) and item["shoe"] == "pump_000"
    assert item["family"] == "pump"
    augmented = RigDataset(root, "train", AugmentConfig(), seed=1)
    W_S = waypoints_to_matrices(np.array(manifest.shoes["pump_000"]["trajectory_S"]),
                                project=False)
    moved = 0
    for index in range(len(augmented)):
        a, b = augmented[index], augmented[index]
        np.testing.assert_array_equal(a["gray"], b["gray"])
        # The approach moves with the shoe in every view (rolled ones keep their lift upright).
        np.testing.assert_allclose(a["trajectory"][:-1], a["T_camera_shoe"] @ W_S[:-1],
                                   atol=1e-5)
        moved += not np.allclose(a["T_camera_shoe"], dataset[index]["T_camera_shoe"])
    assert moved >= len(augmented) - 1
    first = augmented[0]["T_camera_shoe"]
    augmented.set_epoch(1)
    assert not np.allclose(augmented[0]["T_camera_shoe"], first)
    with pytest.raises(ConfigError, match="unknown split 'test'"):
        RigDataset(root, "test")
    with pytest.raises(IndexError):
        dataset[len(dataset)]


def test_failed_plans_are_reported_not_silent(tmp_path):
    config = _tiny_config(planner=replace(_tiny_config().planner, max_iterations=1,
                                          shortcut_iterations=0))
    record = generate_shoe(config, tmp_path, "train", "sneaker_000")
    if record["status"] == "success":
        pytest.fail("a one-iteration RRT was expected to fail on sneaker_000")
    assert record["reason"] and not (tmp_path / "shoes" / "sneaker_000").exists()
    splits = Splits(("sneaker_000",), (), (), ())
    manifest = make_dataset(config, tmp_path / "ds", splits=splits, progress=False)
    assert manifest.shoes == {} and manifest.counts["views"] == 0
    assert manifest.failures == [{"name": "sneaker_000", "split": "train",
                                  "status": record["status"], "reason": record["reason"]}]
    with pytest.raises(ConfigError, match="already holds a dataset"):
        make_dataset(config, tmp_path / "ds", splits=splits, progress=False)


def test_load_manifest_errors_are_clear(tiny, tmp_path):
    with pytest.raises(ShoeFormatError, match=r"manifest\.json is missing"):
        load_manifest(tmp_path)
    data = json.loads((tiny[0] / "manifest.json").read_text())
    for change, message in (({"version": 2}, "version 2.*newer: update ptpnet"),
                            ({"version": 0}, "version 0.*regenerate"),
                            ({"format": "ptpnet-capture-1"}, "not a ptpnet dataset")):
        (tmp_path / "manifest.json").write_text(json.dumps({**data, **change}))
        with pytest.raises(ShoeFormatError, match=message):
            load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("{")
    with pytest.raises(ShoeFormatError, match="not valid JSON"):
        load_manifest(tmp_path)


def test_dataset_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="aspect ratio"):
        _tiny_config(width=200)
    with pytest.raises(ConfigError, match="unknown keys"):
        DatasetConfig.from_dict({"resolution": 3}, base_dir=config_dir())
    with pytest.raises(ConfigError, match=r"roll\.max_deg"):
        DatasetConfig.from_dict({"roll": {"max_deg": 90}}, base_dir=config_dir())
    shipped = load_dataset_config()
    assert (shipped.width, shipped.height) == (320, 240)
    assert shipped.rig.n_views == 216 and not shipped.roll.enabled


def test_info_verb_prints_counts(tiny, capsys):
    from ptpnet_core.cli import main

    assert main(["dataset", "info", str(tiny[0]), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["counts"] == tiny[2].counts and info["size_bytes"] > 0
    assert main(["dataset", "info", str(tiny[0] / "nope")]) == 2
    assert "manifest.json is missing" in capsys.readouterr().err


def test_routes_verb_writes_the_training_shoes_routes_in_their_goals_frame(tiny, capsys,
                                                                          tmp_path):
    from ptpnet_core import se3
    from ptpnet_core.cli import main
    from ptpnet_core.routes import RouteLibrary

    root, _, manifest = tiny
    out = tmp_path / "models" / "routes.npz"
    assert main(["dataset", "routes", str(root), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    trained = manifest.shoes_in("train")
    assert summary["routes"] == len(trained) and summary["waypoints"] == 9
    library = RouteLibrary.load(out)
    assert library.names == tuple(trained)   # sneaker_000 is held out: not in it
    W = se3.waypoints_to_matrices(np.asarray(manifest.shoes["pump_000"]["trajectory_S"]),
                                  project=False)
    np.testing.assert_allclose(library.anchored(W, 0), W, atol=1e-9)
    assert main(["dataset", "routes", str(root / "nope"), "--out", str(out)]) == 2
    assert "manifest.json is missing" in capsys.readouterr().err


def test_masking_depth_first_changes_ptpnet_input_only_at_the_border(tiny):
    """PtPNet trains on depth zeroed outside the mask before augmenting (cheaper). Unaugmented,
    the network input is unchanged; augmented, the only change is at the shoe's border, where
    re-projected table readings no longer mix into shoe pixels."""
    import scipy.ndimage

    from ptpnet_core.preprocess import preprocess

    root, _, _ = tiny
    for augment in (None, AugmentConfig()):
        full = RigDataset(root, "train", augment, seed=3)
        masked = RigDataset(root, "train", augment, seed=3, mask_depth=True)
        for index in range(len(full)):
            a, b = full[index], masked[index]
            assert not (b["depth_m"][~b["mask"]]).any()
            np.testing.assert_array_equal(a["mask"], b["mask"])
            np.testing.assert_allclose(a["trajectory"], b["trajectory"])
            pa = preprocess(a["gray"], a["depth_m"], a["mask"], (96, 128))["depth"]
            pb = preprocess(b["gray"], b["depth_m"], b["mask"], (96, 128))["depth"]
            differ = ~np.isclose(pa, pb, atol=1e-6)
            if augment is None:
                assert not differ.any()
            interior = scipy.ndimage.binary_erosion((pa > 0) | (pb > 0), iterations=2)
            assert not (differ & interior).any()  # changes stay on the border
