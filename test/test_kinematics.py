"""Robot kinematics: FK against pinocchio's own frame placement, IK round trips over many random
configurations, the densified Cartesian-path IK, its failure messages, robot.yaml and the camera
calibration."""

from __future__ import annotations

import itertools
import math
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from ptpnet_core import se3
from ptpnet_core.benchmarks.motion import pick_waypoints
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.kinematics import (
    IKStatus,
    RobotModel,
    UnreachableError,
    _SegmentInterpolator,
    load_calibration,
    resolve_urdf,
)
from ptpnet_core.paths import config_dir
from ptpnet_core.se3 import interpolate_poses, is_rotation, make_transform, rot_y, rot_z
from ptpnet_core.timing import time_joint_path

# A hook mount that does not depend on hook.yaml: E 0.2 m out along the flange's z, turned so
# that E's z points back up the shaft (as the real mount).
OFFSET_MOUNT = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.2])


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.from_config()


@pytest.fixture(scope="module")
def offset_robot() -> RobotModel:
    return RobotModel.from_config(hook=OFFSET_MOUNT)


def random_configurations(robot: RobotModel, rng: np.random.Generator, n: int) -> np.ndarray:
    """Joint vectors uniform within the limits, wrists kept to one turn, away from
    singularities (smallest singular value of the hook Jacobian above 0.05)."""
    import pinocchio as pin

    lower = np.maximum(robot.limits.lower, -math.pi)
    upper = np.minimum(robot.limits.upper, math.pi)
    out = []
    while len(out) < n:
        q = rng.uniform(lower, upper)
        J = pin.computeFrameJacobian(robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL)
        if np.linalg.svd(J, compute_uv=False).min() > 0.05:
            out.append(q)
    return np.array(out)


def test_fk_matches_pinocchio_frame_placement(robot):
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(resolve_urdf(
        "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")))
    data = model.createData()
    tool0 = model.getFrameId("tool0")
    base = model.getFrameId("base_link")
    rng = np.random.default_rng(1)
    Q = rng.uniform(robot.limits.lower, robot.limits.upper, size=(50, 6))
    batch = robot.fk_batch(Q)
    positions = robot.fk_tool_points(Q)[:, 0]  # the fast path; tool point 0 is E's origin
    for q, T_batch, p in zip(Q, batch, positions, strict=True):
        pin.framesForwardKinematics(model, data, q)
        expected = (np.linalg.inv(data.oMf[base].homogeneous) @ data.oMf[tool0].homogeneous
                    @ robot.T_flange_E)
        np.testing.assert_allclose(robot.fk(q), expected, atol=1e-12)
        np.testing.assert_allclose(T_batch, expected, atol=1e-12)
        np.testing.assert_allclose(p, expected[:3, 3], atol=1e-12)
        np.testing.assert_allclose(robot.fk_flange(q), data.oMf[tool0].homogeneous, atol=1e-12)
    # The UR5's chain of RY/RZ joints takes the compiled chain kernel; pinocchio's per-row
    # loop, kept for other chains, gives the same points (one row and many).
    assert robot._chain_fk is not None
    compiled = robot.fk_tool_points(Q)
    single = robot.fk_tool_points(Q[:1])
    chain, robot._chain_fk = robot._chain_fk, None
    try:
        np.testing.assert_allclose(robot.fk_tool_points(Q), compiled, atol=1e-12)
        np.testing.assert_allclose(robot.fk_tool_points(Q[:1]), single, atol=1e-12)
    finally:
        robot._chain_fk = chain


