"""Pinhole camera round trips, resizing/cropping and bad intrinsics."""

import numpy as np
import pytest

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import CameraError, ConfigError
from ptpnet_core.paths import config_dir


@pytest.fixture
def camera():
    return PinholeCamera.from_yaml(config_dir() / "camera.yaml")


def test_default_is_the_d435_colour_stream(camera):
    assert (camera.width, camera.height) == (640, 480)
    # The colour sensor is 69 x 42 degrees at 16:9; the 4:3 640x480 mode crops it to ~55 x 43.
    assert 50 < np.degrees(camera.fov_u) < 60
    assert 38 < np.degrees(camera.fov_v) < 48


@pytest.mark.parametrize("seed", range(10))
def test_project_backproject_round_trip(camera, seed):
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-0.3, 0.3, 500), rng.uniform(-0.2, 0.2, 500),
                              rng.uniform(0.2, 2.0, 500)])
    uv, z = camera.project(points)
    np.testing.assert_allclose(camera.backproject(uv, z), points, atol=1e-12)


def test_depth_points_round_trip(camera):
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.4, 1.0, (camera.height, camera.width)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0
    points, pixels = camera.depth_to_points(depth)
    assert len(points) == (depth > 0).sum()
    np.testing.assert_array_equal(camera.points_to_depth(points), depth)
    np.testing.assert_allclose(points[:, 2], depth[pixels[:, 0], pixels[:, 1]])


def test_points_behind_the_camera_do_not_project(camera):
    uv, _ = camera.project(np.array([[0.1, 0.1, -1.0], [0.0, 0.0, 0.0]]))
    assert np.isnan(uv).all()


@pytest.mark.parametrize("size", [(320, 240), (160, 120), (224, 224)])
def test_resize_keeps_rays(camera, size):
    small = camera.resized(*size)
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-0.2, 0.2, 100), rng.uniform(-0.15, 0.15, 100),
                              np.full(100, 0.7)])
    uv, _ = camera.project(points)
    uv_small, _ = small.project(points)
    sx, sy = size[0] / camera.width, size[1] / camera.height
    # Pixel-centre convention: continuous coordinate c maps to (c + 0.5) * s - 0.5.
    np.testing.assert_allclose(uv_small[:, 0], (uv[:, 0] + 0.5) * sx - 0.5, atol=1e-9)
    np.testing.assert_allclose(uv_small[:, 1], (uv[:, 1] + 0.5) * sy - 0.5, atol=1e-9)


def test_crop_shifts_the_principal_point(camera):
    crop = camera.cropped(100, 50, 200, 150)
    point = np.array([[0.05, -0.02, 0.6]])
    np.testing.assert_allclose(crop.project(point)[0], camera.project(point)[0] - [100, 50])
    with pytest.raises(CameraError, match="leaves the 640x480 image"):
        camera.cropped(600, 0, 100, 100)


def test_bad_intrinsics_are_named():
    with pytest.raises(CameraError, match="focal lengths must be > 0"):
        PinholeCamera(640, 480, 0.0, 600, 320, 240)
    with pytest.raises(CameraError, match="width must be a positive integer"):
        PinholeCamera(-1, 480, 600, 600, 320, 240)
    with pytest.raises(ConfigError, match="lack fy, cy"):
        PinholeCamera.from_dict({"width": 640, "height": 480, "fx": 600, "cx": 320})
    with pytest.raises(CameraError, match="depth image is \\(10, 10\\)"):
        PinholeCamera(640, 480, 600, 600, 320, 240).depth_to_points(np.zeros((10, 10)))
