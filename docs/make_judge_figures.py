"""Draw the pictures of ``docs/judge.md``: side and top views of four judged attempts on the
generated oxford_000: its expert plan (picked), the plan shifted 5 cm (near miss) and 3 cm
(penetrates the shoe) sideways, and the plan with the finger drawn back until only its last 6 mm
reach under the throat (slips off).

Run from the repository root: ``.venv/bin/python docs/make_judge_figures.py``. Writes
``docs/judge_<outcome>.png``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ptpnet_core import se3
from ptpnet_core.expert import load_expert_config, plan_expert, shoe_sdf
from ptpnet_core.hook import load_hook
from ptpnet_core.judge import densify_waypoints, judge_pick, load_judge_config
from ptpnet_core.shoegen import make_shoe

OUT = Path(__file__).resolve().parent
PX_PER_M = 1800
PANEL = (300, 640)  # height, width in pixels of one view
# Views: which S axes go right and up, and which point of S sits at the panel's centre.
VIEWS = {"side (x right, z up)": (0, 2, np.array([-0.03, 0.0, 0.075])),
         "top (x right, y up)": (0, 1, np.array([-0.03, 0.0, 0.0]))}


def withdrawn(shoe, plan, hook, tip_past_edge_m: float) -> np.ndarray:
    """The expert's approach to the goal, then back along the finger until the rod's end is
    ``tip_past_edge_m`` past the front edge of the opening, then a 0.20 m lift."""
    T = plan[-2].copy()
    T[0, 3] = (shoe.params["opening_x_max_m"] + tip_past_edge_m - hook.finger_tip()[0]
               - hook.rod_radius_m)
    lift = T.copy()
    lift[2, 3] += 0.2
    return np.concatenate([plan[:-1], T[None], lift[None]])


def shifted(plan, side_m: float) -> np.ndarray:
    out = plan.copy()
    out[:, 1, 3] += side_m
    return out


def to_px(points: np.ndarray, right: int, up: int, centre: np.ndarray) -> np.ndarray:
    h, w = PANEL
    u = (points[:, right] - centre[right]) * PX_PER_M + w / 2
    v = h / 2 - (points[:, up] - centre[up]) * PX_PER_M
    return np.stack([u, v], axis=1).round().astype(np.int32)


def draw_view(shoe, path_S, verdict, hook, name, right, up, centre) -> np.ndarray:
    h, w = PANEL
    img = np.full((h, w, 3), 255, np.uint8)
    # The shoe as its point cloud seen through: grey dots.
    for p in to_px(shoe.points, right, up, centre):
        cv2.circle(img, tuple(int(c) for c in p), 1, (170, 170, 170), -1)
    if up == 2:
        y0 = to_px(np.zeros((1, 3)), right, up, centre)[0, 1]
        cv2.line(img, (0, int(y0)), (w, int(y0)), (90, 60, 30), 2)  # the table top
    # The catch point's path: blue approach, green lift.
    k = verdict.end_of_approach_index
    track = to_px(path_S[:, :3, 3], right, up, centre)
    split = len(track) if k is None else k + 1
    cv2.polylines(img, [track[:split]], False, (200, 90, 20), 2)
    if split < len(track):
        cv2.polylines(img, [track[split - 1:]], False, (40, 160, 40), 2)
    # The hook's rod at the end of the approach, in red.
    centres, radius = hook.collision_spheres()
    end = path_S[split - 1]
    rod = to_px(se3.transform_points(end, centres), right, up, centre)
    for p in rod:
        cv2.circle(img, tuple(int(c) for c in p), max(1, int(radius * PX_PER_M)), (40, 40, 220),
                   -1)
    if verdict.contact_point_m is not None:
        c = to_px(np.asarray(verdict.contact_point_m)[None], right, up, centre)[0]
        cv2.drawMarker(img, tuple(int(v) for v in c), (0, 0, 0), cv2.MARKER_CROSS, 14, 2)
    cv2.putText(img, name, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> None:
    shoe = make_shoe("oxford", 0)
    hook = load_hook()
    config = load_judge_config()
    sdf = shoe_sdf(shoe, config.sdf_voxel_m)
    plan = plan_expert(shoe, load_expert_config(), 0).waypoints_S
    cases = {"picked": plan, "near_miss": shifted(plan, 0.05),
             "penetrates_shoe": shifted(plan, 0.03),
             "slips_off": withdrawn(shoe, plan, hook, 0.006)}
    for expected, waypoints in cases.items():
        path = densify_waypoints(waypoints, hook, config.max_step_m)
        verdict = judge_pick(shoe, np.eye(4), path, hook, config, sdf=sdf)
        if verdict.outcome.value != expected:
            raise RuntimeError(f"case {expected} was judged {verdict.outcome.value}: "
                               f"{verdict.message}")
        panels = [draw_view(shoe, path, verdict, hook, name, right, up, centre)
                  for name, (right, up, centre) in VIEWS.items()]
        sheet = np.concatenate(panels, axis=0)
        caption = np.full((44, PANEL[1], 3), 255, np.uint8)
        text = verdict.message if len(verdict.message) <= 100 else verdict.message[:97] + "..."
        cv2.putText(caption, f"{shoe.name}: {expected.upper()}", (8, 18),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(caption, text, (8, 36), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (60, 60, 60), 1,
                    cv2.LINE_AA)
        out = OUT / f"judge_{expected}.png"
        cv2.imwrite(str(out), np.concatenate([caption, sheet], axis=0),
                    [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"{out}: {verdict.message}")


if __name__ == "__main__":
    main()
