"""``ptpnet bench refine``: the depth-guided clearance refinement's time per frame.

Frames as ``ptpnet eval`` makes them (held-out shoes at random poses, the D435 model, the
rendered mask), the shipped PtPNet's prediction for each, then ``routes.refine_with_fallback``
with ``config/eval.yaml``'s settings and the shipped route library (the cell's): its wall time
per frame, with the
network's ``predict`` timed on the same frames in the same run for scale. Each frame is
refined ``REPEATS`` times and its median kept; figures are medians and 95th percentiles over
frames. The time depends on the frame: a prediction that keeps its clearance costs one
nearest-point query, one that has to be pushed costs a query per round, and one whose
refined approach is rejected costs the refinement of up to ``refine.fallback_routes`` training
routes more.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from ptpnet_core.paths import models_dir

DEFAULT_N = 30
REPEATS = 3


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def evaluation_frames(config, setup, n: int, seed: int):
    """The first ``n`` trial frames ``ptpnet eval --shoes held-out --seed seed`` renders (each
    shoe loaded once), one at a time."""
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.evaluate import shoe_set, trial_frame

    names = shoe_set("held-out", setup)
    shoes = {}
    for i in range(n):
        name = names[i % len(names)]
        if name not in shoes:
            shoes[name] = resolve_shoe(name)
        yield trial_frame(shoes[name], np.random.default_rng([seed, i]), config, setup)[1]


def run(args: argparse.Namespace) -> dict:
    """Figures: ``refine_ms`` and ``refine_p95_ms`` over all frames, ``refine_unmoved_ms``
    (frames it left as predicted: clear, or no shift found) and ``refine_moved_ms`` (frames
    it moved; each None if there are none), ``moved`` (how many), ``fallback_ms`` (frames
    whose refined prediction was rejected, so that training routes were tried; None if
    none), ``fallback`` (how many), ``rerouted`` (of those, how many got a route),
    ``predict_ms`` (the shipped
    PtPNet on the same frames, 1 thread), ``n`` and ``threads``."""
    from ptpnet_core.evaluate import load_eval_config, load_setup
    from ptpnet_core.predictor import TrajectoryPredictor
    from ptpnet_core.routes import library_beside, refine_with_fallback

    n = args.n or DEFAULT_N
    config = load_eval_config()
    setup = load_setup(config)
    torch.set_num_threads(1)
    model = models_dir() / "ptpnet_compact" / "model.pt"
    predictor = TrajectoryPredictor.from_checkpoint(model)
    library = library_beside(model)

    def refine(T, frame):
        return refine_with_fallback(T, frame.depth_m, frame.mask, frame.camera.K, setup.hook,
                                    config.refine, library)

    refine_ms, predict_ms, moved, fell_back, rerouted = [], [], [], [], []
    for frame in evaluation_frames(config, setup, n, args.seed):
        K = frame.camera.K
        with torch.inference_mode():
            T = predictor.predict(frame.gray, frame.depth_m, frame.mask, K)
            predict_ms.append(_median_ms(
                lambda f=frame, K=K: predictor.predict(f.gray, f.depth_m, f.mask, K), REPEATS))
        result = refine(T, frame)
        moved.append(result.applied and not result.routes_tried)
        fell_back.append(result.routes_tried > 0)
        rerouted.append(bool(result.route))
        refine_ms.append(_median_ms(lambda f=frame, T=T: refine(T, f), REPEATS))
    refine = np.array(refine_ms)
    fell_back = np.array(fell_back)
    moved = np.array(moved)
    plain = ~moved & ~fell_back
    return {
        "refine_ms": float(np.median(refine)),
        "refine_p95_ms": float(np.percentile(refine, 95)),
        "refine_unmoved_ms": float(np.median(refine[plain])) if plain.any() else None,
        "refine_moved_ms": float(np.median(refine[moved])) if moved.any() else None,
        "moved": int(moved.sum()),
        "fallback_ms": float(np.median(refine[fell_back])) if fell_back.any() else None,
        "fallback": int(fell_back.sum()),
        "rerouted": int(sum(rerouted)),
        "predict_ms": float(np.median(predict_ms)),
        "n": n,
        "threads": 1,
    }
