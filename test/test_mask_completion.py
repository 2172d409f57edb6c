"""Depth-guided mask completion (ptpnet_core.mask_completion): a table seen from above at an
angle, a shoe-sized block and a distractor on it, and UNet logits that lose or mistake parts."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
import yaml

from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.mask_completion import CompletionConfig, complete_mask, fit_table_plane
from ptpnet_core.paths import config_dir

W, H = 320, 240
K = np.array([[280.0, 0.0, 160.0], [0.0, 280.0, 120.0], [0.0, 0.0, 1.0]])
# The table z = 0 seen by a camera 0.6 m above it, looking down 55° from the horizontal.
TILT = np.radians(55.0)
CAM_HEIGHT = 0.6


def _rays() -> np.ndarray:
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)


def _world_from_camera() -> tuple[np.ndarray, np.ndarray]:
    """R (camera → world, world z up) and the camera centre."""
    # Camera axes in the world: x right = world x; z forward tilted down; y down.
    z = np.array([0.0, np.cos(TILT), -np.sin(TILT)])
    x = np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1), np.array([0.0, 0.0, CAM_HEIGHT])


def scene(boxes: list[tuple[float, float, float, float, float]], sigma: float = 0.004,
          seed: int = 0) -> tuple[np.ndarray, list[np.ndarray]]:
    """Depth (H, W) of the table with axis-aligned boxes (x0, x1, y0, y1, top) standing on it,
    by ray casting, D435-like noise of ``sigma`` added; and each box's true pixel mask."""
    R, c = _world_from_camera()
    d = _rays() @ R.T  # ray directions in the world (for z = 1 in the camera)
    t_table = np.where(d[..., 2] < 0, -c[2] / np.minimum(d[..., 2], -1e-9), np.inf)
    depth = t_table.copy()
    owners = np.full((H, W), -1)
    for k, (x0, x1, y0, y1, top) in enumerate(boxes):
        lo, hi = np.array([x0, y0, 0.0]), np.array([x1, y1, top])
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (lo - c) / d
            t1 = (hi - c) / d
        near = np.nanmax(np.minimum(t0, t1), axis=-1)
        far = np.nanmin(np.maximum(t0, t1), axis=-1)
        hit = (near <= far) & (near > 0) & (near < depth)
        depth[hit] = near[hit]
        owners[hit] = k
    rng = np.random.default_rng(seed)
    noisy = depth + rng.normal(0.0, sigma, depth.shape)
    noisy[~np.isfinite(depth)] = 0.0
    return noisy.astype(np.float32), [owners == k for k in range(len(boxes))]


SHOE = (-0.05, 0.05, 0.50, 0.75, 0.09)        # 10 × 25 cm, 9 cm tall, ~0.75 m away
DISTRACTOR = (0.12, 0.20, 0.55, 0.63, 0.12)
SHOE_FAR = (-0.05, 0.05, 0.80, 0.92, 0.06)    # a block beyond the ring, apart from it


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def logits_of(mask: np.ndarray, inside: float = 6.0, outside: float = -6.0) -> np.ndarray:
    return np.where(mask, inside, outside).astype(np.float32)


