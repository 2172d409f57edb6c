"""``ptpnet bench latency``: image stamp to ``/ptpnet/trajectory`` and to the first streamed
setpoint at 30 Hz, and whether inference keeps up, with every node its own process.

The measurement is ROS work, and ``ptpnet_core`` never imports rclpy, so this target runs
``python -m ptpnet_ros.latency_bench --json`` (see that module for the figures) and returns its
JSON; the nodes' progress and errors appear on stderr. ``--n`` is the least number of frames
(default 150; the bench goes on until 100 executions have given a first-setpoint figure, about
50 s), ``--seed`` the scene's seed; the models are the shipped ones (``models/``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from ptpnet_core.errors import PtpnetError

DEFAULT_FRAMES = 150


class BenchError(PtpnetError, RuntimeError):
    """The latency bench's runner failed (the message carries its exit status)."""


def run(args: argparse.Namespace) -> dict:
    frames = DEFAULT_FRAMES if args.n is None else args.n
    command = [sys.executable, "-m", "ptpnet_ros.latency_bench", "--json",
               "--frames", str(frames), "--seed", str(args.seed)]
    result = subprocess.run(command, stdout=subprocess.PIPE, text=True, check=False)
    if result.returncode != 0:
        raise BenchError(f"python -m ptpnet_ros.latency_bench exited with status "
                         f"{result.returncode} (its reason is printed above)")
    return json.loads(result.stdout)
