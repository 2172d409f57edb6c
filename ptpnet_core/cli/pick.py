"""``ptpnet pick``: call ``/pick_shoe`` (or ``/plan_shoe``) once on a running graph and print
the answer, what ``ros2 service call /pick_shoe std_srvs/srv/Trigger`` does where the ``ros2``
CLI is installed (it is not on PyPI). The graph is one the user started: ``ptpnet cell
--serve``, or the nodes run one by one.

The client is ``python -m ptpnet_ros.call``; as for ``ptpnet cell``, this verb never imports
rclpy itself, and the arguments are defined here once for both.
"""

from __future__ import annotations

import argparse

from ptpnet_core.cli.cell import exec_module
from ptpnet_core.cli.options import domain_id, positive_number


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plan", action="store_true",
                        help="call /plan_shoe: plan the pick and move nothing")
    parser.add_argument("--reset", action="store_true",
                        help="call /sim_camera/reset first (a new simulated scene)")
    parser.add_argument("--timeout", type=positive_number, default=120.0,
                        help="longest wait for the answer, seconds (default 120)")
    parser.add_argument("--service-wait", type=positive_number, default=10.0,
                        help="longest wait for the service to be there, seconds (default 10)")
    parser.add_argument("--domain-id", type=domain_id, default=None,
                        help="ROS domain of the graph (default: ROS_DOMAIN_ID, else 0)")
    parser.add_argument("--namespace", type=ros_namespace, default="/",
                        help="namespace the graph's nodes run in (-r __ns:=...; default /)")
    parser.add_argument("--json", action="store_true", help="print the answer as JSON")


def ros_namespace(text: str) -> str:
    """``type=`` for ``--namespace``: an absolute ROS namespace, returned without a trailing
    slash ("/" for the root)."""
    name = text[:-1] if len(text) > 1 and text.endswith("/") else text
    tokens = name[1:].split("/") if name != "/" else []
    if not name.startswith("/") or "//" in text or any(
            not token or not (token[0].isalpha() or token[0] == "_")
            or not all(c.isalnum() or c == "_" for c in token) for token in tokens):
        raise argparse.ArgumentTypeError(
            f"must be an absolute ROS namespace such as /cell2, got {text!r}")
    return name


def to_argv(args: argparse.Namespace) -> list[str]:
    argv = ["--timeout", str(args.timeout), "--service-wait", str(args.service_wait),
            "--namespace", args.namespace]
    for flag in ("plan", "reset", "json"):
        if getattr(args, flag):
            argv.append(f"--{flag}")
    if args.domain_id is not None:
        argv += ["--domain-id", str(args.domain_id)]
    return argv


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("pick", help="call /pick_shoe (or /plan_shoe) on a running graph",
                       description="Call /pick_shoe once on a running graph (ptpnet cell "
                                   "--serve, or the nodes started one by one) and print the "
                                   "answer. Exit status 0 when the pick (or plan) succeeded, 1 "
                                   "when it was answered with a failure, 2 when the service "
                                   "was not there or did not answer in time.")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Replaced by the client (as ``ptpnet cell`` is by its runner), so that signals reach it.
    exec_module("ptpnet_ros.call", to_argv(args))
    return 1  # not reached
