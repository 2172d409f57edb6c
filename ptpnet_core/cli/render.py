"""``ptpnet render``: one simulated RGB-D frame of a shoe on the table, written as PNGs
(colour, grayscale, 0/255 mask, 16-bit depth in millimetres)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ptpnet_core.cli.options import non_negative_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render", help="render one RGB-D frame of a shoe on the table",
        description="Render a shoe standing on the table, seen by a camera that looks at the "
                    "table origin from --distance at --elevation and --azimuth, with the D435 "
                    "depth model. Writes color.png, gray.png, mask.png and depth.png (uint16 "
                    "millimetres) into --out.")
    p.add_argument("--shoe", required=True, metavar="NAME",
                   help="generated (sneaker_000), scan name or shoe-model folder")
    p.add_argument("--yaw", type=float, default=0.0, metavar="DEG",
                   help="shoe yaw about the table normal, degrees (default 0: toe along +x)")
    p.add_argument("--x", type=float, default=0.0, metavar="M", help="shoe x on the table, m")
    p.add_argument("--y", type=float, default=0.0, metavar="M", help="shoe y on the table, m")
    p.add_argument("--distance", type=float, default=0.6, metavar="M",
                   help="camera distance from the table origin, m (default 0.6)")
    p.add_argument("--elevation", type=float, default=40.0, metavar="DEG",
                   help="camera elevation above the table, degrees (default 40)")
    p.add_argument("--azimuth", type=float, default=-90.0, metavar="DEG",
                   help="camera azimuth about the table normal from +x, degrees (default -90: "
                        "the toe points right in the image)")
    p.add_argument("--distractors", type=int, default=0, metavar="N",
                   help="random boxes and cylinders on the table (default 0)")
    p.add_argument("--no-noise", action="store_true", help="write the noise-free depth")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed for materials, light and noise")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--json", action="store_true", help="print paths and figures as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from ptpnet_core.camera import PinholeCamera
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.cli.output import print_json, print_table
    from ptpnet_core.depth_model import DepthNoiseModel
    from ptpnet_core.errors import ConfigError, RenderError
    from ptpnet_core.paths import config_dir
    from ptpnet_core.render import SceneRenderer, orbit_camera, random_scene, upright_pose
    from ptpnet_core.rig import write_frame_images

    if args.distractors < 0:
        raise ConfigError(f"--distractors must be >= 0, got {args.distractors}")
    shoe = resolve_shoe(args.shoe)
    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml")
    noise = None if args.no_noise else DepthNoiseModel.from_yaml()
    rng = np.random.default_rng(args.seed)
    T_W_shoe = upright_pose(np.radians(args.yaw), args.x, args.y)
    scene = random_scene(shoe, rng, T_W_shoe=T_W_shoe, distractors=args.distractors)
    T_camera_W = orbit_camera(np.zeros(3), args.distance, np.radians(args.elevation),
                              np.radians(args.azimuth))
    start = time.perf_counter()
    frame = SceneRenderer(scene, camera).render(T_camera_W, rng, noise)
    render_s = time.perf_counter() - start
    if not frame.mask.any():
        raise RenderError(f"shoe {shoe.name} at x={args.x} m, y={args.y} m is not in view of a "
                          f"camera {args.distance} m away at {args.elevation} deg elevation")
    args.out.mkdir(parents=True, exist_ok=True)
    paths = {kind: args.out / f"{kind}.png" for kind in ("color", "gray", "depth", "mask")}
    write_frame_images(paths, frame.color, frame.gray, frame.depth_m, frame.mask, 1)
    shoe_depth = frame.depth_m[frame.mask & (frame.depth_m > 0)]
    figures = {
        "shoe": shoe.name,
        "paths": {k: str(v) for k, v in paths.items()},
        "mask_pixels": int(frame.mask.sum()),
        "valid_depth_fraction": float((frame.depth_m > 0).mean()),
        "shoe_depth_m": [float(shoe_depth.min()), float(shoe_depth.max())]
        if shoe_depth.size else None,
        "render_s": render_s,
        "T_camera_shoe": frame.T_camera_shoe,
    }
    if args.json:
        print_json(figures)
    else:
        print_table([{"figure": k, "value": v} for k, v in figures.items()
                     if k not in ("paths", "T_camera_shoe")])
        for kind, path in paths.items():
            print(f"{kind}: {path}")
    return 0
