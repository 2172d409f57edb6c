"""``ptpnet demo``: a tour of the simulated shoe world, with pictures.

For a generated shoe and a real scan it writes a sheet of renders and captures the turntable
rig's 216 views. (The README's main job is ``ptpnet cell``: the simulated cell picking shoes.)
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ptpnet_core.cli.options import non_negative_int
from ptpnet_core.cli.output import print_json, print_table

DEFAULT_SHOES = ("sneaker_000", "11pro_SL_TRX_FG")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="tour the simulated shoe world: render and capture shoes",
                       description=__doc__)
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output directory")
    p.add_argument("--shoes", nargs="+", default=list(DEFAULT_SHOES), metavar="NAME",
                   help=f"shoes to show and capture (default: {' '.join(DEFAULT_SHOES)})")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed for materials, light and noise")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ptpnet_core.camera import PinholeCamera
    from ptpnet_core.catalog import resolve_shoe, scan_names
    from ptpnet_core.contact_sheet import write_shoe_sheet
    from ptpnet_core.paths import config_dir
    from ptpnet_core.rig import RigConfig, capture

    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml")
    rig = RigConfig.from_yaml()
    names = list(args.shoes)
    missing_scans = [n for n in DEFAULT_SHOES[1:] if n in names and n not in scan_names()]
    if missing_scans and names == list(DEFAULT_SHOES):
        # A checkout without ../shared/shoes still demonstrates the generated world.
        print(f"ptpnet demo: real scan(s) {', '.join(missing_scans)} not found; "
              "set PTPNET_SCANS_DIR to include them", file=sys.stderr)
        names = [n for n in names if n not in missing_scans]
    rows = []
    for name in names:
        shoe = resolve_shoe(name)
        sheet = write_shoe_sheet(shoe, args.out / f"{shoe.name}.png", seed=args.seed)
        start = time.perf_counter()
        manifest = capture(shoe, rig, camera, args.out / shoe.name, seed=args.seed)
        rows.append({"shoe": shoe.name, "family": shoe.family, "sheet": str(sheet),
                     "views": len(manifest.views), "capture_s": round(
                         time.perf_counter() - start, 2), "folder": str(args.out / shoe.name)})
    if args.json:
        print_json(rows)
    else:
        print_table(rows)
    return 0
