"""``ptpnet experiments N``: rerun one of the paper's experiments in simulation.

Experiment N lives in ``ptpnet_core.experiment<N>`` and exposes ``run(args) -> dict`` (the
figures, JSON-ready) and ``table(figures) -> list[dict]`` (rows for people). To add one, write
that module and list it in ``EXPERIMENTS``.
"""

from __future__ import annotations

import argparse
import importlib

from ptpnet_core.cli.options import non_negative_int
from ptpnet_core.cli.output import print_json, print_table
from ptpnet_core.errors import ConfigError

EXPERIMENTS = {
    "1": "comparison of training trajectories: each shoe's expert trajectory executed on every "
         "shoe at one fixed pose (success-rate matrix)",
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiments", help="rerun one of the paper's experiments in simulation",
                       description="The paper's experiments in simulation. "
                       + "; ".join(f"{k}: {v}" for k, v in EXPERIMENTS.items()))
    p.add_argument("experiment", choices=sorted(EXPERIMENTS), help="which experiment")
    p.add_argument("--trials", type=int, default=None,
                   help="attempts per cell (default from config/judge.yaml)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the placement errors")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.trials is not None and args.trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {args.trials}")
    module = importlib.import_module(f"ptpnet_core.experiment{args.experiment}")
    figures = module.run(args)
    if args.json:
        print_json(figures)
    else:
        print_table(module.table(figures))
    return 0
