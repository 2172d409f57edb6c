"""The paper's augmentation checked against the renderer: rendered views of a generated shoe are
augmented and compared with rendering the same scene from the augmented camera directly."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ptpnet_core.augment import (
    AugmentConfig,
    SegmentationNoiseConfig,
    ViewAugmentConfig,
    ViewParams,
    apply_view,
    augment_sample,
    draw_view_params,
    image_map,
    roll_trajectory,
    rolled_pose,
    segmentation_noise,
    view_in_bounds,
    warp_image,
)
from ptpnet_core.camera import PinholeCamera
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.expert import goal_pose
from ptpnet_core.render import SceneRenderer, random_scene
from ptpnet_core.rig import RigConfig, rig_views
from ptpnet_core.se3 import make_transform, rot_x, rot_z, transform_points
from ptpnet_core.shoegen import make_shoe

CAMERA = PinholeCamera(640, 480, 615.96, 616.12, 321.53, 240.09).resized(320, 240)
# Rig views spread over the three cameras and the turntable.
VIEW_INDICES = (5, 40, 90, 130, 170, 200)


@pytest.fixture(scope="module")
def world():
    shoe = make_shoe("sneaker", 1)
    rng = np.random.default_rng(7)
    renderer = SceneRenderer(random_scene(shoe, rng, T_W_shoe=np.eye(4)), CAMERA)
    views = rig_views(RigConfig())
    W_S = np.stack([make_transform(rot_z(0.1 * k), [0.02 * k - 0.1, 0.0, 0.2 - 0.01 * k])
                    for k in range(8)] + [goal_pose(shoe)])
    W_S[-1, 2, 3] += 0.2
    W_S[-2] = goal_pose(shoe)
    return {"shoe": shoe, "renderer": renderer, "views": views, "W_S": W_S}


def _sample(world, index: int, noise: bool = True, seed: int = 0) -> dict:
    T_camera_W = world["views"][index].T_camera_shoe
    rng = np.random.default_rng(seed)
    frame = world["renderer"].render(T_camera_W, rng, DepthNoiseModel() if noise else None)
    return {"gray": frame.gray, "depth_m": frame.depth_m, "mask": frame.mask,
            "trajectory": frame.T_camera_shoe @ world["W_S"],
            "T_camera_shoe": frame.T_camera_shoe, "T_camera_W": T_camera_W}


def _silhouette(points_S: np.ndarray, T_camera_shoe: np.ndarray) -> np.ndarray:
    """The shoe's silhouette: its dense cloud projected, the splats' pinholes closed."""
    uv, _ = CAMERA.project(transform_points(T_camera_shoe, points_S))
    px = np.rint(uv).astype(np.int64)
    ok = (px[:, 0] >= 0) & (px[:, 0] < CAMERA.width) & (px[:, 1] >= 0) & \
        (px[:, 1] < CAMERA.height)
    image = np.zeros((CAMERA.height, CAMERA.width), np.uint8)
    image[px[ok, 1], px[ok, 0]] = 1
    return cv2.morphologyEx(image, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean(), rows.mean()])


def _accepted_draws(world, rng, count: int, config: ViewAugmentConfig | None = None):
    """``count`` (sample, params) pairs over the test views whose draw keeps the shoe in view."""
    config = config or ViewAugmentConfig()
    out = []
    k = 0
    while len(out) < count:
        sample = _sample(world, VIEW_INDICES[k % len(VIEW_INDICES)], seed=k)
        k += 1
        params = draw_view_params(rng, config)
        if view_in_bounds(sample, CAMERA, params, config):
            out.append((sample, params))
    return out


def test_identity_returns_the_identical_sample(world):
    sample = _sample(world, 40)
    out = apply_view(sample, CAMERA, ViewParams())
    for key in ("gray", "depth_m", "mask", "trajectory", "T_camera_shoe", "T_camera_W"):
        assert out[key].dtype == sample[key].dtype
        np.testing.assert_array_equal(out[key], sample[key], err_msg=key)
    same, info = augment_sample(sample, CAMERA, AugmentConfig.disabled(), np.random.default_rng())
    assert info.attempts == 0 and info.accepted
    for key in sample:
        np.testing.assert_array_equal(same[key], sample[key])


def test_inputs_are_never_modified(world):
    sample = _sample(world, 130)
    before = {k: v.copy() for k, v in sample.items()}
    config = AugmentConfig(ViewAugmentConfig(), SegmentationNoiseConfig(
        enabled=True, morph_prob=1.0, jitter_prob=1.0, blob_prob=1.0))
    for seed in range(4):
        out, info = augment_sample(sample, CAMERA, config, np.random.default_rng(seed))
        assert info.accepted and info.mask_noise
        assert not np.array_equal(out["mask"], sample["mask"])
    for key, value in before.items():
        np.testing.assert_array_equal(sample[key], value, err_msg=key)


def test_augmented_mask_lies_on_the_projected_point_cloud(world):
    """The shoe's cloud projected with the augmented T_camera_shoe covers the augmented mask.
    What keeps it below 1: sides of the shoe that the moved camera would newly see are not in
    the one view augmented (parallax); a large off-axis Δz loses a strip of a few pixels."""
    shoe = world["shoe"]
    rng = np.random.default_rng(11)
    ious = []
    for sample, params in _accepted_draws(world, rng, 18):
        assert _iou(_silhouette(shoe.points, sample["T_camera_shoe"]), sample["mask"]) > 0.93
        out = apply_view(sample, CAMERA, params)
        np.testing.assert_allclose(out["T_camera_shoe"],
                                   params.T_cprime_camera @ sample["T_camera_shoe"])
        ious.append(_iou(_silhouette(shoe.points, out["T_camera_shoe"]), out["mask"]))
    assert min(ious) >= 0.9, ious
    assert np.median(ious) >= 0.95, ious


def test_trajectory_moves_with_the_image(world):
    """The goal waypoint, projected with the augmented trajectory, keeps its place on the shoe
    the augmented image shows, measured against rendering from C' directly; the paper's gray
    map moves the shoe the same way (a sign error would put it twice the shift away)."""
    rng = np.random.default_rng(12)
    for sample, params in _accepted_draws(world, rng, 10):
        out = apply_view(sample, CAMERA, params)
        T = params.T_cprime_camera
        np.testing.assert_allclose(out["trajectory"], T @ sample["trajectory"], atol=1e-12)
        np.testing.assert_allclose(out["trajectory"], out["T_camera_shoe"] @ world["W_S"],
                                   atol=1e-9)
        truth = world["renderer"].render(T @ sample["T_camera_W"], rng).mask
        goal_px, _ = CAMERA.project(out["trajectory"][-2, :3, 3][None])
        offset_augmented = goal_px[0] - _centroid(out["mask"])
        offset_true = goal_px[0] - _centroid(truth)
        assert np.linalg.norm(offset_augmented - offset_true) < 2.5
        gray_mask = warp_image(sample["mask"], image_map(CAMERA, params,
                                                         sample["T_camera_shoe"]), nearest=True)
        assert np.linalg.norm(_centroid(gray_mask) - _centroid(truth)) < 6.0


@pytest.mark.parametrize(("params", "moves"), [
    (ViewParams(theta=0.2), (0.0, -1.0)),   # Rx(+θ): the shoe goes up the image
    (ViewParams(phi=0.2), (1.0, 0.0)),      # Ry(+φ): it goes right
])
def test_shift_signs_follow_the_reprojected_depth(world, params, moves):
    sample = _sample(world, 90, noise=False)
    pixel_map = image_map(CAMERA, params, sample["T_camera_shoe"])
    gray_shoe = _centroid(warp_image(sample["mask"], pixel_map, nearest=True))
    depth_shoe = _centroid(apply_view(sample, CAMERA, params)["mask"])
    before = _centroid(sample["mask"])
    assert np.dot(gray_shoe - before, moves) > 50
    assert np.linalg.norm(gray_shoe - depth_shoe) < 4.0


def test_reprojected_depth_matches_rendering_from_the_new_camera(world):
    rng = np.random.default_rng(13)
    config = ViewAugmentConfig()
    checked = 0
    for index in VIEW_INDICES:
        sample = _sample(world, index, noise=False)
        params = draw_view_params(rng, config)
        if not view_in_bounds(sample, CAMERA, params, config):
            continue
        out = apply_view(sample, CAMERA, params)
        truth = world["renderer"].render(params.T_cprime_camera @ sample["T_camera_W"], rng)
        both = truth.mask & (out["depth_m"] > 0)
        assert both.sum() >= 0.9 * truth.mask.sum()
        error = np.abs(out["depth_m"][both] - truth.depth_clean_m[both])
        assert np.median(error) < 0.002
        assert np.percentile(error, 90) < 0.01
        checked += 1
    assert checked >= 3


def test_bounds_keep_the_shoe_in_view(world):
    shoe = world["shoe"]
    config = AugmentConfig()
    accepted = 0
    for seed in range(40):
        sample = _sample(world, VIEW_INDICES[seed % len(VIEW_INDICES)], seed=seed)
        out, info = augment_sample(sample, CAMERA, config, np.random.default_rng(seed))
        assert 1 <= info.attempts <= config.view.max_attempts
        if not info.accepted:
            continue
        accepted += 1
        uv, _ = CAMERA.project(transform_points(out["T_camera_shoe"], shoe.points))
        assert uv.min() >= -0.5 and uv[:, 0].max() <= CAMERA.width - 0.5
        assert uv[:, 1].max() <= CAMERA.height - 0.5
        assert 0.4 <= out["T_camera_shoe"][2, 3] <= 1.0
    assert accepted >= 36


def test_a_negative_margin_lets_the_shoe_leave_the_image(world):
    # The UNet fine-tune's setting: some accepted views cut the shoe at the border, none by
    # more than the margin allows.
    from dataclasses import replace as dc_replace

    base = AugmentConfig()
    config = dc_replace(base, view=dc_replace(base.view, margin_px=-40.0, max_phi_deg=30.0))
    cut = 0
    for seed in range(30):
        sample = _sample(world, VIEW_INDICES[seed % len(VIEW_INDICES)], seed=seed)
        out, info = augment_sample(sample, CAMERA, config, np.random.default_rng(seed))
        if not info.accepted:
            continue
        uv, _ = CAMERA.project(transform_points(out["T_camera_shoe"], world["shoe"].points))
        assert uv.min() >= -41 and uv[:, 0].max() <= CAMERA.width + 40
        assert uv[:, 1].max() <= CAMERA.height + 40
        cut += bool(uv.min() < -0.5 or uv[:, 0].max() > CAMERA.width - 0.5
                    or uv[:, 1].max() > CAMERA.height - 0.5)
    assert cut >= 3, cut


def test_no_acceptable_draw_leaves_the_sample_unchanged(world):
    sample = _sample(world, 40)
    config = AugmentConfig(ViewAugmentConfig(z_min_m=2.0, z_max_m=3.0, max_attempts=5),
                           SegmentationNoiseConfig())
    out, info = augment_sample(sample, CAMERA, config, np.random.default_rng(0))
    assert not info.accepted and info.attempts == 5
    for key in sample:
        np.testing.assert_array_equal(out[key], sample[key])


def test_segmentation_noise_properties():
    import cv2 as cv

    mask = np.zeros((120, 160), bool)
    cv.ellipse(mask.view(np.uint8), (80, 60), (40, 22), 15, 0, 360, 1, -1)
    only = {"morph_prob": 0.0, "jitter_prob": 0.0, "blob_prob": 0.0}
    for seed in range(10):
        morph = segmentation_noise(mask, SegmentationNoiseConfig(
            enabled=True, **{**only, "morph_prob": 1.0}, max_morph_px=3),
            np.random.default_rng(seed))
        outer = cv.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        inner = cv.erode(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        assert (inner <= morph).all() and (morph <= outer).all() and (morph != mask).any()
        jitter = segmentation_noise(mask, SegmentationNoiseConfig(
            enabled=True, **{**only, "jitter_prob": 1.0}, jitter_px=3.0),
            np.random.default_rng(seed))
        changed = jitter != mask
        band = cv.dilate(mask.astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool) & \
            ~cv.erode(mask.astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool)
        assert changed.any() and (changed <= band).all()
        blobs = segmentation_noise(mask, SegmentationNoiseConfig(
            enabled=True, **{**only, "blob_prob": 1.0}), np.random.default_rng(seed))
        assert (blobs <= mask).all() and blobs.sum() < mask.sum()
        again = segmentation_noise(mask, SegmentationNoiseConfig(
            enabled=True, **{**only, "blob_prob": 1.0}), np.random.default_rng(seed))
        np.testing.assert_array_equal(blobs, again)


def test_rolled_pose_rests_on_the_table_and_lift_stays_vertical(world):
    shoe = world["shoe"]
    rng = np.random.default_rng(3)
    for roll in rng.uniform(-np.radians(35), np.radians(35), 8):
        T = rolled_pose(shoe.mesh.vertices, roll)
        np.testing.assert_allclose(T[:3, :3], rot_x(roll))
        z = transform_points(T, shoe.mesh.vertices)[:, 2]
        assert abs(z.min()) < 1e-12
        W = roll_trajectory(world["W_S"], T, 0.2)
        np.testing.assert_allclose(W[:-1], T @ world["W_S"][:-1])
        np.testing.assert_allclose(W[-1, :3, :3], W[-2, :3, :3])
        np.testing.assert_allclose(W[-1, :3, 3] - W[-2, :3, 3], [0.0, 0.0, 0.2], atol=1e-12)
    with pytest.raises(GeometryError, match="N > 0"):
        rolled_pose(np.empty((0, 3)), 0.1)


def test_config_is_validated_with_named_fields(tmp_path):
    with pytest.raises(ConfigError, match="image_model"):
        ViewAugmentConfig(image_model="warp")
    with pytest.raises(ConfigError, match="z_max_m"):
        ViewAugmentConfig(z_min_m=0.8, z_max_m=0.5)
    with pytest.raises(ConfigError, match="max_theta_deg"):
        ViewAugmentConfig(max_theta_deg=90)
    with pytest.raises(ConfigError, match="unknown keys"):
        AugmentConfig.from_dict({"view": {"max_roll": 3}})
    with pytest.raises(ConfigError, match="blob_radius_px"):
        SegmentationNoiseConfig(blob_radius_px=(5.0,))
    path = tmp_path / "a.yaml"
    path.write_text("view: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        AugmentConfig.from_yaml(path)
    shipped = AugmentConfig.from_yaml()
    assert shipped.view.enabled and not shipped.segmentation.enabled
    assert shipped.view.image_model == "paper"
    assert AugmentConfig.from_dict(shipped.to_dict()) == shipped


def test_homography_model_tracks_the_render_better(world):
    """The option beyond the paper: the rotation's exact image instead of a shift."""
    rng = np.random.default_rng(14)
    paper, homography = [], []
    for sample, params in _accepted_draws(world, rng, 10):
        truth = world["renderer"].render(params.T_cprime_camera @ sample["T_camera_W"], rng).mask
        for model, scores in (("paper", paper), ("homography", homography)):
            pixel_map = image_map(CAMERA, params, sample["T_camera_shoe"], model)
            scores.append(_iou(truth, warp_image(sample["mask"], pixel_map, nearest=True)))
    assert np.median(homography) > np.median(paper)
    assert np.median(homography) > 0.88