def test_compiled_ik_and_pinocchio_ik_agree(robot):
    """The kernel's LM (position and rotation-log error, exact Jacobian) and pinocchio's (SE(3)
    log) both reach the target from the same seeds, onto the same solution."""
    rng = np.random.default_rng(3)
    chain = robot._chain_fk
    for _ in range(20):
        q_goal = np.clip(robot.home + rng.normal(0.0, 0.4, 6), robot.limits.lower,
                         robot.limits.upper)
        T = robot.fk(q_goal)
        seed = q_goal + rng.normal(0.0, 0.15, 6)
        fast = robot.solve_ik(T, seed)
        robot._chain_fk = None
        try:
            slow = robot.solve_ik(T, seed)
        finally:
            robot._chain_fk = chain
        assert fast.success and slow.success, (fast.reason, slow.reason)
        # Both iterate to 2 % of the tolerances (1e-5 m here), which leaves the joints within
        # a few 1e-5 rad of each other, not bit for bit.
        np.testing.assert_allclose(fast.q, slow.q, atol=3e-4)
        assert fast.iterations == slow.iterations
        # The reported errors are the reached pose's, measured apart from the solver.
        reached = robot.fk(fast.q)
        assert abs(np.linalg.norm(reached[:3, 3] - T[:3, 3]) - fast.position_error_m) < 1e-9
        assert fast.position_error_m <= 0.02 * robot.ik.position_tolerance_m


def test_rotation_log_kernel_matches_pinocchio_at_zero_and_near_pi():
    import pinocchio as pin

    from ptpnet_core.chain_kernels import log3

    rng = np.random.default_rng(0)
    out = np.empty(3)
    for angle in (0.0, 1e-9, 1e-5, 0.3, 2.0, np.pi - 1e-3, np.pi - 1e-6, np.pi):
        for _ in range(5):
            axis = rng.normal(size=3)
            R = pin.exp3(axis / np.linalg.norm(axis) * angle)
            theta = log3(R, out)
            assert abs(theta - angle) < 1e-9
            # Exactly at π both ±axis are the log; compare the rotations they give.
            np.testing.assert_allclose(pin.exp3(out), R, atol=1e-9)
            if angle < np.pi - 1e-3:
                np.testing.assert_allclose(out, pin.log3(R), atol=1e-9)


def test_hook_mount_from_hook_yaml_and_from_an_array(robot, offset_robot):
    from ptpnet_core.hook import load_hook

    np.testing.assert_allclose(robot.T_flange_E, load_hook().T_flange_E)
    q = robot.home
    np.testing.assert_allclose(offset_robot.fk(q), robot.fk_flange(q) @ OFFSET_MOUNT, atol=1e-12)


def test_home_holds_the_hook_above_the_table_in_front_of_the_robot(robot):
    T = robot.fk(robot.home)
    assert 0.3 < T[0, 3] < 0.6 and abs(T[1, 3]) < 0.05 and 0.25 < T[2, 3] < 0.45
    # E's z (up the shaft) points up and the finger (x of E) along +x of base_link.
    assert T[2, 2] > 0.99 and T[0, 0] > 0.99
    assert robot.fk_flange(robot.home)[2, 3] > T[2, 3]


def test_limits_come_from_the_urdf_narrowed_by_robot_yaml(robot):
    assert robot.joint_names[0] == "shoulder_pan_joint" and len(robot.joint_names) == 6
    np.testing.assert_allclose(robot.limits.upper[:3], [math.pi, 0.0, math.pi])
    np.testing.assert_allclose(robot.limits.lower[3:], -2 * math.pi)
    assert (robot.limits.velocity <= 1.5).all() and (robot.limits.jerk >= 20).all()


