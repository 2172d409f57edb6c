"""``ptpnet dataset``: generate the training dataset (shoes → expert trajectories → rig views)
and summarise one on disk."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dataset", help="generate or inspect the training dataset",
        description="Generate the dataset of docs/dataset_format.md (one expert trajectory and "
                    "the rig views of every shoe of the splits), or summarise one.")
    verbs = p.add_subparsers(dest="dataset_command", required=True, metavar="ACTION")
    make = verbs.add_parser("make", help="generate a dataset",
                            description="Plan, render and write every shoe of the splits of "
                                        "the config, in parallel, then the manifest.")
    make.add_argument("--config", type=Path, default=None, metavar="YAML",
                      help="dataset settings (default config/dataset.yaml)")
    make.add_argument("--out", type=Path, default=None, metavar="DIR",
                      help="output directory (default data/ptpnet)")
    make.add_argument("--workers", type=int, default=1, metavar="N",
                      help="processes generating shoes in parallel (default 1)")
    make.add_argument("--overwrite", action="store_true",
                      help="write into a directory that already holds a dataset")
    make.add_argument("--json", action="store_true", help="print the summary as JSON")
    make.set_defaults(func=run_make)
    relabel = verbs.add_parser(
        "relabel", help="a copy of a dataset with a consistent expert",
        description="Plan more expert trajectories per shoe and keep, for each, the one "
                    "nearest its family's consensus (ptpnet_core/consistent.py); the images "
                    "are the source's files (hard links where possible).")
    _copy_arguments(relabel, "planning")
    relabel.add_argument("--candidates", type=int, default=None, metavar="K",
                         help="plans per shoe to choose from, its own included (default 6)")
    relabel.set_defaults(func=run_relabel)
    template = verbs.add_parser(
        "template", help="a copy of a dataset whose families share a few expert routes",
        description="Relabel the shoes of the given families with a few shared routes: each "
                    "training shoe's expert route moved to every other shoe's goal, pushed off "
                    "its surface and judged; the routes that pick the most shoes are kept "
                    "(ptpnet_core/route_template.py). The images are the source's files (hard "
                    "links where possible).")
    _copy_arguments(template, "fitting")
    template.add_argument("--families", nargs="+", default=["boot"], metavar="FAMILY",
                          help="families to relabel (default: boot)")
    template.add_argument("--max-templates", type=int, default=None, metavar="K",
                          help="shared routes per family at most (default 3)")
    template.set_defaults(func=run_template)
    routes = verbs.add_parser(
        "routes", help="the fallback route library of a dataset's training shoes",
        description="Write each training shoe's expert trajectory, in the frame of its own "
                    "goal, to a route library (ptpnet_core/routes.py): where a prediction's "
                    "refined approach is rejected, the inference node and `ptpnet eval` try "
                    "the nearest of these routes at the predicted goal. Put it beside the "
                    "model it serves (models/ptpnet_compact/routes.npz).")
    routes.add_argument("source", type=Path, metavar="DIR", help="a dataset directory")
    routes.add_argument("--out", type=Path, required=True, metavar="FILE",
                        help="the .npz to write (e.g. models/ptpnet_compact/routes.npz)")
    routes.add_argument("--json", action="store_true", help="print the summary as JSON")
    routes.set_defaults(func=run_routes)
    info = verbs.add_parser("info", help="counts per split and family, failures, size on disk")
    info.add_argument("root", type=Path, metavar="DIR", help="a dataset directory")
    info.add_argument("--json", action="store_true", help="print as JSON")
    info.set_defaults(func=run_info)


def _copy_arguments(parser: argparse.ArgumentParser, work: str) -> None:
    """The arguments of the verbs that write a relabelled copy of a dataset."""
    parser.add_argument("source", type=Path, metavar="DIR", help="a dataset directory")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="the new dataset's directory")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help=f"processes {work} in parallel (default 1)")
    parser.add_argument("--overwrite", action="store_true",
                        help="write into a directory that already holds a dataset")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _print_info(info: dict) -> None:
    from ptpnet_core.cli.output import print_table

    counts = info["counts"]
    width, height = info["resolution"]
    print(f"{info['root']}: {counts['shoes']} shoes, {counts['views']} views at "
          f"{width}x{height}, {info['size_bytes'] / 2**20:.1f} MiB")
    print_table([{"split": s, **c} for s, c in counts["per_split"].items()],
                ["split", "shoes", "views"])
    print_table([{"family": f, **c} for f, c in counts["per_family"].items()],
                ["family", "shoes", "views"])
    if info["failures"]:
        print(f"{len(info['failures'])} shoes skipped:")
        print_table(info["failures"], ["name", "split", "status", "reason"])


def run_make(args: argparse.Namespace) -> int:
    import time

    from ptpnet_core.cli.output import print_json
    from ptpnet_core.dataset import (
        DEFAULT_OUT_DIR,
        dataset_info,
        load_dataset_config,
        make_dataset,
    )

    config = load_dataset_config(args.config)
    out = args.out or DEFAULT_OUT_DIR
    start = time.perf_counter()
    make_dataset(config, out, workers=args.workers, progress=True, overwrite=args.overwrite)
    info = {**dataset_info(out), "seconds": time.perf_counter() - start}
    if args.json:
        print_json(info)
    else:
        _print_info(info)
        print(f"generated in {info['seconds']:.1f} s")
    return 0


def run_relabel(args: argparse.Namespace) -> int:
    from ptpnet_core.cli.output import print_json, print_table
    from ptpnet_core.consistent import ConsistencyConfig, relabel_dataset

    config = ConsistencyConfig() if args.candidates is None else ConsistencyConfig(
        candidates=args.candidates)
    summary = relabel_dataset(args.source, args.out, config, workers=args.workers,
                              overwrite=args.overwrite)
    if args.json:
        print_json(summary)
        return 0
    print(f"{args.out}: {summary['changed']} of {summary['shoes']} shoes now use another of "
          f"their plans ({summary['rounds']} rounds)")
    print_table([{"family": f, "before_mm": " ".join(f"{v:.0f}" for v in s["before_mm"]),
                  "after_mm": " ".join(f"{v:.0f}" for v in s["after_mm"])}
                 for f, s in summary["spread_per_waypoint"].items()],
                ["family", "before_mm", "after_mm"])
    return 0


def run_template(args: argparse.Namespace) -> int:
    from ptpnet_core.cli.output import print_json, print_table
    from ptpnet_core.route_template import TemplateConfig, template_dataset

    config = TemplateConfig() if args.max_templates is None else TemplateConfig(
        max_templates=args.max_templates)
    summary = template_dataset(args.source, args.out, args.families, config,
                               workers=args.workers, overwrite=args.overwrite)
    if args.json:
        print_json(summary)
        return 0
    print(f"{args.out}: {summary['changed']} of {summary['shoes']} shoes now follow a shared "
          "route")
    print_table([{"family": f, "templates": " ".join(s["templates"]),
                  "shoes": " ".join(str(v) for v in s["shoes_per_template"].values()),
                  "own_plan": s["kept_own_plan"],
                  "before_mm": " ".join(f"{v:.0f}" for v in s["spread_per_waypoint"]["before_mm"]),
                  "after_mm": " ".join(f"{v:.0f}" for v in s["spread_per_waypoint"]["after_mm"])}
                 for f, s in summary["families"].items()],
                ["family", "templates", "shoes", "own_plan", "before_mm", "after_mm"])
    return 0


def run_routes(args: argparse.Namespace) -> int:
    from collections import Counter

    from ptpnet_core.cli.output import print_json
    from ptpnet_core.dataset import load_manifest
    from ptpnet_core.routes import RouteLibrary

    library = RouteLibrary.from_manifest(load_manifest(args.source))
    path = library.save(args.out)
    summary = {"out": str(path), "routes": len(library), "waypoints": library.waypoints,
               "per_family": dict(sorted(Counter(library.families).items())),
               "bytes": path.stat().st_size}
    if args.json:
        print_json(summary)
    else:
        print(f"{path}: {len(library)} training routes of {library.waypoints} waypoints ("
              + ", ".join(f"{f} {c}" for f, c in summary["per_family"].items()) + ")")
    return 0


def run_info(args: argparse.Namespace) -> int:
    from ptpnet_core.cli.output import print_json
    from ptpnet_core.dataset import dataset_info

    info = dataset_info(args.root)
    if args.json:
        print_json(info)
    else:
        _print_info(info)
    return 0
