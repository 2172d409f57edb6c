"""``ptpnet plan --shoe NAME``: the RRT expert's trajectory for one shoe, printed (status, plan
time, 9 waypoints of 12 numbers in S) and optionally drawn as a PNG (side and top views)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ptpnet_core.cli.options import image_file, non_negative_int
from ptpnet_core.cli.output import print_json, print_table

_PANEL_PX = (640, 420)  # width, height of each view
_MARGIN_PX = 30


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan the RRT expert trajectory for a shoe",
                       description="Plan a hooking trajectory of the hook frame E in the shoe "
                                   "frame S with the RRT expert (config/planner.yaml).")
    p.add_argument("--shoe", required=True, metavar="NAME",
                   help="generated (pump_003) or scan name, or a shoe-model folder")
    p.add_argument("--seed", type=non_negative_int, default=0, help="planner seed (default 0)")
    p.add_argument("--config", type=Path, default=None,
                   help="planner YAML (default config/planner.yaml)")
    p.add_argument("--json", action="store_true", help="print the plan as JSON")
    p.add_argument("--png", type=image_file, default=None, metavar="FILE",
                   help="also draw side and top views of the plan into this PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import load_expert_config, make_checker, plan_expert

    shoe = resolve_shoe(args.shoe)
    config = load_expert_config(args.config)
    checker = make_checker(shoe, config)
    plan = plan_expert(shoe, config, args.seed, checker)
    if args.png is not None:
        import cv2

        args.png.parent.mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(args.png), draw_plan(shoe, plan, checker.hook)):
            raise OSError(f"could not write {args.png}")
    if args.json:
        print_json(plan.to_json())
    else:
        print(f"{plan.shoe} seed {plan.seed}: {plan.status} in {plan.plan_time_s:.3f} s, "
              f"{plan.collision_checks} collision checks ({plan.reason})")
        rows = [{"waypoint": i + 1, **{k: round(float(v), 4) for k, v in
                                       zip(("x", "y", "z", "r11", "r12", "r13", "r21", "r22",
                                            "r23", "r31", "r32", "r33"), w, strict=True)}}
                for i, w in enumerate(plan.to_json()["waypoints"])]
        if rows:
            print_table(rows)
    return 0 if plan.success else 1


def draw_plan(shoe, plan, hook) -> np.ndarray:
    """A BGR image: the side view (x right, z up) and the top view (x right, y up) of the
    shoe's point cloud with the hook's centreline at every waypoint (blue at the start to red at
    the lift) and the catch point's executed path."""
    import cv2

    points = shoe.points if len(shoe.points) else shoe.mesh.sample_points(
        20000, np.random.default_rng(0))
    points = points[np.random.default_rng(0).permutation(len(points))[:30000]]
    centreline = hook.centreline(0.002)
    hooks = [centreline @ T[:3, :3].T + T[:3, 3] for T in plan.waypoints_S]
    path = plan.dense_path_S[:, :3, 3] if len(plan.dense_path_S) else np.empty((0, 3))
    everything = np.concatenate([points, *hooks, path])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    panels = []
    for name, axes in (("side (x right, z up)", (0, 2)), ("top (x right, y up)", (0, 1))):
        w, h = _PANEL_PX
        span = np.maximum(hi[list(axes)] - lo[list(axes)], 1e-6)
        scale = min((w - 2 * _MARGIN_PX) / span[0], (h - 2 * _MARGIN_PX) / span[1])

        def px(xyz, axes=axes, scale=scale, w=w, h=h):
            u = (xyz[:, axes[0]] - lo[axes[0]]) * scale + _MARGIN_PX
            v = h - _MARGIN_PX - (xyz[:, axes[1]] - lo[axes[1]]) * scale
            return np.stack([u, v], axis=1).round().astype(np.int32)

        img = np.full((h, w, 3), 255, np.uint8)
        uv = np.clip(px(points), 0, [w - 1, h - 1])
        img[uv[:, 1], uv[:, 0]] = (150, 150, 150)
        if axes == (0, 2):
            table = px(np.array([[lo[0], 0, 0.0], [hi[0], 0, 0.0]]))
            cv2.line(img, tuple(table[0]), tuple(table[1]), (90, 60, 30), 1)
        if len(path):
            cv2.polylines(img, [px(path)], False, (0, 160, 0), 1, cv2.LINE_AA)
        thickness = max(1, round(2 * hook.rod_radius_m * scale))
        for i, line in enumerate(hooks):
            f = i / max(1, len(hooks) - 1)
            colour = (int(255 * (1 - f)), 40, int(255 * f))
            cv2.polylines(img, [px(line)], False, colour, thickness, cv2.LINE_AA)
            tip = px(plan.waypoints_S[i:i + 1, :3, 3])[0]
            cv2.putText(img, str(i + 1), (int(tip[0]) + 4, int(tip[1]) - 4),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
        cv2.putText(img, name, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
        panels.append(img)
    sheet = np.concatenate(panels, axis=1)
    title = f"{plan.shoe} seed {plan.seed}: {plan.status}, {plan.plan_time_s:.3f} s"
    cv2.putText(sheet, title, (8, sheet.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (0, 0, 0), 1, cv2.LINE_AA)
    return sheet