@pytest.mark.parametrize("perturbation", [0.05, 0.2])
def test_ik_round_trip_from_perturbed_seeds(robot, perturbation):
    rng = np.random.default_rng(2)
    Q = random_configurations(robot, rng, 150)
    tol_r = math.radians(robot.ik.rotation_tolerance_deg)
    for q in Q:
        target = robot.fk(q)
        seed = q + rng.uniform(-perturbation, perturbation, 6)
        result = robot.solve_ik(target, seed)
        assert result.success, (q, result.reason)
        reached = robot.fk(result.q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) <= robot.ik.position_tolerance_m
        angle = math.acos(np.clip((np.trace(reached[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1))
        assert angle <= tol_r
        assert result.position_error_m == pytest.approx(
            np.linalg.norm(reached[:3, 3] - target[:3, 3]), abs=1e-12)
        assert (result.q >= robot.limits.lower).all() and (result.q <= robot.limits.upper).all()
        # Seeded close to a solution, it returns that solution (the same IK branch).
        assert np.abs(result.q - q).max() < 1e-3


def test_ik_reports_out_of_reach_and_rejects_bad_targets(robot):
    far = make_transform(np.eye(3), [2.0, 0.0, 0.3])
    result = robot.solve_ik(far, robot.home)
    assert result.status is IKStatus.OUT_OF_REACH and not result.success
    assert result.reason.startswith("out of reach: ")
    with pytest.raises(GeometryError, match="NaN"):
        robot.solve_ik(np.full((4, 4), np.nan), robot.home)
    with pytest.raises(GeometryError, match="not a rigid transform"):
        robot.solve_ik(np.diag([2.0, 1.0, 1.0, 1.0]), robot.home)
    with pytest.raises(GeometryError, match="IK seed"):
        robot.solve_ik(robot.fk(robot.home), np.zeros(5))


def test_segment_interpolation_is_se3_interpolate_poses():
    rng = np.random.default_rng(3)
    import pinocchio as pin

    from ptpnet_core.se3 import sample_uniform_poses

    A = sample_uniform_poses(rng, 40, [-1, -1, -1], [1, 1, 1])
    B = sample_uniform_poses(rng, 40, [-1, -1, -1], [1, 1, 1])
    for T_a, T_b in zip(A, B, strict=True):
        interpolator = _SegmentInterpolator(T_a, T_b, pin)
        for s in (0.0, 0.17, 0.5, 0.93, 1.0):
            np.testing.assert_allclose(interpolator(s), interpolate_poses(T_a, T_b, s)[0],
                                       atol=1e-9)


def _distance_to_planned_path(p: np.ndarray, W: np.ndarray) -> float:
    """Slow reference: distance of one point to the polyline of the waypoint positions."""
    best = math.inf
    for a, b in itertools.pairwise(W[:, :3, 3]):
        d = b - a
        s = 0.0 if d @ d == 0 else min(max((p - a) @ d / (d @ d), 0.0), 1.0)
        best = min(best, float(np.linalg.norm(p - (a + s * d))))
    return best


def test_trajectory_ik_follows_the_planned_path_within_the_bound(robot):
    W = pick_waypoints()
    path = robot.solve_trajectory_ik(W, robot.home, max_dev_m=0.005)
    assert len(path.positions) == len(path.poses_base) == len(path.segment)
    np.testing.assert_array_equal(path.waypoint_rows[[0, -1]], [0, len(path.positions) - 1])
    # Every waypoint is a dense point, solved within tolerance.
    for i, row in enumerate(path.waypoint_rows):
        np.testing.assert_allclose(path.poses_base[row], W[i])
    for q, T in zip(path.positions, path.poses_base, strict=True):
        assert np.linalg.norm(robot.fk(q)[:3, 3] - T[:3, 3]) <= robot.ik.position_tolerance_m
    # Dense targets lie on the planned segments (translation linear, slerp).
    for T, i in zip(path.poses_base, path.segment, strict=True):
        a, b = W[i, :3, 3], W[i + 1, :3, 3]
        s = float((T[:3, 3] - a) @ (b - a) / ((b - a) @ (b - a)))
        np.testing.assert_allclose(T, interpolate_poses(W[i], W[i + 1], s)[0], atol=1e-9)
    # The joint-space lines between dense points, sampled finely, stay within the bound.
    steps = np.linspace(0.0, 1.0, 21)
    for q0, q1 in zip(path.positions[:-1], path.positions[1:], strict=True):
        for p in robot.fk_batch(q0 + steps[:, None] * (q1 - q0))[:, :3, 3]:
            assert _distance_to_planned_path(p, W) <= 0.005
        assert np.abs(q1 - q0).max() <= robot.ik.max_joint_step_rad


@pytest.mark.parametrize("repeated", [0, 3, 6, 7])
def test_trajectory_ik_passes_a_waypoint_given_twice(robot, repeated):
    # A zero-length segment's step has no length; the segment after it once started from a
    # zero step that never advanced, and the streamer hung on such a trajectory (a stop
    # request then went unanswered). Run in a thread so that a hang fails instead of blocking.
    W = pick_waypoints()
    W[repeated + 1] = W[repeated]
    solved = []
    worker = threading.Thread(target=lambda: solved.append(
        robot.solve_trajectory_ik(W, robot.home)), daemon=True)
    worker.start()
    worker.join(120)
    assert solved, "solve_trajectory_ik did not return"
    path = solved[0]
    for i, row in enumerate(path.waypoint_rows):
        np.testing.assert_allclose(path.poses_base[row], W[i])
    rows = path.waypoint_rows
    np.testing.assert_allclose(path.positions[rows[repeated + 1]], path.positions[rows[repeated]],
                               atol=1e-6)
    timed = time_joint_path(path, robot.limits)
    np.testing.assert_allclose(timed.positions[-1], path.positions[-1], atol=1e-9)


def test_trajectory_ik_densifies_where_the_joint_line_would_stray(robot):
    W = pick_waypoints()
    loose = robot.solve_trajectory_ik(W, robot.home, max_dev_m=0.02)
    tight = robot.solve_trajectory_ik(W, robot.home, max_dev_m=0.001)
    assert len(tight.positions) > len(loose.positions) >= len(W)
    steps = np.linspace(0.0, 1.0, 21)
    for q0, q1 in zip(tight.positions[:-1], tight.positions[1:], strict=True):
        worst = max(_distance_to_planned_path(p, W)
                    for p in robot.fk_batch(q0 + steps[:, None] * (q1 - q0))[:, :3, 3])
        assert worst <= 0.001


def test_trajectory_ik_is_seeded_by_the_previous_solution(robot):
    W = pick_waypoints()
    path = robot.solve_trajectory_ik(W, robot.home)
    # The chain: each dense point is the IK solution seeded by the point before it.
    for k in range(1, len(path.positions)):
        again = robot.solve_ik(path.poses_base[k], path.positions[k - 1])
        np.testing.assert_allclose(again.q, path.positions[k], atol=1e-9)
    # A start state a little different lands on the same branch, and the wrist is not flipped.
    nudged = robot.solve_trajectory_ik(W, robot.home + 0.05)
    np.testing.assert_allclose(nudged.positions[nudged.waypoint_rows],
                               path.positions[path.waypoint_rows], atol=1e-3)
    # Many placements of the same pick in the workspace: continuous joint paths throughout.
    rng = np.random.default_rng(4)
    for _ in range(10):
        x, y, yaw = rng.uniform(0.4, 0.6), rng.uniform(-0.2, 0.2), rng.uniform(-1.5, 1.5)
        placed = make_transform(rot_z(yaw), [x, y, 0.0]) @ pick_waypoints((0.0, 0.0, 0.0))
        p = robot.solve_trajectory_ik(placed, robot.home)
        assert np.abs(np.diff(p.positions, axis=0)).max() <= robot.ik.max_joint_step_rad
        assert np.abs(p.positions[0] - robot.home).max() < 2.0


def test_unreachable_waypoint_names_index_position_and_reason(robot):
    W = pick_waypoints()
    W[4] = make_transform(np.eye(3), [2.0, 0.1, 0.3])
    with pytest.raises(UnreachableError) as info:
        robot.solve_trajectory_ik(W, robot.home)
    message = str(info.value)
    assert "waypoint 4 of 9 at (2.000, 0.100, 0.300) m in base_link" in message
    assert "is unreachable: out of reach: the flange would be" in message
    first = pick_waypoints()
    first[0] = make_transform(np.eye(3), [0.0, 2.0, 0.0])
    with pytest.raises(UnreachableError, match=r"waypoint 0 of 9 at \(0.000, 2.000, 0.000\)"):
        robot.solve_trajectory_ik(first, robot.home)


def test_unconverged_waypoint_reports_the_residual(robot):
    # Just beyond the arm's real reach, inside the triangle-inequality bound: LM stalls.
    W = pick_waypoints()
    W[8] = make_transform(rot_y(math.pi / 2), [0.95, 0.1, 0.2])
    with pytest.raises(UnreachableError) as info:
        robot.solve_trajectory_ik(W, robot.home)
    message = str(info.value)
    assert "waypoint 8 of 9" in message and "from waypoint 7" in message
    assert "no convergence, residual" in message and " mm and " in message


def test_nan_or_non_rigid_waypoint_is_named(robot):
    W = pick_waypoints()
    W[3, 1, 3] = np.nan
    with pytest.raises(GeometryError, match="waypoint 3 of 9 contains NaN or inf"):
        robot.solve_trajectory_ik(W, robot.home)
    W = pick_waypoints()
    W[5, :3, :3] *= 1.1
    with pytest.raises(GeometryError, match="waypoint 5 of 9 is not a rigid transform"):
        robot.solve_trajectory_ik(W, robot.home)
    with pytest.raises(GeometryError, match=r"shape \(N, 4, 4\)"):
        robot.solve_trajectory_ik(np.zeros((9, 12)), robot.home)
    with pytest.raises(GeometryError, match="q_start"):
        robot.solve_trajectory_ik(pick_waypoints(), [0.0, np.nan, 0, 0, 0, 0])


# -- robot.yaml ------------------------------------------------------------------------------

def _robot_yaml(tmp_path: Path, **changes) -> Path:
    data = yaml.safe_load((config_dir() / "robot.yaml").read_text())
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(("changes", "message"), [
    ({"max_jerk": None}, r"robot field\(s\) missing: max_jerk"),
    ({"payload": 3}, r"unknown robot field\(s\): payload"),
    ({"max_velocity": [1.0, 1.0]}, "'max_velocity' must be a list of 6 finite numbers"),
    ({"max_acceleration": [3.0, 3.0, 3.0, 3.0, 3.0, -1.0]}, "'acceleration' must be positive"),
    ({"joint_names": ["a", "b", "c", "d", "e", "f"]}, "joint_names must be the URDF's"),
    ({"flange_frame": "flange"}, "has no frame 'flange'"),
    ({"urdf": "package://example-robot-data/robots/none.urdf"}, "cannot find URDF"),
    ({"urdf": "missing.urdf"}, "missing.urdf does not exist"),
    ({"home": [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]}, "home .* must lie within the joint limits"),
    ({"ik": {"max_iterations": 0}}, "ik max_iterations must be a positive integer"),
    ({"ik": {"densify_share": 1.5}}, r"ik densify_share must be in \(0, 1\]"),
    ({"ik": {"tolerance": 1}}, "robot field 'ik' must be a mapping with keys among"),
])
def test_robot_yaml_errors_name_the_field(tmp_path, changes, message):
    with pytest.raises(ConfigError, match=message) as info:
        RobotModel.from_config(_robot_yaml(tmp_path, **changes), hook=OFFSET_MOUNT)
    assert str(tmp_path / "robot.yaml") in str(info.value)


def test_robot_yaml_accepts_a_urdf_path_and_rejects_a_bad_mount(tmp_path):
    urdf = resolve_urdf("package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")
    assert urdf.name == "ur5_robot.urdf" and urdf.is_file()
    robot = RobotModel.from_config(_robot_yaml(tmp_path, urdf=str(urdf)), hook=OFFSET_MOUNT)
    assert robot.urdf_path == urdf
    with pytest.raises(ConfigError, match="hook mount T_flange_E"):
        RobotModel.from_config(hook=np.eye(4) * 2)
    with pytest.raises(ConfigError, match="cannot read robot file"):
        RobotModel.from_config(tmp_path / "none.yaml")


# -- calibration -----------------------------------------------------------------------------

def test_default_calibration_looks_down_at_the_workspace():
    T = load_calibration()
    assert is_rotation(T[:3, :3]) and np.allclose(T[3], [0, 0, 0, 1])
    camera, forward = T[:3, 3], T[:3, 2]
    assert forward[2] < -0.5
    # The optical axis meets the table (z = 0) inside the shoe workspace, 0.6-0.7 m away.
    hit = camera + forward * (-camera[2] / forward[2])
    assert 0.35 <= hit[0] <= 0.65 and -0.25 <= hit[1] <= 0.25
    assert 0.6 <= np.linalg.norm(hit - camera) <= 0.75
    # Image "down" (y of the optical frame) points down in the world.
    assert T[2, 1] < 0


def _calibration(tmp_path: Path, value) -> Path:
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(value))
    return path


def test_calibration_as_a_matrix_round_trips(tmp_path):
    T = load_calibration()
    again = load_calibration(_calibration(tmp_path, {"T_base_camera": {"matrix": T.tolist()}}))
    np.testing.assert_allclose(again, T)


@pytest.mark.parametrize(("value", "message"), [
    ({"T_base_camera": {"translation": [0, 0, 1], "rotation_xyzw": [0, 0, 0, 2]}},
     "must be a unit quaternion"),
    ({"T_base_camera": {"translation": [0, 0], "rotation_xyzw": [0, 0, 0, 1]}},
     "'translation' must be a list of 3 finite numbers"),
    ({"T_base_camera": {"translation": [0, float("nan"), 0], "rotation_xyzw": [0, 0, 0, 1]}},
     "'translation' must be a list of 3 finite numbers"),
    ({"T_base_camera": {"matrix": np.diag([1.0, 1.0, 2.0, 1.0]).tolist()}}, "must be rigid"),
    ({"T_base_camera": {"matrix": [[float("nan")] * 4] * 4}}, "contains NaN or inf"),
    ({"T_base_camera": {"matrix": np.eye(3).tolist()}}, "must be 4x4"),
    ({"T_base_camera": {"translation": [0, 0, 1]}}, "needs exactly 'translation' and"),
    ({"camera": {}}, "with a 'T_base_camera' entry"),
    ({"T_base_camera": {"matrix": np.eye(4).tolist()}, "parent_frame": "world"},
     "'parent_frame' must be 'base_link'"),
])
def test_calibration_errors_name_the_field(tmp_path, value, message):
    with pytest.raises(ConfigError, match=message):
        load_calibration(_calibration(tmp_path, value))


def test_calibration_missing_or_broken_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read calibration file"):
        load_calibration(tmp_path / "none.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("T_base_camera: [1, 2")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_calibration(broken)


def test_path_deviation_bounds_the_whole_hook_not_only_its_origin(robot):
    from ptpnet_core.hook import load_hook

    hook = load_hook()
    np.testing.assert_allclose(robot.tool_points_E,
                               [np.zeros(3), hook.finger_tip(), hook.shaft_top()])
    q = np.array(robot.home)
    T = robot.fk_batch(q[None])
    np.testing.assert_allclose(robot.fk_tool_points(q[None])[0],
                               robot.tool_points_E @ T[0, :3, :3].T + T[0, :3, 3], atol=1e-12)
    # A pure turn about E's origin: the origin stays on the segment, the finger tip does not.
    turned = T[0].copy()
    turned[:3, :3] = turned[:3, :3] @ se3.rot_z(np.radians(10.0))
    dev = robot._line_deviation(q[None], turned, turned)
    arm = max(np.linalg.norm(hook.finger_tip()[:2]), np.linalg.norm(hook.shaft_top()[:2]))
    assert dev == pytest.approx(2 * arm * np.sin(np.radians(5.0)), rel=1e-6)
    assert robot._line_deviation(q[None], T[0], T[0]) < 1e-12
    # The compiled step check (the trajectory IK's) against plain numpy on pinocchio's FK.
    rng = np.random.default_rng(1)
    fractions = np.array([0.25, 0.5, 0.75])
    pts = robot.tool_points_E
    for _ in range(10):
        q_a = robot.home + rng.normal(0.0, 0.2, 6)
        q_b = q_a + rng.normal(0.0, 0.05, 6)
        T_a, T_b = robot.fk(q_a), robot.fk(q_b)
        a, b = pts @ T_a[:3, :3].T + T_a[:3, 3], pts @ T_b[:3, :3].T + T_b[:3, 3]
        expected = 0.0
        for f in fractions:
            T_f = robot.fk(q_a + f * (q_b - q_a))
            for p, a_j, b_j in zip(pts @ T_f[:3, :3].T + T_f[:3, 3], a, b, strict=True):
                s = np.clip((p - a_j) @ (b_j - a_j) / ((b_j - a_j) @ (b_j - a_j)), 0.0, 1.0)
                expected = max(expected, float(np.linalg.norm(p - a_j - s * (b_j - a_j))))
        assert expected > 1e-5
        assert abs(robot._step_deviation(q_a, q_b, fractions, T_a, T_b) - expected) < 1e-12
        assert abs(robot._line_deviation(q_a + fractions[:, None] * (q_b - q_a), T_a, T_b)
                   - expected) < 1e-12