def test_a_shoe_the_unet_mostly_lost_gets_its_outline_back():
    depth, (shoe, distractor) = scene([SHOE, DISTRACTOR])
    rows = np.nonzero(shoe.any(axis=1))[0]
    seen = shoe.copy()
    seen[rows[0] + (rows[-1] - rows[0]) // 4:] = False  # the UNet keeps the top quarter only
    assert iou(seen, shoe) < 0.4
    result = complete_mask(logits_of(seen), depth, K, CompletionConfig())
    assert result.applied and result.replaced
    # All but the band below min_height_m; a little of the filter's blur around it.
    assert (result.mask & shoe).sum() > 0.95 * shoe.sum()
    assert iou(result.mask, shoe) > 0.8
    assert not (result.mask & distractor).any()
    np.testing.assert_array_equal(result.unet_mask, seen)
    # The plane found is the table: the camera 0.6 m above it.
    assert result.plane[3] == pytest.approx(CAM_HEIGHT, abs=0.01)


def test_a_good_unet_mask_keeps_its_outline_and_loses_a_false_blob():
    depth, (shoe, distractor) = scene([SHOE, DISTRACTOR])
    # The UNet's own outline (one pixel short all round), a hole inside it and a false
    # positive on the distractor.
    from scipy import ndimage

    unet = ndimage.binary_erosion(shoe)
    centre = np.argwhere(shoe).mean(axis=0).astype(int)
    unet[centre[0] - 4:centre[0] + 4, centre[1] - 4:centre[1] + 4] = False
    unet |= ndimage.binary_erosion(distractor, iterations=6)
    result = complete_mask(logits_of(unet), depth, K, CompletionConfig())
    assert result.applied and not result.replaced
    assert not (result.mask & distractor).any()
    assert result.mask[centre[0] - 4:centre[0] + 4, centre[1] - 4:centre[1] + 4].all()
    # Where the UNet had it right, its outline stands: every pixel it kept on the shoe stays.
    assert (result.mask >= (unet & shoe)).all()
    assert iou(result.mask, shoe) > iou(unet, shoe)


def test_the_table_seen_through_the_shoe_stays_out_but_speckle_is_filled():
    """A collar seen from above encloses the table (where the hook goes): that hole in the
    blob is no shoe. A patch inside the shoe without depth readings is."""
    from scipy import ndimage

    x0, x1, y0, y1, wall, top = -0.06, 0.06, 0.50, 0.72, 0.015, 0.04
    walls = [(x0, x1, y0, y0 + wall, top), (x0, x1, y1 - wall, y1, top),
             (x0, x0 + wall, y0, y1, top), (x1 - wall, x1, y0, y1, top)]
    depth, masks = scene([*walls, SHOE_FAR])
    ring = np.logical_or.reduce(masks[:4])
    gap = ndimage.binary_fill_holes(ring) & ~ring
    assert gap.sum() > 200, "the scene must show the table inside the ring"
    block = masks[4]
    # No reading on a 7 x 7 patch of the far block (a dark insole, say), nor from the UNet.
    r, c = np.argwhere(ndimage.binary_erosion(block, iterations=6)).mean(axis=0).astype(int)
    patch = (slice(r - 3, r + 4), slice(c - 3, c + 4))
    depth[patch] = 0.0
    shoe = ring | block
    unet = ndimage.binary_erosion(ring) | ndimage.binary_erosion(block)
    unet[patch] = False
    config = CompletionConfig(component_fraction=0.0)
    result = complete_mask(logits_of(unet), depth, K, config)
    assert result.applied and not result.replaced
    assert not (result.mask & ndimage.binary_erosion(gap, iterations=2)).any()
    assert result.mask[patch].all()
    assert iou(result.mask, shoe) > iou(unet, shoe)
    # Every hole filled, as before 12-19: the table inside the ring became shoe.
    filled = complete_mask(logits_of(unet), depth, K, replace(config, table_hole_fraction=1.01))
    assert (filled.mask & gap).sum() > 0.5 * gap.sum()


def test_no_unet_evidence_leaves_an_empty_mask_empty():
    depth, _ = scene([SHOE, DISTRACTOR])
    result = complete_mask(np.full((H, W), -8.0, np.float32), depth, K, CompletionConfig())
    assert not result.applied and not result.mask.any()
    assert "sees no shoe" in result.reason


def test_disabled_no_table_or_no_depth_change_nothing():
    depth, (shoe,) = scene([SHOE])
    seen = shoe.copy()
    seen[::2] = False
    logits = logits_of(seen)
    for depth_in, config, why in (
            (depth, CompletionConfig(enabled=False), "disabled"),
            (np.zeros_like(depth), CompletionConfig(), "no depth readings"),
            (np.full_like(depth, np.nan), CompletionConfig(), "no depth readings"),
            # Readings scattered over a metre in depth: no plane holds 30 % of them.
            (np.random.default_rng(1).uniform(0.3, 1.3, depth.shape).astype(np.float32),
             CompletionConfig(), "no table plane")):
        result = complete_mask(logits, depth_in, K, config)
        assert not result.applied, why
        np.testing.assert_array_equal(result.mask, seen)
        assert why in result.reason


def test_an_object_too_big_for_a_shoe_is_not_taken_for_one():
    # A slab 5 cm high filling most of the view (a plane fitted to the floor under a table
    # looks like this): the UNet's few pixels on it are not completed to the whole slab.
    depth, (slab,) = scene([(-0.4, 0.4, 0.4, 1.2, 0.05)])
    assert 0.4 < slab.mean() < 0.5  # the floor still holds most readings
    seen = np.zeros_like(slab)
    rows = np.nonzero(slab.any(axis=1))[0]
    seen[rows[0] + 20:rows[0] + 40, 140:180] = True
    result = complete_mask(logits_of(seen), depth, K,
                           replace(CompletionConfig(), min_table_fraction=0.05))
    assert not result.applied and "not a shoe on the table" in result.reason
    np.testing.assert_array_equal(result.mask, seen)


def test_the_same_frame_gives_the_same_mask():
    depth, (shoe, _) = scene([SHOE, DISTRACTOR])
    logits = logits_of(shoe & (np.arange(W)[None, :] < 160))
    a = complete_mask(logits, depth, K, CompletionConfig())
    b = complete_mask(logits, depth, K, CompletionConfig())
    np.testing.assert_array_equal(a.mask, b.mask)


def test_plane_fit_recovers_a_noisy_plane_among_outliers():
    rng = np.random.default_rng(2)
    xy = rng.uniform(-0.5, 0.5, (800, 2))
    normal = np.array([0.0, -0.8, -0.6])
    # n·p + d = 0 with d = 0.7 (the camera 0.7 m from the plane).
    z = (-0.7 - normal[0] * xy[:, 0] - normal[1] * xy[:, 1]) / normal[2]
    points = np.column_stack([xy, z]) + rng.normal(0, 0.002, (800, 3))
    points = np.vstack([points, rng.uniform(-0.5, 1.5, (200, 3))])
    plane, fraction = fit_table_plane(points, CompletionConfig(), rng)
    assert abs(abs(plane[:3] @ normal) - 1.0) < 1e-3
    assert plane[3] == pytest.approx(0.7, abs=0.005)
    assert 0.75 < fraction < 0.85
    assert fit_table_plane(points[:2], CompletionConfig(), rng) is None


def test_bad_inputs_are_named():
    depth, (shoe,) = scene([SHOE])
    logits = logits_of(shoe)
    with pytest.raises(GeometryError, match=r"one \(H, W\) size"):
        complete_mask(logits[:, :-1], depth, K, CompletionConfig())
    bad = logits.copy()
    bad[0, 0] = np.nan
    with pytest.raises(GeometryError, match="NaN or inf"):
        complete_mask(bad, depth, K, CompletionConfig())
    with pytest.raises(GeometryError, match="intrinsic matrix"):
        complete_mask(logits, depth, np.zeros((3, 3)), CompletionConfig())
    # inf depth counts as no reading, as 0 and NaN do.
    with_inf = depth.copy()
    with_inf[:40] = np.inf
    assert complete_mask(logits, with_inf, K, CompletionConfig()).applied


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"completion\.near_px must be an integer"):
        CompletionConfig(near_px=1.5)
    with pytest.raises(ConfigError, match=r"completion\.min_height_m must be in"):
        CompletionConfig(min_height_m=-0.01)
    with pytest.raises(ConfigError, match="must exceed min_height_m"):
        CompletionConfig(min_height_m=0.1, max_height_m=0.05)
    with pytest.raises(ConfigError, match="true or false"):
        CompletionConfig(enabled="yes")
    with pytest.raises(ConfigError, match="unknown keys"):
        CompletionConfig.from_dict({"min_height": 0.01})
    assert CompletionConfig.from_dict(None) == CompletionConfig()


