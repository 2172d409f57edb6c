"""``ptpnet bench motion``: IK (pinocchio) plus ruckig timing of one 9-waypoint hook
trajectory, from the robot's home configuration: the streamer's work for one trajectory.

The trajectory (:func:`pick_waypoints`) approaches a shoe at (0.5, 0, 0) in base_link from
above, tipping the finger down to enter the collar and levelling it at the goal inside the heel,
then lifts 0.2 m. Figures are the median and p95 over ``--n`` repetitions (default 50) of
``ik_ms``, ``timing_ms`` and ``total_ms`` (goal: total at most 10 ms), and the trajectory's
``max_deviation_m`` (FK of the setpoints against the planned Cartesian path, within
``path_bound_m``: the streamer's default, ``kinematics.DEFAULT_PATH_BOUND_M``) and
``duration_s``.

That trajectory is an easy one: fewer dense points and repair rounds than the network's
trajectories need, so the same work is also timed on them (``network_*``): the first ``--n``
(at most ``NETWORK_FRAMES``) held-out frames that ``ptpnet eval --seed`` renders, PtPNet on
the rendered mask, the depth-guided refinement, the camera pose of ``config/calibration.yaml``,
each solved once from home. Frames whose trajectory the arm cannot reach are counted, not
timed. Beside the planning times, ``network_path_duration_s_median`` is how long the arm takes
for the hook path (the motion's duration after the transfer from home).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

DEFAULT_REPETITIONS = 50
GOAL_TOTAL_MS = 10.0
NETWORK_FRAMES = 30


def pick_waypoints(shoe_xyz: tuple[float, float, float] = (0.5, 0.0, 0.0)) -> np.ndarray:
    """(9, 4, 4) T_base_E of a plausible hook pick for a shoe whose frame S sits at ``shoe_xyz``
    (metres, base_link, S aligned with base_link: toe along +x): descend from 0.3 m above the
    table behind the heel while the finger (x of E) tips down by up to 25°, level it with the
    catch point 6 cm above the table 2 cm behind the shoe's centre, then lift straight up
    0.2 m.
    """
    from ptpnet_core.se3 import make_transform, rot_y

    x0, y0, z0 = shoe_xyz
    # (dx, dz, pitch in degrees; positive pitch tips the finger down).
    table = [(-0.10, 0.30, 0.0), (-0.08, 0.24, 10.0), (-0.06, 0.18, 20.0), (-0.045, 0.13, 25.0),
             (-0.035, 0.09, 20.0), (-0.03, 0.065, 10.0), (-0.02, 0.06, 0.0), (-0.02, 0.16, 0.0),
             (-0.02, 0.26, 0.0)]
    return np.array([make_transform(rot_y(np.radians(pitch)), [x0 + dx, y0, z0 + dz])
                     for dx, dz, pitch in table])


def _stats(values: list[float]) -> tuple[float, float]:
    return float(np.median(values)), float(np.percentile(values, 95))


def network_trajectories(count: int, seed: int) -> tuple[list[np.ndarray], int]:
    """T_base_E waypoints of the shipped PtPNet (refined) on the first ``count`` held-out
    evaluation frames of ``seed``, and how many frames there were."""
    import torch

    from ptpnet_core.benchmarks.refine import evaluation_frames
    from ptpnet_core.evaluate import load_eval_config, load_setup
    from ptpnet_core.hook import load_hook
    from ptpnet_core.paths import models_dir
    from ptpnet_core.predictor import TrajectoryPredictor
    from ptpnet_core.refine import refine_trajectory

    config = load_eval_config()
    setup = load_setup(config)
    torch.set_num_threads(1)
    predictor = TrajectoryPredictor.from_checkpoint(models_dir() / "ptpnet_compact" / "model.pt")
    hook = load_hook(None)
    out, frames = [], 0
    for frame in evaluation_frames(config, setup, count, seed):
        frames += 1
        depth = np.where(frame.mask, frame.depth_m, 0.0).astype(np.float32)
        T = predictor.predict(frame.gray, depth, frame.mask, frame.camera.K)
        T = refine_trajectory(T, depth, frame.mask, frame.camera.K, hook, config.refine).trajectory
        out.append(setup.T_W_camera @ T)
    return out, frames


def _network_figures(robot, n: int, seed: int) -> dict:
    from ptpnet_core.errors import PtpnetError
    from ptpnet_core.timing import time_joint_path

    trajectories, frames = network_trajectories(min(n, NETWORK_FRAMES), seed)
    ik_ms, timing_ms, total_ms, dense, repairs, durations = [], [], [], [], [], []
    unreachable = 0
    for waypoints in trajectories:
        t0 = time.perf_counter()
        try:
            path = robot.solve_trajectory_ik(waypoints, robot.home)
            t1 = time.perf_counter()
            trajectory = time_joint_path(path, robot.limits)
        except PtpnetError:
            unreachable += 1
            continue
        t2 = time.perf_counter()
        ik_ms.append((t1 - t0) * 1e3)
        timing_ms.append((t2 - t1) * 1e3)
        total_ms.append((t2 - t0) * 1e3)
        dense.append(len(path.positions))
        repairs.append(trajectory.repair_rounds)
        durations.append(trajectory.duration_s - trajectory.path_start_s)
    figures: dict = {"network_frames": frames, "network_timed": len(total_ms),
                     "network_unreachable": unreachable}
    if total_ms:
        for name, values in (("ik_ms", ik_ms), ("timing_ms", timing_ms),
                             ("total_ms", total_ms)):
            figures[f"network_{name}_median"], figures[f"network_{name}_p95"] = _stats(values)
        figures["network_dense_points_median"] = float(np.median(dense))
        figures["network_repair_rounds_median"] = float(np.median(repairs))
        # How long the arm takes for the hook path itself (after the transfer from home).
        figures["network_path_duration_s_median"] = float(np.median(durations))
    return figures


def run(args: argparse.Namespace) -> dict:
    from ptpnet_core.kinematics import RobotModel
    from ptpnet_core.timing import time_joint_path

    n = DEFAULT_REPETITIONS if args.n is None else args.n
    robot = RobotModel.from_config()
    waypoints = pick_waypoints()
    ik_ms, timing_ms, total_ms, cpu_ms = [], [], [], []
    path = trajectory = None
    for _ in range(n):
        c0 = time.process_time()
        t0 = time.perf_counter()
        path = robot.solve_trajectory_ik(waypoints, robot.home)
        t1 = time.perf_counter()
        trajectory = time_joint_path(path, robot.limits)
        t2 = time.perf_counter()
        cpu_ms.append((time.process_time() - c0) * 1e3)
        ik_ms.append((t1 - t0) * 1e3)
        timing_ms.append((t2 - t1) * 1e3)
        total_ms.append((t2 - t0) * 1e3)
    figures: dict = {"repetitions": n}
    # CPU time beside wall time: on a shared machine the wall-clock figures include waiting.
    for name, values in (("ik_ms", ik_ms), ("timing_ms", timing_ms), ("total_ms", total_ms),
                         ("total_cpu_ms", cpu_ms)):
        figures[f"{name}_median"], figures[f"{name}_p95"] = _stats(values)
    figures.update({
        "goal_total_ms": GOAL_TOTAL_MS,
        "path_bound_m": path.max_dev_m,
        "max_deviation_m": trajectory.max_deviation_m,
        "duration_s": trajectory.duration_s,
        "path_duration_s": trajectory.duration_s - trajectory.path_start_s,
        "waypoints": len(waypoints),
        "dense_points": len(path.positions),
        "setpoints": len(trajectory.times),
        "control_rate_hz": trajectory.control_rate_hz,
        "repair_rounds": trajectory.repair_rounds,
    })
    figures.update(_network_figures(robot, n, getattr(args, "seed", 0) or 0))
    figures.update({"load_average_1min": os.getloadavg()[0], "cpu_count": os.cpu_count()})
    return figures
