"""The capture rig: 216 distinct views at the configured elevations and turntable angles, every
camera looking at the shoe with the whole shoe in view, and a capture whose files and manifest
round-trip back to the scene geometry."""

from __future__ import annotations

import dataclasses
import itertools
import json

import cv2
import numpy as np
import pytest
from test_render import closest_distance

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.catalog import resolve_shoe
from ptpnet_core.cli import main
from ptpnet_core.errors import ConfigError, ShoeFormatError
from ptpnet_core.paths import config_dir
from ptpnet_core.rig import (
    IMAGE_KINDS,
    CaptureManifest,
    RigConfig,
    camera_poses,
    capture,
    rig_views,
)
from ptpnet_core.se3 import invert, rotation_angle, transform_points
from ptpnet_core.shoe_io import load_shoe

CAMERA = PinholeCamera(640, 480, 615.96, 616.12, 321.53, 240.09)
RIG = RigConfig.from_yaml(config_dir() / "rig.yaml")


def test_repository_rig_has_216_views_at_3_elevations_and_5_degree_stops():
    assert RIG.elevations_deg == (20.0, 40.0, 60.0)
    assert RIG.stops == 72 and RIG.step_deg == 5.0
    views = rig_views(RIG)
    assert len(views) == RIG.n_views == 216
    assert [v.index for v in views] == list(range(216))
    keys = {(v.camera_index, v.stop) for v in views}
    assert len(keys) == 216


def test_views_are_distinct_poses():
    poses = np.stack([v.T_camera_shoe for v in rig_views(RIG)])
    # Pairwise: every two views differ by a rotation or a translation.
    flat = poses.reshape(len(poses), -1)
    diff = np.abs(flat[:, None] - flat[None]).max(axis=2)
    np.fill_diagonal(diff, 1.0)
    assert diff.min() > 1e-3


def test_elevations_distances_and_turntable_angles_are_as_configured():
    target = np.array([0, 0, RIG.target_height_m])
    for view in rig_views(RIG):
        T_shoe_camera = invert(view.T_camera_shoe)
        eye = T_shoe_camera[:3, 3]
        offset = eye - target
        assert np.linalg.norm(offset) == pytest.approx(RIG.distance_m)
        assert np.degrees(np.arcsin(offset[2] / RIG.distance_m)) == pytest.approx(
            RIG.elevations_deg[view.camera_index])
        assert view.turntable_deg == pytest.approx(view.stop * RIG.step_deg)
        # In the shoe frame the camera sits at azimuth (camera azimuth − turntable angle).
        azimuth = np.degrees(np.arctan2(offset[1], offset[0]))
        expected = RIG.azimuths_deg[view.camera_index] - view.turntable_deg
        assert (azimuth - expected + 180) % 360 - 180 == pytest.approx(0, abs=1e-6)


