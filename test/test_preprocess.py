"""The shared preprocessing: masking, masked area resizing, normalisation, UNet inputs."""

import numpy as np
import pytest
import torch

from ptpnet_core.errors import CameraError
from ptpnet_core.preprocess import (
    DEPTH_DIVISOR_M,
    preprocess,
    preprocess_batch,
    preprocess_unet,
    preprocess_unet_batch,
)

SEEDS = range(12)


def random_frame(rng, shape):
    h, w = shape
    gray = rng.integers(0, 256, shape, dtype=np.uint8)
    depth = rng.uniform(0.3, 1.2, shape).astype(np.float32)
    depth[rng.uniform(size=shape) < 0.1] = 0.0        # missing readings
    depth[rng.uniform(size=shape) < 0.02] = np.nan    # and NaN ones
    yy, xx = np.mgrid[:h, :w]
    mask = np.zeros(shape, dtype=bool)
    for _ in range(int(rng.integers(1, 4))):
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        ry, rx = rng.uniform(0.05, 0.4) * h, rng.uniform(0.05, 0.4) * w
        mask |= ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 < 1
    return gray, depth, mask


def reference(gray, depth, mask, factor):
    """Slow and obvious, for an integer down-sampling factor: loop over output pixels."""
    h, w = gray.shape[0] // factor, gray.shape[1] // factor
    out_g, out_d = np.zeros((h, w)), np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            block = np.s_[i * factor:(i + 1) * factor, j * factor:(j + 1) * factor]
            m = mask[block]
            if m.mean() < 0.5:
                continue
            out_g[i, j] = gray[block][m].mean() / 255.0
            d = depth[block][m]
            d = d[np.isfinite(d) & (d > 0)]
            out_d[i, j] = d.mean() / DEPTH_DIVISOR_M if d.size else 0.0
    return out_g, out_d


@pytest.mark.parametrize("seed", SEEDS)
def test_matches_the_slow_reference(seed):
    rng = np.random.default_rng(seed)
    factor = int(rng.integers(2, 6))
    size = (int(rng.integers(4, 12)), int(rng.integers(4, 12)))
    gray, depth, mask = random_frame(rng, (size[0] * factor, size[1] * factor))
    out = preprocess(gray, depth, mask, size)
    assert out["gray"].shape == (1, *size) and out["gray"].dtype == np.float32
    assert out["depth"].shape == (1, *size) and out["depth"].dtype == np.float32
    ref_g, ref_d = reference(gray, depth, mask, factor)
    np.testing.assert_allclose(out["gray"][0], ref_g, atol=1e-5)
    np.testing.assert_allclose(out["depth"][0], ref_d, atol=1e-5)


def test_a_known_mask_pattern():
    gray = np.full((8, 12), 200, np.uint8)
    depth = np.full((8, 12), 0.6, np.float32)
    mask = np.zeros((8, 12), bool)
    mask[0:4, 0:4] = True      # output (0, 0): fully shoe
    mask[4:6, 4:8] = True      # output (1, 1): half shoe → kept
    mask[4:5, 8:12] = True     # output (1, 2): a quarter → background
    gray[0:2, 0:4] = 100       # half of (0, 0) darker
    depth[4:6, 4:8] = 0.9
    out = preprocess(gray, depth, mask, (2, 3))
    np.testing.assert_allclose(out["gray"][0], [[150 / 255, 0, 0], [0, 200 / 255, 0]],
                               atol=1e-6)
    np.testing.assert_allclose(out["depth"][0], [[0.6, 0, 0], [0, 0.9, 0]], atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_masked_zeros_do_not_smear_into_depth(seed):
    # Any resize, integer or not, up or down: every output depth is a real shoe depth.
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(40, 200)), int(rng.integers(40, 200)))
    size = (int(rng.integers(8, 120)), int(rng.integers(8, 120)))
    _, _, mask = random_frame(rng, shape)
    depth = np.where(rng.uniform(size=shape) < 0.5, np.float32(0.55), np.float32(0.75))
    gray = np.full(shape, 255, np.uint8)
    out = preprocess(gray, depth, mask, size)
    d = out["depth"][0]
    inside = d > 0
    assert (d[inside] >= 0.55 - 1e-6).all() and (d[inside] <= 0.75 + 1e-6).all()
    # Gray and depth are masked alike, and gray inside is exactly full white.
    np.testing.assert_array_equal(out["gray"][0] > 0, inside)
    np.testing.assert_allclose(out["gray"][0][inside], 1.0, atol=1e-6)
    # An output pixel is shoe exactly when at least half of the area it covers is.
    coverage = torch.nn.functional.interpolate(torch.from_numpy(mask[None, None]).float(),
                                               size=size, mode="area")[0, 0].numpy()
    np.testing.assert_array_equal(inside, coverage >= 0.5)


