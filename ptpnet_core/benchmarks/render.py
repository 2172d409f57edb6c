"""``ptpnet bench render``: rendering speed of the simulated RGB-D camera and of the capture rig.

Figures (640×480 D435 intrinsics from config/camera.yaml, shoe ``sneaker_000`` upright on a
textured table, depth noise on):

- ``jit_warmup_s``: the first render of the process (numba compiling, or loading its cache).
- ``render_ms_median``: median time of one view, over ``--n`` timed views (default 200) from
  varying camera poses, after the warm-up.
- ``render_cpu_ms_median``: median CPU time of this thread per view: on a shared machine it
  stays near the unloaded cost while wall time grows with the load (``load_average_1min``).
- ``views_per_s``: ``--n`` views divided by the median wall time of 3 such runs (one thread).
- ``views_per_s_2_threads``: one run of the same views with shading split over two threads.
- ``capture_216_s``: one full rig capture (3 cameras × 72 stops) including writing the PNGs
  and the manifest to a temporary folder.
- ``peak_rss_mb``: the process's peak resident set size, from ``resource.getrusage`` (ru_maxrss).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time

import numpy as np

BENCH_SHOE = "sneaker_000"
DEFAULT_VIEWS = 200
RUNS = 3


def _peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # Linux reports kilobytes, macOS bytes.
    return peak / (1024 * 1024) if sys.platform == "darwin" else peak / 1024


def run(args: argparse.Namespace) -> dict:
    from ptpnet_core.camera import PinholeCamera
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.depth_model import DepthNoiseModel
    from ptpnet_core.paths import config_dir
    from ptpnet_core.render import SceneRenderer, orbit_camera, random_scene, upright_pose
    from ptpnet_core.rig import RigConfig, capture

    n = DEFAULT_VIEWS if args.n is None else args.n
    rng = np.random.default_rng(args.seed)
    shoe = resolve_shoe(BENCH_SHOE)
    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml")
    noise = DepthNoiseModel.from_yaml()
    scene = random_scene(shoe, rng, T_W_shoe=upright_pose(0.3, 0.02, -0.01))
    start = time.perf_counter()
    renderer = SceneRenderer(scene, camera)
    prepare_s = time.perf_counter() - start
    poses = [orbit_camera(np.zeros(3), rng.uniform(0.45, 0.9), np.radians(rng.uniform(25, 70)),
                          rng.uniform(-np.pi, np.pi)) for _ in range(n)]

    start = time.perf_counter()
    renderer.render(poses[0], rng, noise)
    jit_warmup_s = time.perf_counter() - start

    per_view, per_view_cpu, run_s = [], [], []
    for _ in range(RUNS):
        run_start = time.perf_counter()
        for T_camera_W in poses:
            view_start, cpu_start = time.perf_counter(), time.thread_time()
            renderer.render(T_camera_W, rng, noise)
            per_view_cpu.append(time.thread_time() - cpu_start)
            per_view.append(time.perf_counter() - view_start)
        run_s.append(time.perf_counter() - run_start)

    with tempfile.TemporaryDirectory(prefix="ptpnet_bench_capture_") as tmp:
        start = time.perf_counter()
        manifest = capture(shoe, RigConfig.from_yaml(), camera, tmp, args.seed, progress=False,
                           noise=noise)
        capture_s = time.perf_counter() - start

    # The same views with the shading pass split over two threads (pays only on idle cores).
    threaded = SceneRenderer(scene, camera, threads=2)
    threaded.render(poses[0], rng, noise)
    run_start = time.perf_counter()
    for T_camera_W in poses:
        threaded.render(T_camera_W, rng, noise)
    threaded_s = time.perf_counter() - run_start

    return {
        "shoe": shoe.name,
        "faces": len(shoe.mesh.faces),
        "image": [camera.width, camera.height],
        "views": n,
        "runs": RUNS,
        "jit_warmup_s": jit_warmup_s,
        "scene_prepare_s": prepare_s,
        "render_ms_median": 1000 * float(np.median(per_view)),
        "render_ms_p95": 1000 * float(np.percentile(per_view, 95)),
        "render_cpu_ms_median": 1000 * float(np.median(per_view_cpu)),
        "load_average_1min": os.getloadavg()[0],
        "views_per_s": n / float(np.median(run_s)),
        "views_per_s_2_threads": n / threaded_s,
        "capture_views": len(manifest.views),
        "capture_216_s": capture_s,
        "peak_rss_mb": _peak_rss_mb(),
        "peak_rss_source": "resource.getrusage(RUSAGE_SELF).ru_maxrss",
    }