def test_the_cell_and_the_evaluation_complete_masks_alike():
    evaluation = yaml.safe_load((config_dir() / "eval.yaml").read_text())["completion"]
    cell = yaml.safe_load((config_dir() / "segmentation.yaml").read_text())
    cell = cell["segmentation"]["ros__parameters"]["completion"]
    assert evaluation == cell
    assert CompletionConfig.from_dict(evaluation) == replace(CompletionConfig(), **evaluation)
    assert asdict(CompletionConfig.from_dict(evaluation)) == asdict(CompletionConfig())


def test_the_morphology_is_scipys_with_the_eight_neighbourhood():
    # The completion's own dilation, erosion and opening must mark exactly the pixels scipy's
    # binary morphology with the 3x3 structure and `iterations` does, at the image border too.
    from scipy import ndimage

    from ptpnet_core.mask_completion import _EIGHT, _dilate, _erode, _open

    rng = np.random.default_rng(5)
    for _ in range(200):
        h, w = rng.integers(1, 40, 2)
        mask = rng.random((h, w)) < rng.uniform(0.1, 0.9)
        px = int(rng.integers(1, 6))
        np.testing.assert_array_equal(_dilate(mask, px),
                                      ndimage.binary_dilation(mask, _EIGHT, iterations=px))
        for border in (True, False):
            np.testing.assert_array_equal(
                _erode(mask, px, border),
                ndimage.binary_erosion(mask, _EIGHT, iterations=px, border_value=int(border)))
        np.testing.assert_array_equal(_open(mask), ndimage.binary_opening(mask, _EIGHT))
