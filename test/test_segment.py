"""The UNet's zoomed second pass and ``segment_frame`` (ptpnet_core.segment)."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
import yaml

from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.mask_completion import CompletionConfig, TableObjects
from ptpnet_core.paths import config_dir, models_dir
from ptpnet_core.segment import (
    ZoomConfig,
    segment_frame,
    zoom_logits,
    zoom_window,
)

H, W = 120, 160


class FakePredictor:
    """A ``MaskPredictor`` stand-in: records each crop it is given and answers ``value``."""

    logit_threshold = 0.0

    def __init__(self, value: float = 5.0) -> None:
        self.value = value
        self.calls: list[tuple[int, int]] = []

    def logits(self, gray_u8, depth_m):
        self.calls.append(gray_u8.shape)
        return torch.full(gray_u8.shape, self.value)


def frame(depth_m: float):
    gray = np.zeros((H, W), np.uint8)
    gray[10:30, 100:130] = np.arange(30, dtype=np.uint8)  # to know where a crop came from
    return gray, np.full((H, W), depth_m, np.float32)


def mask_logits(rows: slice, cols: slice) -> np.ndarray:
    logits = np.full((H, W), -5.0, np.float32)
    logits[rows, cols] = 5.0
    return logits


def test_the_window_shows_a_far_object_as_large_as_at_the_reference_depth():
    config = ZoomConfig(reference_depth_m=0.5, min_depth_m=0.6)
    # Nearer than min_depth_m counts as min_depth_m (an object on the table looked at again).
    near = zoom_window((H, W), 0.55, (60, 80), config)
    assert (near.height, near.width) == (100, 133)
    assert zoom_window((H, W), 0.4, (60, 80), replace(config, min_depth_m=0.3)) is None
    window = zoom_window((H, W), 1.0, (60, 80), config)
    assert (window.height, window.width) == (60, 80) and (window.row, window.col) == (30, 40)
    # At 0.8 m: 5/8 of the frame; at the frame's corner it is shifted inside.
    corner = zoom_window((H, W), 0.8, (0, W), config)
    assert (corner.height, corner.width) == (75, 100)
    assert (corner.row, corner.col) == (0, W - 100)
    assert corner.slices == (slice(0, 75), slice(60, 160))


def test_a_near_mask_gets_no_second_pass_and_a_far_one_its_window():
    predictor = FakePredictor(value=3.0)
    logits = mask_logits(slice(10, 30), slice(100, 130))
    near = zoom_logits(predictor, *frame(0.5), logits, ZoomConfig())
    assert predictor.calls == [] and near.windows == () and np.array_equal(near.logits, logits)

    far = zoom_logits(predictor, *frame(1.0), logits, ZoomConfig())
    (window,) = far.windows
    assert predictor.calls == [(60, 80)] and not far.on_objects
    # Centred on the mask's box (rows 10–29, columns 100–129), shifted inside the frame.
    assert (window.row, window.col) == (0, 75)
    rows, cols = window.slices
    assert (far.logits[rows, cols] == 3.0).all()
    outside = np.ones((H, W), bool)
    outside[rows, cols] = False
    assert np.array_equal(far.logits[outside], logits[outside])

    off = zoom_logits(predictor, *frame(1.0), logits, ZoomConfig(enabled=False))
    assert off.windows == () and len(predictor.calls) == 1


def test_an_empty_first_pass_looks_again_at_the_largest_objects_on_the_table():
    labels = np.zeros((H, W), np.int32)
    labels[5:15, 5:15] = 1      # 100 px
    labels[60:100, 60:120] = 2  # 2400 px: looked at first
    labels[110:112, 0:5] = 3    # 10 px: too small
    table = TableObjects(np.array([0.0, 0.0, 1.0, -1.0]), labels, 3, np.ones((H, W), bool))
    empty = np.full((H, W), -5.0, np.float32)
    predictor = FakePredictor(value=2.0)
    zoom = zoom_logits(predictor, *frame(0.9), empty, ZoomConfig(max_objects=3), table)
    assert zoom.on_objects and len(zoom.windows) == 2 and len(predictor.calls) == 2
    big, small = zoom.windows
    assert big.row <= 60 and big.row + big.height >= 100 and big.col <= 60
    assert small.row == 0 and small.col == 0
    covered = np.zeros((H, W), bool)
    for window in zoom.windows:
        covered[window.slices] = True
    assert (zoom.logits[covered] == 2.0).all() and (zoom.logits[~covered] == -5.0).all()
    # The highest logit of the passes is kept: a window that sees nothing changes nothing.
    unsure = zoom_logits(FakePredictor(value=-9.0), *frame(0.9), empty, ZoomConfig(), table)
    assert np.array_equal(unsure.logits, empty) and len(unsure.windows) == 2
    one = zoom_logits(FakePredictor(), *frame(0.9), empty, ZoomConfig(max_objects=1), table)
    assert one.windows == (big,)
    none = zoom_logits(FakePredictor(), *frame(0.9), empty, ZoomConfig(), None)
    assert none.windows == () and "no object" in none.reason


def test_segment_frame_checks_K_and_reports_each_pass():
    gray, depth = frame(1.0)
    predictor = FakePredictor(value=-5.0)
    with pytest.raises(GeometryError, match="intrinsic"):
        segment_frame(predictor, gray, depth, np.zeros((3, 3)), ZoomConfig(),
                      CompletionConfig())
    K = np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]])
    off = CompletionConfig(enabled=False)
    result = segment_frame(predictor, gray, depth, K, ZoomConfig(enabled=False), off)
    assert result.completion is None and not result.mask.any()
    assert np.array_equal(result.first_pass, result.unet_mask)


def test_config_fields_are_checked():
    with pytest.raises(ConfigError, match=r"zoom\.reference_depth_m"):
        ZoomConfig(reference_depth_m=0.0)
    with pytest.raises(ConfigError, match="unknown keys"):
        ZoomConfig.from_dict({"depth": 0.5})
    assert ZoomConfig.from_dict(None) == ZoomConfig()


def test_the_cell_and_the_evaluation_zoom_alike():
    evaluation = yaml.safe_load((config_dir() / "eval.yaml").read_text())["zoom"]
    cell = yaml.safe_load((config_dir() / "segmentation.yaml").read_text())
    assert evaluation == cell["segmentation"]["ros__parameters"]["zoom"]
    assert asdict(ZoomConfig.from_dict(evaluation)) == asdict(ZoomConfig())


def test_the_second_pass_finds_far_shoes_the_shipped_unet_lost():
    # Far training-shoe scenes of the evaluation (seed 11) where the shipped UNet's one pass
    # over the whole frame keeps little or nothing of the shoe.
    from ptpnet_core import evaluate
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.predictor import MaskPredictor

    config = evaluate.load_eval_config()
    setup = evaluate.load_setup(config)
    names = evaluate.shoe_set("train", setup)
    predictor = MaskPredictor.from_checkpoint(models_dir() / "unet" / "model.pt")
    rescued = 0
    for i in (40, 51, 69, 99):
        shoe = resolve_shoe(names[i % len(names)])
        _, f = evaluate.trial_frame(shoe, np.random.default_rng([11, i]), config, setup)
        assert f.T_camera_shoe[2, 3] > 0.75
        result = segment_frame(predictor, f.gray, f.depth_m, f.camera.K, config.zoom,
                               config.completion)
        first = evaluate.mask_iou(result.first_pass, f.mask)
        second = evaluate.mask_iou(result.unet_mask, f.mask)
        assert second > first + 0.1, (shoe.name, first, second)
        assert evaluate.mask_iou(result.mask, f.mask) > 0.85
        rescued += result.zoom.on_objects
    assert rescued >= 1  # at least one scene had no first-pass shoe at all
