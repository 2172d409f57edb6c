"""``ptpnet bench inference``: network latency at batch 1, both streams, in one run.

Random weights (latency does not depend on them). Each figure is the median, and the 95th
percentile, over ``--n`` timed repetitions after warm-up, under ``torch.inference_mode`` with
channels_last tensors, on the CPU at 1 thread and at torch's default count (see ``run``).
DenseNet-169 gets at most 10 repetitions since each takes a few hundred milliseconds on a small
CPU. ``args.device`` (when a caller sets it) picks ``cuda``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch

from ptpnet_core.checkpoint import build_model, load_checkpoint
from ptpnet_core.models.ptpnet import PtPNet, PtPNetConfig
from ptpnet_core.models.unet import UNet, UNetConfig
from ptpnet_core.paths import models_dir
from ptpnet_core.predictor import MaskPredictor, TrajectoryPredictor, resolve_device

DEFAULT_N = 50
WARMUP = 3
PAPER_MAX_N = 10
FRAME_SIZE = (480, 640)
# The cell camera's default size (config/sim_camera.yaml: 0.5 of 640x480).
CELL_FRAME_SIZE = (240, 320)


def _interleaved(workloads: dict[str, tuple[Callable[[], object], int]],
                 device: torch.device) -> dict[str, tuple[float, float]]:
    """Median and 95th percentile wall time (ms) of each ``name: (fn, repetitions)``.

    The workloads take turns, one call each per round, so that a load change on a shared
    machine hits all of them alike and their ratio stays meaningful.
    """
    times: dict[str, list[float]] = {name: [] for name in workloads}
    rounds = max(reps for _, reps in workloads.values())
    with torch.inference_mode():
        for fn, _ in workloads.values():
            for _ in range(WARMUP):
                fn()
        for r in range(rounds):
            for name, (fn, reps) in workloads.items():
                if r >= reps:
                    continue
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                start = time.perf_counter()
                fn()
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                times[name].append((time.perf_counter() - start) * 1e3)
    return {name: (float(np.median(t)), float(np.percentile(t, 95)))
            for name, t in times.items()}


def _inputs(size: tuple[int, int], channels: int, device: torch.device,
            gen: torch.Generator) -> torch.Tensor:
    x = torch.rand(1, channels, *size, generator=gen)
    return x.to(device).contiguous(memory_format=torch.channels_last)


def _net_call(config: PtPNetConfig, device: torch.device,
              gen: torch.Generator) -> Callable[[], object]:
    model = PtPNet(config).eval().to(device).to(memory_format=torch.channels_last)
    gray, depth = (_inputs(config.input_size, 1, device, gen) for _ in range(2))
    anchor = torch.tensor([[0.0, 0.0, 0.7]], device=device) if config.anchored else None
    return lambda: model(gray, depth, anchor)


def _frozen_call(predictor: TrajectoryPredictor, device: torch.device,
                 gen: torch.Generator) -> Callable[[], object] | None:
    """``predictor``'s network as the inference node runs a single frame: its frozen
    TorchScript copy (None where there is none: not on the CPU, or tracing failed)."""
    frozen, config = predictor._run.frozen, predictor.config
    if frozen is None:
        return None
    gray, depth = (_inputs(config.input_size, 1, device, gen) for _ in range(2))
    anchor = torch.tensor([[0.0, 0.0, 0.7]], device=device)
    return (lambda: frozen(gray, depth, anchor)) if config.anchored else \
        (lambda: frozen(gray, depth))


def _frame(size: tuple[int, int], rng: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random gray/depth frame of ``size`` with a shoe-sized mask in the middle, and the
    D435's intrinsics at that size."""
    h, w = size
    gray_u8 = rng.integers(0, 256, size, dtype=np.uint8)
    depth_m = rng.uniform(0.4, 1.0, size).astype(np.float32)
    mask = np.zeros(size, dtype=bool)
    mask[h // 4:3 * h // 4, w // 4:3 * w // 4] = True
    s = w / FRAME_SIZE[1]
    K = np.array([[615.0 * s, 0.0, (w - 1) / 2], [0.0, 615.0 * s, (h - 1) / 2], [0.0, 0.0, 1.0]])
    return gray_u8, depth_m, mask, K


def _shipped_unet(device: torch.device) -> MaskPredictor | None:
    """The shipped UNet (``models/unet``), whose size is the one the segmentation node runs."""
    path = models_dir() / "unet" / "model.pt"
    if not path.is_file():
        return None
    return MaskPredictor(build_model(load_checkpoint(path, kind="unet")), device)


def _measure(n: int, device: torch.device, seed: int) -> dict:
    gen = torch.Generator().manual_seed(seed)
    compact, crop = PtPNetConfig.compact(), PtPNetConfig.compact_crop()
    unet_config = UNetConfig()
    unet = UNet(unet_config).eval().to(device).to(memory_format=torch.channels_last)
    image = _inputs(unet_config.input_size, 2, device, gen)
    rng = np.random.default_rng(seed)
    gray_u8, depth_m, mask, K = _frame(FRAME_SIZE, rng)
    cell = _frame(CELL_FRAME_SIZE, rng)
    predictor = TrajectoryPredictor(PtPNet(compact), device)
    crop_predictor = TrajectoryPredictor(PtPNet(crop), device)
    workloads = {
        "compact": (_net_call(compact, device, gen), n),
        "compact_crop": (_net_call(crop, device, gen), n),
        "densenet169": (_net_call(PtPNetConfig(), device, gen), min(n, PAPER_MAX_N)),
        "unet": (lambda: unet(image), n),
        "compact_predict": (lambda: predictor.predict(gray_u8, depth_m, mask), n),
        "compact_crop_predict": (lambda: crop_predictor.predict(gray_u8, depth_m, mask, K), n),
        "compact_crop_predict_320": (lambda: crop_predictor.predict(*cell), n),
    }
    frozen = _frozen_call(crop_predictor, device, gen)
    if frozen is not None:
        workloads["compact_crop_frozen"] = (frozen, n)
    shipped_unet = _shipped_unet(device)
    if shipped_unet is not None:
        workloads["unet_shipped_predict"] = (lambda: shipped_unet.predict(gray_u8, depth_m), n)
        workloads["unet_shipped_predict_320"] = (lambda: shipped_unet.predict(*cell[:2]), n)
    figures = _interleaved(workloads, device)
    out = {}
    for name, (median, p95) in figures.items():
        out[f"{name}_ms"] = median
        out[f"{name}_p95_ms"] = p95
    out["speedup"] = out["densenet169_ms"] / out["compact_ms"]
    if "compact_crop_frozen_ms" in out:
        out["speedup_frozen"] = out["densenet169_ms"] / out["compact_crop_frozen_ms"]
    return out


def run(args: argparse.Namespace) -> dict:
    """Figures: ``compact_ms``, ``compact_crop_ms`` (the compact backbone on the shoe-centred
    crop, ``PtPNetConfig.compact_crop``), ``densenet169_ms``, ``speedup``, ``unet_ms``,
    ``compact_predict_ms`` and ``compact_crop_predict_ms`` (a whole 480×640 frame through
    ``TrajectoryPredictor``: validation, preprocessing, network, SO(3) projection),
    ``compact_crop_predict_320_ms`` (the same for a 240×320 frame, the cell camera's default)
    and, when ``models/unet`` holds the shipped UNet, ``unet_shipped_predict_ms`` and
    ``unet_shipped_predict_320_ms`` (a whole frame through it, as the segmentation node runs
    it: resize, network, logits back to full size, threshold), on the CPU
    ``compact_crop_frozen_ms`` (the shoe-centred network as the inference node runs a frame:
    traced and frozen, ``predictor._freeze_batch_one``) and ``speedup_frozen`` (densenet169
    against it), each with a ``*_p95_ms``,
    measured on the CPU at 1 thread and at torch's default thread count; the top-level figures
    are those of the thread count with the faster compact network
    (``threads``), and ``by_threads`` holds all. On a busy small CPU, one thread is often much
    faster than several that wait for each other.
    """
    n = args.n or DEFAULT_N
    device = resolve_device(getattr(args, "device", None) or "cpu")
    torch.manual_seed(args.seed)
    default_threads = torch.get_num_threads()
    counts = [default_threads] if device.type == "cuda" else sorted({1, default_threads})
    by_threads = {}
    try:
        for threads in counts:
            torch.set_num_threads(threads)
            by_threads[threads] = _measure(n, device, args.seed)
    finally:
        torch.set_num_threads(default_threads)
    best = min(by_threads, key=lambda t: by_threads[t]["compact_ms"])
    return {
        **by_threads[best],
        "threads": best,
        "device": str(device),
        "n": n,
        "compact_input": list(PtPNetConfig.compact().input_size),
        "compact_crop_input": list(PtPNetConfig.compact_crop().input_size),
        "densenet169_input": list(PtPNetConfig().input_size),
        "unet_input": list(UNetConfig().input_size),
        "by_threads": {str(t): figures for t, figures in by_threads.items()},
    }