def test_outside_the_mask_the_image_content_is_ignored():
    rng = np.random.default_rng(0)
    gray, depth, mask = random_frame(rng, (60, 80))
    other_gray = np.where(mask, gray, rng.integers(0, 256, gray.shape).astype(np.uint8))
    other_depth = np.where(mask, depth, rng.uniform(0, 3, depth.shape).astype(np.float32))
    a, b = (preprocess(g, d, mask, (30, 40)) for g, d in ((gray, depth),
                                                         (other_gray, other_depth)))
    np.testing.assert_array_equal(a["gray"], b["gray"])
    np.testing.assert_array_equal(a["depth"], b["depth"])


def test_batched_torch_variant_equals_the_single_frame_one_and_leaves_inputs_alone():
    rng = np.random.default_rng(1)
    frames = [random_frame(rng, (48, 64)) for _ in range(3)]
    gray, depth, mask = (np.stack(x) for x in zip(*frames, strict=True))
    copies = [gray.copy(), depth.copy(), mask.copy()]
    batch = preprocess_batch(torch.from_numpy(gray), torch.from_numpy(depth),
                             torch.from_numpy(mask), (20, 30), depth_divisor_m=2.0)
    assert batch["gray"].shape == (3, 1, 20, 30) and batch["depth"].dtype == torch.float32
    for i, (g, d, m) in enumerate(frames):
        single = preprocess(g, d, m, (20, 30), depth_divisor_m=2.0)
        np.testing.assert_allclose(batch["gray"][i].numpy(), single["gray"], atol=1e-7)
        np.testing.assert_allclose(batch["depth"][i].numpy(), single["depth"], atol=1e-7)
    for before, after in zip(copies, (gray, depth, mask), strict=True):
        np.testing.assert_array_equal(before, after)
    # A (B, 1, H, W) layout and float gray in 0..255 give the same result.
    again = preprocess_batch(torch.from_numpy(gray)[:, None].float(),
                             torch.from_numpy(depth)[:, None], torch.from_numpy(mask)[:, None],
                             (20, 30), depth_divisor_m=2.0)
    torch.testing.assert_close(again["gray"], batch["gray"])


def test_normalisation_constants():
    gray = np.full((4, 4), 51, np.uint8)
    depth = np.full((4, 4), 0.8, np.float32)
    mask = np.ones((4, 4), bool)
    out = preprocess(gray, depth, mask, (2, 2), gray_divisor=51.0, depth_divisor_m=0.4)
    np.testing.assert_allclose(out["gray"], 1.0)
    np.testing.assert_allclose(out["depth"], 2.0)


def test_bad_inputs_raise_with_a_message():
    gray = np.zeros((10, 12), np.uint8)
    depth = np.zeros((10, 12), np.float32)
    mask = np.ones((10, 12), bool)
    with pytest.raises(CameraError, match=r"gray image must be a 2-D uint8 .* float64"):
        preprocess(gray.astype(float), depth, mask, (5, 6))
    with pytest.raises(CameraError, match="depth image must be float metres, got dtype uint16"):
        preprocess(gray, depth.astype(np.uint16), mask, (5, 6))
    with pytest.raises(CameraError, match=r"mask shape \(10, 11\) differs"):
        preprocess(gray, depth, mask[:, :11], (5, 6))
    with pytest.raises(CameraError, match="mask must be a 2-D bool"):
        preprocess(gray, depth, mask.astype(np.uint8), (5, 6))
    with pytest.raises(CameraError, match="negative"):
        preprocess(gray, depth - 0.1, mask, (5, 6))
    with pytest.raises(CameraError, match=r"size must be positive"):
        preprocess(gray, depth, mask, (0, 6))
    with pytest.raises(CameraError, match="gray, depth and mask batches differ"):
        preprocess_batch(torch.zeros(2, 10, 12), torch.zeros(2, 10, 12), torch.ones(1, 10, 12),
                         (5, 6))


def test_unet_inputs_and_targets():
    rng = np.random.default_rng(3)
    gray, depth, mask = random_frame(rng, (60, 80))
    out = preprocess_unet(gray, depth, (30, 40), mask=mask)
    assert out["image"].shape == (2, 30, 40) and out["mask"].shape == (1, 30, 40)
    assert set(np.unique(out["mask"])) <= {0.0, 1.0}
    # Gray: plain 2×2 means over everything (no masking for the segmenter).
    np.testing.assert_allclose(out["image"][0],
                               gray.reshape(30, 2, 40, 2).mean((1, 3)) / 255.0, atol=1e-6)
    # Depth: mean of the valid readings in each 2×2 block.
    d = np.where(np.isfinite(depth) & (depth > 0), depth, 0).reshape(30, 2, 40, 2)
    n = (d > 0).sum((1, 3))
    expected = np.where(n > 0, d.sum((1, 3)) / np.maximum(n, 1), 0)
    np.testing.assert_allclose(out["image"][1], expected, atol=1e-6)
    np.testing.assert_array_equal(out["mask"][0], mask.reshape(30, 2, 40, 2).mean((1, 3)) >= 0.5)
    batch = preprocess_unet_batch(torch.from_numpy(gray)[None], torch.from_numpy(depth)[None],
                                  (30, 40))
    np.testing.assert_allclose(batch["image"][0].numpy(), out["image"], atol=1e-7)
    assert "mask" not in batch
