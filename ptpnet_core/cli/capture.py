"""``ptpnet capture``: the simulated turntable rig, 3 cameras × 72 stops = 216 views of one
shoe written as PNGs with a JSON manifest of every view's pose."""

from __future__ import annotations

import argparse
from pathlib import Path

from ptpnet_core.cli.options import non_negative_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "capture", help="capture a shoe on the simulated turntable rig (216 views)",
        description="Render every view of the capture rig (config/rig.yaml) and write colour, "
                    "gray, 16-bit depth (mm) and mask PNGs plus manifest.json with each view's "
                    "T_camera_shoe and the intrinsics.")
    p.add_argument("--shoe", required=True, metavar="NAME",
                   help="generated (sneaker_000), scan name or shoe-model folder")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed for materials, light and noise")
    p.add_argument("--rig", type=Path, default=None, metavar="YAML",
                   help="rig settings (default config/rig.yaml)")
    p.add_argument("--stops", type=int, default=None, metavar="N",
                   help="override the number of turntable stops (e.g. for a quick look)")
    p.add_argument("--clean-depth", action="store_true", help="write noise-free depth")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import time

    from ptpnet_core.camera import PinholeCamera
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.cli.output import print_json
    from ptpnet_core.paths import config_dir
    from ptpnet_core.rig import MANIFEST_NAME, RigConfig, capture

    rig = RigConfig.from_yaml(args.rig)
    if args.stops is not None:
        rig = dataclasses.replace(rig, stops=args.stops)
    shoe = resolve_shoe(args.shoe)
    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml")
    start = time.perf_counter()
    manifest = capture(shoe, rig, camera, args.out, args.seed, progress=True,
                       clean_depth=args.clean_depth)
    elapsed = time.perf_counter() - start
    summary = {"shoe": shoe.name, "views": len(manifest.views), "out": str(args.out),
               "manifest": str(args.out / MANIFEST_NAME), "seconds": elapsed}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {summary['views']} views of {shoe.name} to {args.out} in {elapsed:.1f} s")
    return 0
