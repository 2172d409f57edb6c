"""``ptpnet bench completion``: the depth-guided mask completion's time per frame.

Frames as ``ptpnet eval`` makes them (held-out shoes at random poses, up to two distractors,
the D435 model), the shipped UNet's logits for each, then ``mask_completion.complete_mask``
with ``config/eval.yaml``'s settings (the cell's): its wall time per frame, with the UNet's
own pass (``MaskPredictor.logits``: resize, network, upsampling) timed on the same frames in
the same run for scale. Each frame is timed ``REPEATS`` times and its median kept; figures
are medians and 95th percentiles over frames, and the IoU of both masks against the rendered
one.

The whole of what the ``segmentation`` node runs per frame, ``segment.segment_frame`` (the
UNet, its zoomed second pass on far shoes, the completion), is timed on the same frames too,
and without the second pass for comparison.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import torch

from ptpnet_core.benchmarks.refine import REPEATS, _median_ms, evaluation_frames
from ptpnet_core.paths import models_dir

DEFAULT_N = 30


def run(args: argparse.Namespace) -> dict:
    """Figures: ``completion_ms`` and ``completion_p95_ms`` over all frames, ``unet_ms`` (the
    shipped UNet on the same frames, 1 thread), ``unet_iou`` and ``mask_iou`` (means over the
    frames), ``replaced`` (frames where the blob's outline replaced the UNet's), ``n``,
    ``size`` (H, W) and ``threads``; ``segment_ms`` / ``segment_p95_ms`` (``segment_frame``
    with ``config/eval.yaml``'s zoom and completion), ``segment_no_zoom_ms`` (the same without
    the second pass), ``second_pass`` (frames where it ran), ``zoom_iou`` (the UNet's mask
    after it) and ``segment_iou`` (the mask ``segment_frame`` returns)."""
    from ptpnet_core.evaluate import load_eval_config, load_setup, mask_iou
    from ptpnet_core.mask_completion import complete_mask
    from ptpnet_core.predictor import MaskPredictor
    from ptpnet_core.segment import segment_frame

    n = args.n or DEFAULT_N
    config = load_eval_config()
    setup = load_setup(config)
    torch.set_num_threads(1)
    segmenter = MaskPredictor.from_checkpoint(models_dir() / "unet" / "model.pt")
    completion_ms, unet_ms, unet_iou, mask_iou_, replaced = [], [], [], [], 0
    segment_ms, no_zoom_ms, zoom_iou, segment_iou, second_pass = [], [], [], [], 0
    no_zoom = replace(config.zoom, enabled=False)
    for frame in evaluation_frames(config, setup, n, args.seed):
        K = frame.camera.K
        logits = segmenter.logits(frame.gray, frame.depth_m).numpy()
        unet_ms.append(_median_ms(lambda f=frame: segmenter.logits(f.gray, f.depth_m), REPEATS))
        result = complete_mask(logits, frame.depth_m, K, config.completion,
                               segmenter.logit_threshold)
        completion_ms.append(_median_ms(
            lambda f=frame, lg=logits, K=K: complete_mask(lg, f.depth_m, K, config.completion,
                                                          segmenter.logit_threshold), REPEATS))
        unet_iou.append(float(mask_iou(result.unet_mask, frame.mask)))
        mask_iou_.append(float(mask_iou(result.mask, frame.mask)))
        replaced += result.replaced
        segmented = segment_frame(segmenter, frame.gray, frame.depth_m, K, config.zoom,
                                  config.completion)
        segment_ms.append(_median_ms(
            lambda f=frame, K=K: segment_frame(segmenter, f.gray, f.depth_m, K, config.zoom,
                                               config.completion), REPEATS))
        no_zoom_ms.append(_median_ms(
            lambda f=frame, K=K: segment_frame(segmenter, f.gray, f.depth_m, K, no_zoom,
                                               config.completion), REPEATS))
        zoom_iou.append(float(mask_iou(segmented.unet_mask, frame.mask)))
        segment_iou.append(float(mask_iou(segmented.mask, frame.mask)))
        second_pass += bool(segmented.zoom.windows)
    times = np.array(completion_ms)
    return {
        "completion_ms": float(np.median(times)),
        "completion_p95_ms": float(np.percentile(times, 95)),
        "unet_ms": float(np.median(unet_ms)),
        "unet_iou": float(np.mean(unet_iou)),
        "mask_iou": float(np.mean(mask_iou_)),
        "replaced": int(replaced),
        "segment_ms": float(np.median(segment_ms)),
        "segment_p95_ms": float(np.percentile(segment_ms, 95)),
        "segment_no_zoom_ms": float(np.median(no_zoom_ms)),
        "second_pass": int(second_pass),
        "zoom_iou": float(np.mean(zoom_iou)),
        "segment_iou": float(np.mean(segment_iou)),
        "n": n,
        "size": [int(config.height), int(config.width)],
        "threads": 1,
    }
