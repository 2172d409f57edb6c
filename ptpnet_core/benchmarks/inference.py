"""``ptpnet bench inference``: network latency at batch 1, both streams, in one run.

Random weights (latency does not depend on them). Each figure is the median, and the 95th
percentile, over ``--n`` timed repetitions after warm-up, under ``torch.inference_mode`` with
channels_last tensors, at the thread count torch uses here. DenseNet-169 gets at most 20
repetitions since each takes a few hundred milliseconds on a small CPU.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch

from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig
from ptpnet_core.models.unet import UNet, UNetConfig
from ptpnet_core.predictor import TrajectoryPredictor, resolve_device

DEFAULT_N = 50
WARMUP = 5
FRAME_SIZE = (480, 640)


def _time(fn: Callable[[], object], n: int, device: torch.device) -> tuple[float, float]:
    """Median and 95th percentile of ``fn``'s wall time in milliseconds."""
    for _ in range(WARMUP):
        fn()
    times = []
    for _ in range(n):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times)), float(np.percentile(times, 95))


def _inputs(size: tuple[int, int], channels: int, device: torch.device,
            gen: torch.Generator) -> torch.Tensor:
    x = torch.rand(1, channels, *size, generator=gen)
    return x.to(device).contiguous(memory_format=torch.channels_last)


def _net_latency(config: PtPNetConfig, n: int, device: torch.device,
                 gen: torch.Generator) -> tuple[float, float]:
    model = PtPNet(config).eval().to(device).to(memory_format=torch.channels_last)
    gray, depth = (_inputs(config.input_size, 1, device, gen) for _ in range(2))
    with torch.inference_mode():
        return _time(lambda: model(gray, depth), n, device)


def run(args: argparse.Namespace) -> dict:
    """Figures: ``compact_ms``, ``densenet169_ms``, ``speedup``, ``unet_ms``,
    ``compact_predict_ms`` (a whole 480×640 frame through ``TrajectoryPredictor``: validation,
    preprocessing, network, SO(3) projection), each with a ``*_p95_ms``, plus ``threads``,
    ``device``, ``n`` and the input sizes."""
    n = args.n or DEFAULT_N
    device = resolve_device(getattr(args, "device", None) or "cpu")
    torch.manual_seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    compact, paper, unet_config = PtPNetConfig.compact(), PtPNetConfig(), UNetConfig()

    compact_ms, compact_p95 = _net_latency(compact, n, device, gen)
    paper_ms, paper_p95 = _net_latency(paper, min(n, 20), device, gen)

    unet = UNet(unet_config).eval().to(device).to(memory_format=torch.channels_last)
    image = _inputs(unet_config.input_size, 2, device, gen)
    with torch.inference_mode():
        unet_ms, unet_p95 = _time(lambda: unet(image), n, device)

    rng = np.random.default_rng(args.seed)
    gray_u8 = rng.integers(0, 256, FRAME_SIZE, dtype=np.uint8)
    depth_m = rng.uniform(0.4, 1.0, FRAME_SIZE).astype(np.float32)
    mask = np.zeros(FRAME_SIZE, dtype=bool)
    mask[120:360, 160:480] = True
    predictor = TrajectoryPredictor(PtPNet(compact), device)
    predict_ms, predict_p95 = _time(lambda: predictor.predict(gray_u8, depth_m, mask), n,
                                    device)

    return {
        "compact_ms": compact_ms,
        "compact_p95_ms": compact_p95,
        "densenet169_ms": paper_ms,
        "densenet169_p95_ms": paper_p95,
        "speedup": paper_ms / compact_ms,
        "unet_ms": unet_ms,
        "unet_p95_ms": unet_p95,
        "compact_predict_ms": predict_ms,
        "compact_predict_p95_ms": predict_p95,
        "threads": torch.get_num_threads(),
        "device": str(device),
        "n": n,
        "compact_input": list(compact.input_size),
        "densenet169_input": list(paper.input_size),
        "unet_input": list(unet_config.input_size),
    }