def test_consecutive_stops_turn_the_shoe_by_one_step_about_its_up_axis():
    views = rig_views(RIG)
    for a, b in itertools.pairwise(views):
        if a.camera_index != b.camera_index:
            continue
        # T_camera_shoe(b) = T_camera_shoe(a) · Rz(step): the relative motion is in S.
        relative = invert(a.T_camera_shoe) @ b.T_camera_shoe
        assert np.degrees(rotation_angle(relative[:3, :3])) == pytest.approx(RIG.step_deg)
        np.testing.assert_allclose(relative[:3, 2], [0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(relative[:3, 3], 0, atol=1e-12)


def test_every_camera_looks_at_the_shoe():
    for view in rig_views(RIG):
        uv, z = CAMERA.project(transform_points(view.T_camera_shoe, [[0, 0,
                                                                        RIG.target_height_m]]))
        np.testing.assert_allclose(uv[0], [CAMERA.cx, CAMERA.cy], atol=1e-6)
        origin_uv, _ = CAMERA.project(transform_points(view.T_camera_shoe, np.zeros((1, 3))))
        # The shoe origin (on the turntable, under the look-at point) is near the centre.
        assert np.linalg.norm(origin_uv[0] - [CAMERA.cx, CAMERA.cy]) < 0.15 * CAMERA.height
        assert z[0] == pytest.approx(RIG.distance_m)


@pytest.mark.parametrize("name", ["sneaker_000", "boot_000", "boot_005", "high_heel_002", "scan"])
def test_the_whole_shoe_is_in_view_from_every_rig_view(name):
    shoe = load_shoe("/work/shared/shoes/11pro_SL_TRX_FG") if name == "scan" \
        else resolve_shoe(name)
    vertices = shoe.mesh.vertices
    for view in rig_views(RIG):
        uv, z = CAMERA.project(transform_points(view.T_camera_shoe, vertices))
        assert (z > 0.2).all()
        assert uv[:, 0].min() >= 0 and uv[:, 0].max() <= CAMERA.width - 1, view.stem
        assert uv[:, 1].min() >= 0 and uv[:, 1].max() <= CAMERA.height - 1, view.stem


def test_capture_files_and_manifest_round_trip_to_the_geometry(tmp_path):
    rig = dataclasses.replace(RIG, stops=3, step_deg=120.0)
    shoe = resolve_shoe("oxford_001")
    manifest = capture(shoe, rig, CAMERA, tmp_path, seed=4, progress=False, clean_depth=True)
    assert len(manifest.views) == 9
    loaded = CaptureManifest.load(tmp_path)
    assert loaded.camera == CAMERA and loaded.rig == rig
    assert loaded.shoe_name == "oxford_001" and loaded.seed == 4
    data = json.loads((tmp_path / "manifest.json").read_text())
    assert data["depth_scale_m"] == 0.001 and len(data["views"]) == 9
    for view, original in zip(loaded.views, rig_views(rig), strict=True):
        np.testing.assert_allclose(view.T_camera_shoe, original.T_camera_shoe, atol=1e-12)
        for kind in IMAGE_KINDS:
            assert loaded.image_path(tmp_path, view, kind).is_file()
            assert data["views"][view.index]["images"][kind] == f"{kind}/{view.stem}.png"
        depth = cv2.imread(str(loaded.image_path(tmp_path, view, "depth")), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(loaded.image_path(tmp_path, view, "mask")), cv2.IMREAD_UNCHANGED)
        color = cv2.imread(str(loaded.image_path(tmp_path, view, "color")))
        gray = cv2.imread(str(loaded.image_path(tmp_path, view, "gray")), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and depth.shape == (480, 640)
        assert set(np.unique(mask)) == {0, 255}
        assert color.shape == (480, 640, 3) and gray.shape == (480, 640)
        # The written depth, intrinsics and pose put the masked pixels on the shoe's surface
        # (within the 1 mm depth unit) and nothing below the turntable.
        shoe_px = (mask == 255) & (depth > 0)
        rows, cols = np.nonzero(shoe_px)
        pick = np.random.default_rng(view.index).choice(len(rows), 150, replace=False)
        z = depth[rows[pick], cols[pick]] * loaded.depth_scale_m
        points = loaded.camera.backproject(np.stack([cols[pick], rows[pick]], 1), z)
        points_shoe = transform_points(invert(view.T_camera_shoe), points)
        lo, hi = shoe.mesh.bounds()
        assert (points_shoe >= lo - 0.002).all() and (points_shoe <= hi + 0.002).all()
        dist = closest_distance(points_shoe, shoe.mesh, within=0.003)
        assert dist.max() < 0.003


def test_capture_with_noise_writes_millimetre_depth_with_holes(tmp_path):
    rig = dataclasses.replace(RIG, elevations_deg=(30.0,), azimuths_deg=(0.0,), stops=2)
    manifest = capture(resolve_shoe("pump_000"), rig, CAMERA, tmp_path, seed=1, progress=False)
    depth = cv2.imread(str(manifest.image_path(tmp_path, manifest.views[0], "depth")),
                       cv2.IMREAD_UNCHANGED)
    valid = depth > 0
    assert 0.5 < valid.mean() < 0.999
    # A 0.6 m rig: table and shoe read between a few decimetres and ~1.5 m.
    assert 300 < np.median(depth[valid]) < 1500


def test_rig_config_errors_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match="elevations_deg must be one or more angles"):
        RigConfig(elevations_deg=(95.0,), azimuths_deg=(0.0,))
    with pytest.raises(ConfigError, match="azimuths_deg needs one angle per camera"):
        RigConfig(azimuths_deg=(0.0,))
    with pytest.raises(ConfigError, match="stops must be a positive integer"):
        RigConfig(stops=0)
    with pytest.raises(ConfigError, match=r"unknown keys \['cameras'\]"):
        RigConfig.from_dict({"cameras": 3})
    with pytest.raises(ConfigError, match="does not exist"):
        RigConfig.from_yaml(tmp_path / "nope.yaml")


def test_manifest_errors(tmp_path):
    with pytest.raises(ShoeFormatError, match="no capture manifest"):
        CaptureManifest.load(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ShoeFormatError, match="format is 'other'"):
        CaptureManifest.load(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ShoeFormatError, match="not valid JSON"):
        CaptureManifest.load(tmp_path)


def test_camera_poses_match_the_first_stop():
    poses = camera_poses(RIG)
    views = rig_views(RIG)
    for c, T in enumerate(poses):
        np.testing.assert_allclose(views[c * RIG.stops].T_camera_shoe, T)


def test_capture_verb(tmp_path, capsys):
    code = main(["capture", "--shoe", "loafer_000", "--out", str(tmp_path), "--stops", "2",
                 "--seed", "5", "--json"])
    assert code == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["views"] == 6
    assert "capture loafer_000" in captured.err, "the progress bar goes to stderr"
    assert len(CaptureManifest.load(tmp_path).views) == 6
    assert len(list((tmp_path / "depth").glob("*.png"))) == 6
