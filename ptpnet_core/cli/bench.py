"""``ptpnet bench TARGET``: benchmarks. Each target is ``ptpnet_core.benchmarks.<target>.run``,
a function of the parsed arguments returning a dict of figures (medians, rates, peak memory)."""

from __future__ import annotations

import argparse
import importlib

from ptpnet_core.cli.options import non_negative_int, positive_int
from ptpnet_core.cli.output import print_json, print_table

TARGETS = {
    "render": "views per second at 640x480 and the 216-view rig capture time",
    "plan": "RRT expert plan time, success rate and collision checks per second",
    "inference": "PtPNet latency at batch 1, compact and densenet169 in one run",
    "completion": "depth-guided mask completion and the zoomed second pass per frame, beside "
                  "the UNet's own pass",
    "refine": "depth-guided clearance refinement per frame, beside PtPNet's predict",
    "motion": ("IK plus ruckig timing of one 9-waypoint hook trajectory (goal total <= 10 ms), "
               "and of the network's trajectories on held-out frames"),
    "latency": "image stamp to trajectory and to the first setpoint at 30 Hz, nodes as processes",
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and print its figures",
                       description="Benchmarks: " + "; ".join(f"{k}: {v}"
                                                              for k, v in TARGETS.items()))
    p.add_argument("target", choices=sorted(TARGETS))
    p.add_argument("--n", type=positive_int, default=None,
                   help="repetitions (target-specific default)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="random seed")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f"ptpnet_core.benchmarks.{args.target}")
    figures = module.run(args)
    if args.json:
        print_json(figures)
    else:
        print_table([{"figure": k, "value": v} for k, v in figures.items()
                     if not isinstance(v, (dict, list))])
    return 0
