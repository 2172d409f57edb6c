"""``ptpnet cell``: run the simulated cell (every node its own process) and pick N times.

The runner is ``python -m ptpnet_ros.cell``, the ROS client side; this verb never imports rclpy
(``ptpnet_core`` does not), so it replaces itself with the runner (``exec``, the same
arguments): Ctrl-C, a supervisor's SIGTERM and a script's ``kill -INT`` then reach the runner
itself, which stops every node. (As a child process it did not: a SIGTERM ended only this front
end and left the whole graph running.) The arguments are defined here, once, for both.
"""

from __future__ import annotations

import argparse
import os
import sys

from ptpnet_core.cli.options import domain_id, non_negative_int, positive_number

#: Every node of the cell, in start order (perception first, the service last).
CELL_NODES = ("sim_camera", "rgbd_ingest", "segmentation", "inference", "camera_to_robot",
              "trajectory_streamer", "sim_arm", "pick_coordinator")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The runner's options (shared by ``ptpnet cell`` and ``python -m ptpnet_ros.cell``)."""
    parser.add_argument("--picks", type=non_negative_int, default=10,
                        help="picks to make (default 10; 0: only start and stop the graph)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the simulated scenes")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--serve", action="store_true",
                        help="make no picks: keep the graph up until Ctrl-C, on ROS_DOMAIN_ID "
                             "(or --domain-id), for /pick_shoe and /plan_shoe to be called "
                             "from elsewhere (ptpnet pick); what a launch file would do "
                             "(--picks and --timeout do not apply)")
    parser.add_argument("--timeout", type=positive_number, default=120.0,
                        help="longest wait for one /pick_shoe answer, seconds (default 120)")
    parser.add_argument("--startup-timeout", type=positive_number, default=120.0,
                        help="longest wait for every node to come up, seconds (default 120)")
    parser.add_argument("--log-dir", default="out/cell/logs",
                        help="folder for the node logs, one file per node (default "
                             "out/cell/logs)")
    parser.add_argument("--ptpnet-model", default="",
                        help="PtPNet checkpoint (default models/ptpnet_compact/model.pt)")
    parser.add_argument("--unet-model", default="",
                        help="UNet checkpoint (default models/unet/model.pt)")
    parser.add_argument("--without", action="append", default=[], choices=CELL_NODES,
                        metavar="NODE", help="do not start NODE (repeatable), e.g. to see how "
                                             "the cell fails without it")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="override a node parameter (repeatable), e.g. "
                             "sim_camera:fps:=10.0")
    parser.add_argument("--domain-id", type=domain_id, default=None,
                        help="ROS_DOMAIN_ID of the cell (default: one derived from the "
                             "process id, so that runs going on at once do not meet; with "
                             "--serve, ROS_DOMAIN_ID or 0)")


def to_argv(args: argparse.Namespace) -> list[str]:
    """The command line that :func:`add_arguments` parses back into ``args``."""
    argv = ["--picks", str(args.picks), "--seed", str(args.seed), "--timeout", str(args.timeout),
            "--startup-timeout", str(args.startup_timeout), "--log-dir", args.log_dir,
            "--ptpnet-model", args.ptpnet_model, "--unet-model", args.unet_model]
    if args.json:
        argv.append("--json")
    if args.serve:
        argv.append("--serve")
    for node in args.without:
        argv += ["--without", node]
    for param in args.param:
        argv += ["--param", param]
    if args.domain_id is not None:
        argv += ["--domain-id", str(args.domain_id)]
    return argv


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cell", help="run the simulated cell and pick shoes",
                       description="Start every node of the cell as its own process (simulated "
                                   "camera and arm), call /pick_shoe --picks times and print the "
                                   "success rate and per-stage latencies; shuts everything down "
                                   "cleanly, also on Ctrl-C.")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    exec_module("ptpnet_ros.cell", to_argv(args))
    return 1  # not reached: exec_module does not return


def exec_module(module: str, argv: list[str]) -> None:
    """Replace this process with ``python -m MODULE ARGV`` (the same interpreter)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, "-m", module, *argv])
