"""``ptpnet shoes list|make|show``: the shoe catalogue, writing shoe-model folders, and a PNG
sheet of renders of one shoe."""

from __future__ import annotations

import argparse
from pathlib import Path

from ptpnet_core.cli.options import image_file, non_negative_int
from ptpnet_core.cli.output import print_json, print_table
from ptpnet_core.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("shoes", help="list, make and show shoes",
                       description="Generated shoe families and real scans.")
    verbs = p.add_subparsers(dest="shoes_command", required=True, metavar="ACTION")

    ls = verbs.add_parser("list", help="list the catalogue (generated families and real scans)")
    ls.add_argument("--per-family", type=int, default=3, metavar="N",
                    help="generated seeds listed per family (default 3)")
    ls.add_argument("--details", action="store_true",
                    help="build each shoe and add its extent, faces and goal (slower)")
    ls.add_argument("--json", action="store_true", help="print a JSON list of objects")
    ls.set_defaults(func=run_list)

    mk = verbs.add_parser("make", help="write shoes as shoe-model folders (shoe.yaml + meshes)")
    mk.add_argument("names", nargs="+", metavar="NAME",
                    help="generated (pump_003) or scan names, or shoe-model folders")
    mk.add_argument("--out", type=Path, required=True, help="parent directory for the folders")
    mk.add_argument("--json", action="store_true", help="print what was written as JSON")
    mk.set_defaults(func=run_make)

    sh = verbs.add_parser("show", help="write a PNG sheet of renders of a shoe")
    sh.add_argument("name", metavar="NAME")
    sh.add_argument("--png", type=image_file, required=True,
                    help="output image file (.png, .jpg, ...)")
    sh.add_argument("--seed", type=non_negative_int, default=0,
                    help="seed for materials and noise")
    sh.set_defaults(func=run_show)


def describe(shoe) -> dict:
    """Figures of one shoe for listings: extent, mesh size, watertightness and goal."""
    return {
        "name": shoe.name,
        "family": shoe.family,
        "extent_m": [round(float(v), 4) for v in shoe.extent()],
        "faces": len(shoe.mesh.faces),
        "watertight": shoe.mesh.is_watertight(),
        "goal_m": [round(float(v), 4) for v in shoe.goal.position],
    }


def run_list(args: argparse.Namespace) -> int:
    from ptpnet_core.catalog import list_shoes, resolve_shoe

    if args.per_family < 0:
        raise ConfigError(f"--per-family must be >= 0, got {args.per_family}")
    rows = list_shoes(args.per_family)
    if args.details:
        rows = [{**row, **describe(resolve_shoe(row["name"]))} for row in rows]
    if args.json:
        print_json(rows)
    else:
        print_table(rows)
    return 0


def run_make(args: argparse.Namespace) -> int:
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.shoe_io import save_shoe

    written = []
    for name in args.names:
        shoe = resolve_shoe(name)
        folder = save_shoe(shoe, args.out / shoe.name)
        written.append({**describe(shoe), "folder": str(folder)})
    if args.json:
        print_json(written)
    else:
        print_table(written, ["name", "family", "extent_m", "faces", "folder"])
    return 0


def run_show(args: argparse.Namespace) -> int:
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.contact_sheet import write_shoe_sheet

    path = write_shoe_sheet(resolve_shoe(args.name), args.png, seed=args.seed)
    print(path)
    return 0
