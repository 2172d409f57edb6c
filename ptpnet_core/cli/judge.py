"""``ptpnet judge``: execute a trajectory on a shoe placed on the table and say whether it picks
it (``ptpnet_core.judge``)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from ptpnet_core.cli.output import print_json, print_table
from ptpnet_core.errors import ConfigError

# Rotations read from a file may be rounded; within this of orthonormal they are projected onto
# SO(3), beyond it they are passed on unchanged for the judge to reject as non-rigid.
_ROUNDING_TOLERANCE = 1e-3


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "judge", help="judge whether a trajectory picks a shoe",
        description="Execute the trajectory (waypoints interpolated as the robot does) on a shoe "
                    "placed on the table and print the verdict: picked, or how it failed.")
    p.add_argument("--trajectory", type=Path, required=True, metavar="FILE",
                   help="JSON with 'waypoints': N lists of 12 numbers [x y z r11 .. r33], in "
                        "the shoe frame S unless 'frame' is 'W' (as 'ptpnet plan --json' prints)")
    p.add_argument("--shoe", required=True, metavar="NAME",
                   help="generated (pump_003) or scan name, or a shoe-model folder")
    p.add_argument("--pose", default="0,0,0", metavar="X,Y,YAW_DEG",
                   help="where the shoe sits on the table: S's origin at (X, Y) m in W, yawed "
                        "YAW_DEG degrees (default 0,0,0)")
    p.add_argument("--json", action="store_true", help="print the verdict as JSON")
    p.set_defaults(func=run)


def parse_pose(text: str):
    """(4, 4) ``T_W_S`` from ``"x,y,yaw_deg"``.

    :raises ConfigError: unless it is three finite numbers.
    """
    from ptpnet_core import se3

    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise ConfigError(f"--pose must be x,y,yaw_deg (three numbers), got {text!r}") from exc
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ConfigError(f"--pose must hold finite numbers, got {text!r}")
    return se3.make_transform(se3.rot_z(math.radians(yaw)), [x, y, 0.0])


def read_trajectory(path: Path):
    """``((N, 4, 4) poses of E, frame "S" or "W")`` from a trajectory JSON file.

    :raises ConfigError: if the file is unreadable, or lacks a list of 12-number waypoints.
    """
    import numpy as np

    from ptpnet_core import se3

    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read trajectory {path}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"trajectory {path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or "waypoints" not in data:
        raise ConfigError(f"trajectory {path} must be a JSON object with 'waypoints'")
    frame = data.get("frame", "S")
    if frame not in ("S", "W"):
        raise ConfigError(f"trajectory {path}: 'frame' must be 'S' or 'W', got {frame!r}")
    try:
        w = np.asarray(data["waypoints"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"trajectory {path}: 'waypoints' must be numbers: {exc}") from exc
    if w.ndim != 2 or w.shape[1] != se3.WAYPOINT_SIZE:
        raise ConfigError(f"trajectory {path}: 'waypoints' must be N lists of 12 numbers, got "
                          f"shape {w.shape}")
    # NaN or a wild rotation is passed through: the judge reports it as bad input.
    T = se3.make_transform(w[:, 3:].reshape(-1, 3, 3), w[:, :3])
    R = T[:, :3, :3]
    if np.isfinite(w).all():
        error = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
        rounded = (error <= _ROUNDING_TOLERANCE) & (np.linalg.det(R) > 0)
        T[rounded, :3, :3] = se3.project_to_so3(R[rounded])
    return T, frame


def run(args: argparse.Namespace) -> int:
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.hook import load_hook
    from ptpnet_core.judge import densify_waypoints, judge_pick, load_judge_config

    T_W_S = parse_pose(args.pose)
    poses, frame = read_trajectory(args.trajectory)
    shoe = resolve_shoe(args.shoe)
    hook = load_hook()
    config = load_judge_config()
    poses_W = T_W_S @ poses if frame == "S" else poses
    try:
        path_W = densify_waypoints(poses_W, hook, config.max_step_m)
    except ValueError:
        path_W = poses_W  # bad poses: the judge says what is wrong with them
    verdict = judge_pick(shoe, T_W_S, path_W, hook, config)
    if args.json:
        print_json(verdict.to_dict())
    else:
        print(verdict.message)
        print_table([{"figure": k, "value": v} for k, v in verdict.to_dict().items()
                     if k not in ("outcome", "message") and v is not None])
    return 0
