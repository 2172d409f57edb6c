"""The shoe-centred input (``input_mode: shoe_crop``): the anchor, the metric crop, relative
depth, the anchored network and the predictor's need for K."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import CameraError, ConfigError
from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig, prepare_inputs
from ptpnet_core.predictor import InferenceError, TrajectoryPredictor
from ptpnet_core.preprocess import preprocess_batch, preprocess_crop, shoe_anchor

CAMERA = PinholeCamera(640, 480, 615.0, 615.0, 319.5, 239.5)


def box_frame(center_m, side_m: float, camera: PinholeCamera = CAMERA, tilt: float = 0.0):
    """A fronto-parallel square of ``side_m`` centred at ``center_m`` (camera frame), depth
    ``z + tilt·x_offset`` across it; background: a far table that is not shoe."""
    cx, cy, cz = center_m
    rays = camera.pixel_rays()
    depth = np.full((camera.height, camera.width), 1.5, dtype=np.float32)
    x, y = rays[..., 0] * cz, rays[..., 1] * cz
    mask = (np.abs(x - cx) <= side_m / 2) & (np.abs(y - cy) <= side_m / 2)
    depth[mask] = (cz + tilt * (x - cx))[mask]
    gray = np.where(mask, 200, 40).astype(np.uint8)
    return gray, depth, mask


def test_the_anchor_is_the_shoe_points_median():
    _, depth, mask = box_frame((0.05, -0.03, 0.7), 0.2)
    a = shoe_anchor(torch.from_numpy(depth)[None, None], torch.from_numpy(mask)[None, None],
                    torch.from_numpy(CAMERA.K)[None])[0].numpy()
    np.testing.assert_allclose(a, [0.05, -0.03, 0.7], atol=1.5e-3)
    # A few table pixels wrongly in the mask do not move a median.
    bad = mask.copy()
    bad[:5, :40] = True
    b = shoe_anchor(torch.from_numpy(depth)[None, None], torch.from_numpy(bad)[None, None],
                    torch.from_numpy(CAMERA.K)[None])[0].numpy()
    np.testing.assert_allclose(b, a, atol=2e-3)


@pytest.mark.parametrize("center", [(0.0, 0.0, 0.5), (0.12, 0.08, 0.5), (-0.15, 0.1, 0.9),
                                    (0.2, -0.12, 0.95)])
def test_the_crop_shows_the_shoe_at_one_size_wherever_it_stands(center):
    # 0.18 m of a 0.36 m crop is half its side: a quarter of the 96x96 input, at any place and
    # distance, and in the middle.
    config = PtPNetConfig.compact_crop()
    gray, depth, mask = box_frame(center, 0.18)
    x = preprocess_crop(gray, depth, mask, CAMERA.K, config.input_size, config.crop_m,
                        config.depth_range_m)
    shoe = x["gray"][0] > 0
    assert shoe.mean() == pytest.approx(0.25, abs=0.02)
    rows, cols = np.nonzero(shoe)
    assert rows.mean() == pytest.approx(47.5, abs=1.0) and cols.mean() == pytest.approx(47.5,
                                                                                     abs=1.0)
    np.testing.assert_allclose(x["anchor"], center, atol=2e-3)
    # Depth is relative to the anchor: a flat shoe reads 1 everywhere, the background 0.
    np.testing.assert_allclose(x["depth"][0][shoe], 1.0, atol=1e-4)
    assert (x["depth"][0][~shoe] == 0).all()


def test_relative_depth_scale_and_resolution_independence():
    config = PtPNetConfig.compact_crop()
    # Depth grows by 0.5 m per metre of x: across the 0.18 m square, +-0.045 m = +-0.18 input.
    gray, depth, mask = box_frame((0.0, 0.0, 0.7), 0.18, tilt=0.5)
    x = preprocess_crop(gray, depth, mask, CAMERA.K, config.input_size, config.crop_m,
                        config.depth_range_m)
    d = x["depth"][0]
    values = d[d > 0]
    assert values.min() == pytest.approx(1 - 0.045 / config.depth_range_m, abs=0.02)
    assert values.max() == pytest.approx(1 + 0.045 / config.depth_range_m, abs=0.02)
    # The same scene at half the resolution (the dataset's 320x240) gives the same input.
    half = CAMERA.resized(320, 240)
    g2, d2, m2 = box_frame((0.0, 0.0, 0.7), 0.18, camera=half, tilt=0.5)
    y = preprocess_crop(g2, d2, m2, half.K, config.input_size, config.crop_m,
                        config.depth_range_m)
    assert np.abs(y["depth"] - x["depth"]).mean() < 0.02
    assert ((y["gray"] > 0) != (x["gray"] > 0)).mean() < 0.03


def test_a_shoe_at_the_image_border_is_padded_not_refused():
    config = PtPNetConfig.compact_crop()
    gray, depth, mask = box_frame((0.0, 0.0, 0.6), 0.18)
    # Cut the frame so that the shoe touches the left border.
    u0 = int(np.nonzero(mask.any(axis=0))[0][0]) + 20
    cam = CAMERA.cropped(u0, 0, CAMERA.width - u0, CAMERA.height)
    g, d, m = (np.ascontiguousarray(a[:, u0:]) for a in (gray, depth, mask))
    x = preprocess_crop(g, d, m, cam.K, config.input_size, config.crop_m, config.depth_range_m)
    assert x["gray"].shape == (1, 96, 96) and 0 < (x["gray"] > 0).mean() < 0.25


@pytest.mark.parametrize("center", [(0.0, 0.0, 0.6), (0.2, -0.13, 0.8)])
def test_the_crop_reads_only_the_shoe_and_its_crop_but_as_the_whole_frame(center):
    # The inputs are built from the mask's bounding box and the crop alone (the rest of the
    # frame is neither cleaned nor converted): moving the frame inside a larger one, with K's
    # centre moved along, and putting NaN / inf readings and gray clutter outside the crop
    # changes nothing, the shoe at the image border (its crop padded) included.
    config = PtPNetConfig.compact_crop()
    gray, depth, mask = box_frame(center, 0.16)
    args = (config.input_size, config.crop_m, config.depth_range_m)
    x = preprocess_crop(gray, depth, mask, CAMERA.K, *args)
    pad_v, pad_u = 37, 61
    big = PinholeCamera(CAMERA.width + 2 * pad_u, CAMERA.height + 2 * pad_v, CAMERA.fx,
                        CAMERA.fy, CAMERA.cx + pad_u, CAMERA.cy + pad_v)
    g2 = np.full((big.height, big.width), 90, dtype=np.uint8)
    d2 = np.full((big.height, big.width), np.nan, dtype=np.float32)
    d2[::7, ::5] = np.inf
    m2 = np.zeros((big.height, big.width), dtype=bool)
    inner = (slice(pad_v, pad_v + CAMERA.height), slice(pad_u, pad_u + CAMERA.width))
    g2[inner], d2[inner], m2[inner] = gray, depth, mask
    y = preprocess_crop(g2, d2, m2, big.K, *args)
    np.testing.assert_allclose(y["anchor"], x["anchor"], atol=1e-6)
    for key in ("gray", "depth"):
        np.testing.assert_allclose(y[key], x[key], atol=1e-5)
    assert (x["depth"] > 0).mean() > 0.1


def test_crop_errors_name_the_problem():
    config = PtPNetConfig.compact_crop()
    gray, depth, mask = box_frame((0.0, 0.0, 0.6), 0.18)
    args = (config.input_size, config.crop_m, config.depth_range_m)
    with pytest.raises(CameraError, match="no pixel with a depth reading"):
        preprocess_crop(gray, np.where(mask, 0, depth).astype(np.float32), mask, CAMERA.K, *args)
    with pytest.raises(CameraError, match=r"K must be a \(3, 3\) intrinsic matrix"):
        preprocess_crop(gray, depth, mask, np.eye(4), *args)
    bad_k = CAMERA.K.copy()
    bad_k[0, 0] = 0
    with pytest.raises(CameraError, match="positive focal lengths"):
        preprocess_crop(gray, depth, mask, bad_k, *args)
    with pytest.raises(ConfigError, match="needs the camera intrinsics K"):
        prepare_inputs(config, torch.from_numpy(gray)[None], torch.from_numpy(depth)[None],
                       torch.from_numpy(mask)[None])


def test_full_mode_is_the_papers_preprocessing_unchanged():
    config = PtPNetConfig.compact()
    gray, depth, mask = box_frame((0.05, 0.0, 0.7), 0.2)
    g, d, m = (torch.from_numpy(a)[None] for a in (gray, depth, mask))
    x = prepare_inputs(config, g, d, m, torch.from_numpy(CAMERA.K))
    y = preprocess_batch(g, d, m, config.input_size)
    assert set(x) == {"gray", "depth"}
    for k in x:
        assert torch.equal(x[k], y[k])


def test_config_round_trip_and_old_checkpoint_configs():
    crop = PtPNetConfig.compact_crop()
    assert crop.anchored and crop.input_mode == "shoe_crop"
    assert PtPNetConfig.from_dict(crop.to_dict()) == crop
    # A config written before input_mode existed is the paper's full-frame model.
    old = {k: v for k, v in PtPNetConfig.compact().to_dict().items()
           if k not in ("input_mode", "crop_m", "depth_range_m")}
    assert not PtPNetConfig.from_dict(old).anchored
    with pytest.raises(ConfigError, match=r"input_mode must be one of \['full', 'shoe_crop'\]"):
        PtPNetConfig.compact(input_mode="crop")
    with pytest.raises(ConfigError, match="crop_m must be a positive finite number"):
        PtPNetConfig.compact_crop(crop_m=0.0)


def test_anchored_network_positions_follow_the_anchor():
    torch.manual_seed(0)
    model = PtPNet(PtPNetConfig.compact_crop(features=8, hidden=(16,))).eval()
    gray, depth = torch.rand(2, 1, 96, 96), torch.rand(2, 1, 96, 96)
    anchor = torch.tensor([[0.1, -0.05, 0.7], [0.1, -0.05, 0.7]])
    with torch.no_grad():
        out = model(gray, depth, anchor).view(2, 9, 12)
        # Zero the head's view of the anchor: then the output moves with it exactly.
        model.head[0].weight[:, -3:] = 0
        a = model(gray, depth, anchor).view(2, 9, 12)
        b = model(gray, depth, anchor + torch.tensor([0.2, 0.1, 0.3])).view(2, 9, 12)
    assert out.shape == (2, 9, 12)
    torch.testing.assert_close(b[..., :3] - a[..., :3],
                               torch.tensor([0.2, 0.1, 0.3]).expand(2, 9, 3))
    torch.testing.assert_close(b[..., 3:], a[..., 3:])
    with pytest.raises(ConfigError, match=r"needs an anchor of shape \(2, 3\)"):
        model(gray, depth)


def test_predictor_needs_k_for_an_anchored_model():
    torch.manual_seed(0)
    predictor = TrajectoryPredictor(PtPNet(PtPNetConfig.compact_crop(features=8, hidden=(16,))))
    gray, depth, mask = box_frame((0.05, 0.02, 0.7), 0.2)
    with pytest.raises(InferenceError, match="needs the camera intrinsics K"):
        predictor.predict(gray, depth, mask)
    with pytest.raises(InferenceError, match="K must be a finite"):
        predictor.predict(gray, depth, mask, np.full((3, 3), np.nan))
    with pytest.raises(InferenceError, match="no pixel with a depth reading"):
        predictor.predict(gray, np.where(mask, 0, depth).astype(np.float32), mask, CAMERA.K)
    T = predictor.predict(gray, depth, mask, CAMERA.K)
    assert T.shape == (9, 4, 4)
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-9)
    # Untrained, the head is near zero: the waypoints sit near the anchor, not the camera.
    assert np.linalg.norm(T[:, :3, 3] - [0.05, 0.02, 0.7], axis=1).max() < 0.5


def test_the_frozen_network_answers_as_the_eager_one():
    # On the CPU a single frame runs through a TorchScript-frozen copy of the network; it must
    # give the eager network's trajectory, and a batch (not traced) runs eagerly.
    torch.manual_seed(4)
    model = PtPNet(PtPNetConfig.compact_crop(features=8, hidden=(16,)))
    frozen = TrajectoryPredictor(model)
    assert frozen._run.frozen is not None
    eager = TrajectoryPredictor(PtPNet(model.config), freeze=False)
    eager.model.load_state_dict(model.state_dict())
    assert eager._run.frozen is None
    gray, depth, mask = box_frame((0.05, 0.02, 0.7), 0.2)
    np.testing.assert_allclose(frozen.predict(gray, depth, mask, CAMERA.K),
                               eager.predict(gray, depth, mask, CAMERA.K), atol=1e-6)
    x = prepare_inputs(model.config, torch.from_numpy(np.stack([gray, gray])),
                       torch.from_numpy(np.stack([depth, depth])),
                       torch.from_numpy(np.stack([mask, mask])), torch.from_numpy(CAMERA.K))
    np.testing.assert_allclose(frozen.predict_preprocessed(x["gray"], x["depth"], x["anchor"]),
                               eager.predict_preprocessed(x["gray"], x["depth"], x["anchor"]),
                               atol=1e-6)


def test_read_only_frames_go_through_without_a_torch_warning(tmp_path):
    # A ROS node's images are read-only views of the message buffer. torch cannot view those
    # and warns once per process ("not writable ... undefined behavior") at the first frame;
    # the predictors copy such arrays instead. Checked in a fresh interpreter, where the
    # warning has not been used up, with warnings as errors.
    script = textwrap.dedent("""
        import warnings
        import numpy as np
        from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig
        from ptpnet_core.models.unet import UNet, UNetConfig
        from ptpnet_core.predictor import MaskPredictor, TrajectoryPredictor
        warnings.simplefilter("error")
        gray = np.full((60, 80), 120, np.uint8)
        depth = np.full((60, 80), 0.6, np.float32)
        mask = np.zeros((60, 80), bool)
        mask[20:40, 30:50] = True
        K = np.array([[70.0, 0, 39.5], [0, 70.0, 29.5], [0, 0, 1]])
        for a in (gray, depth, mask, K):
            a.setflags(write=False)
        masks = MaskPredictor(UNet(UNetConfig(input_size=(30, 40), base_channels=4,
                                              levels=2))).logits(gray, depth)
        T = TrajectoryPredictor(PtPNet(PtPNetConfig.compact_crop())).predict(gray, depth,
                                                                             mask, K)
        assert masks.shape == (60, 80) and T.shape == (9, 4, 4)
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
