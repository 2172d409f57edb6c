"""Ruckig timing of joint paths: limits, rest at both ends, the control-rate grid, the hook path
against the planned Cartesian path, pass-through velocities and the failure messages."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from ptpnet_core.benchmarks.motion import pick_waypoints
from ptpnet_core.kinematics import RobotModel
from ptpnet_core.se3 import make_transform, rot_z
from ptpnet_core.timing import (
    OVERSHOOT_RAD,
    TimingError,
    _feasible_scale,
    _reachable_speed,
    _SegmentPlanner,
    _speed_change_distance,
    pass_through_velocities,
    stop_motion,
    time_joint_path,
)

RATE = 125.0


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.from_config()


@pytest.fixture(scope="module")
def path(robot):
    return robot.solve_trajectory_ik(pick_waypoints(), robot.home)


@pytest.fixture(scope="module")
def timed(robot, path):
    return time_joint_path(path, robot.limits, RATE)


def _reference_deviation(robot, path, positions) -> float:
    """Slow reference: largest distance of E's origin (full FK) from the planned polyline,
    nearest segment over the whole path."""
    W = path.waypoints_base[:, :3, 3]
    worst = 0.0
    for T in robot.fk_batch(positions):
        p = T[:3, 3]
        best = math.inf
        for a, b in itertools.pairwise(W):
            d = b - a
            s = 0.0 if d @ d == 0 else min(max((p - a) @ d / (d @ d), 0.0), 1.0)
            best = min(best, float(np.linalg.norm(p - (a + s * d))))
        worst = max(worst, best)
    return worst


def _check_trajectory(robot, path, timed) -> None:
    limits = robot.limits
    dt = 1.0 / timed.control_rate_hz
    # The control-rate grid: from 0, strictly increasing by exactly 1/rate, to the end.
    assert timed.times[0] == 0.0
    np.testing.assert_allclose(np.diff(timed.times), dt, rtol=0, atol=1e-12)
    assert timed.times[-1] >= timed.duration_s > timed.times[-1] - dt - 1e-12
    # Within the limits (jerk from finite differences of the sampled acceleration).
    assert (np.abs(timed.velocities) <= limits.velocity * (1 + 1e-6) + 1e-9).all()
    assert (np.abs(timed.accelerations) <= limits.acceleration * (1 + 1e-6) + 1e-9).all()
    assert (np.abs(np.diff(timed.accelerations, axis=0)) / dt <= limits.jerk * 1.001).all()
    assert (timed.positions >= limits.lower - 1e-9).all()
    assert (timed.positions <= limits.upper + 1e-9).all()
    # Starts at the start state and ends at the path's end, both at rest.
    np.testing.assert_allclose(timed.positions[0], path.q_start, atol=1e-9)
    np.testing.assert_allclose(timed.positions[-1], path.positions[-1], atol=1e-9)
    for state in (timed.velocities, timed.accelerations):
        np.testing.assert_allclose(state[[0, -1]], 0.0, atol=1e-9)
    # The hook stays near the planned Cartesian path from the path's start on.
    on_path = timed.times >= timed.path_start_s
    reference = _reference_deviation(robot, path, timed.positions[on_path])
    assert reference <= timed.max_deviation_m + 1e-12
    assert timed.max_deviation_m <= path.max_dev_m


def test_nine_waypoint_pick_times_within_limits_and_the_path_bound(robot, path, timed):
    _check_trajectory(robot, path, timed)
    assert timed.max_deviation_m <= 0.005
    assert timed.joint_names == robot.joint_names
    assert timed.positions.shape == timed.velocities.shape == (len(timed.times), 6)
    assert 0.0 < timed.path_start_s < timed.duration_s


def test_the_hook_passes_through_every_waypoint(robot, path, timed):
    # The exact trajectory, finely sampled, meets each waypoint's position.
    t = np.arange(timed.path_start_s, timed.duration_s, 1e-3)
    positions = np.array([timed.sample(float(x))[0] for x in t])
    hook = robot.fk_batch(positions)[:, :3, 3]
    for W in path.waypoints_base:
        assert np.linalg.norm(hook - W[:3, 3], axis=1).min() < 0.001


def test_sample_matches_the_setpoints_and_holds_the_ends(timed):
    for k in range(0, len(timed.times), 7):
        q, v, a = timed.sample(float(timed.times[k]))
        np.testing.assert_allclose(q, timed.positions[k], atol=1e-12)
        np.testing.assert_allclose(v, timed.velocities[k], atol=1e-12)
        np.testing.assert_allclose(a, timed.accelerations[k], atol=1e-12)
    q_before, v_before, _ = timed.sample(-1.0)
    np.testing.assert_allclose(q_before, timed.positions[0])
    q_after, v_after, a_after = timed.sample(timed.duration_s + 5.0)
    np.testing.assert_allclose(q_after, timed.positions[-1], atol=1e-12)
    np.testing.assert_allclose(np.concatenate([v_before, v_after, a_after]), 0.0, atol=1e-12)
    with pytest.raises(TimingError, match="sample time must be finite"):
        timed.sample(float("nan"))


def test_compiled_sampling_is_ruckigs_at_time_with_brake_phases(robot):
    """The setpoints come from the segments' extracted jerk profiles (compiled), not from
    ruckig's ``at_time``; on segments whose start is beyond the velocity limit (ruckig brakes
    first) and ones with moving ends they must still be its states."""
    from ptpnet_core.timing import _phases, _states

    rng = np.random.default_rng(5)
    limits = robot.limits
    plan = _SegmentPlanner(limits)
    segments, braked = [], 0
    for _ in range(12):
        p0 = rng.uniform(-1.0, 1.0, 6)
        p1 = p0 + rng.uniform(-0.3, 0.3, 6)
        v0 = rng.uniform(-1.6, 1.6, 6) * limits.velocity   # often above the limit
        v1 = rng.uniform(-0.3, 0.3, 6) * limits.velocity
        segment = plan(p0, v0, p1, v1)
        braked += any(profile.brake.duration > 0 for profile in segment.profiles[0])
        segments.append(segment)
    assert braked >= 3
    phases = [_phases(segment, limits.dof) for segment in segments]
    assert all(rows is not None for rows in phases)
    seg_of = np.repeat(np.arange(len(segments)), 50)
    local = np.concatenate([np.linspace(0.0, s.duration, 50) for s in segments])
    P, V, A = _states(segments, phases, seg_of, local)
    # A segment without extracted phases is sampled by ruckig itself: the same states.
    P2, V2, A2 = _states(segments, [None, *phases[1:]], seg_of, local)
    for k, (s, t) in enumerate(zip(seg_of.tolist(), local.tolist(), strict=True)):
        p, v, a = segments[s].at_time(t)
        for ours in ((P[k], V[k], A[k]), (P2[k], V2[k], A2[k])):
            np.testing.assert_allclose(ours[0], p, atol=1e-12)
            np.testing.assert_allclose(ours[1], v, atol=1e-12)
            np.testing.assert_allclose(ours[2], a, atol=1e-12)


def test_pass_through_points_keep_moving(robot, path, timed):
    # Chained segments pass through the dense points without stopping at each: faster than
    # timing every segment rest-to-rest.
    plan = _SegmentPlanner(robot.limits)
    rest = np.zeros(6)
    points = np.vstack([path.q_start, path.positions])
    rest_to_rest = sum(plan(points[k], rest, points[k + 1], rest).duration
                       for k in range(len(points) - 1))
    assert timed.duration_s < 0.9 * rest_to_rest
    V = pass_through_velocities(path.positions, robot.limits)
    assert sum(1 for v in V[1:-1] if np.abs(v).max() > 0) > (len(V) - 2) // 2


def test_without_transfer_the_path_starts_at_its_first_point(robot, path):
    timed = time_joint_path(path, robot.limits, RATE, from_q_start=False)
    assert timed.path_start_s == 0.0
    np.testing.assert_allclose(timed.positions[0], path.positions[0], atol=1e-12)
    assert timed.max_deviation_m <= 0.005


@pytest.mark.parametrize("rate", [100.0, 125.0, 500.0])
def test_other_control_rates(robot, path, rate):
    timed = time_joint_path(path, robot.limits, rate)
    np.testing.assert_allclose(np.diff(timed.times), 1.0 / rate, rtol=0, atol=1e-12)
    assert timed.max_deviation_m <= 0.005


def test_picks_across_the_workspace_stay_within_limits_and_bound(robot):
    rng = np.random.default_rng(7)
    for _ in range(8):
        x, y, yaw = rng.uniform(0.4, 0.6), rng.uniform(-0.2, 0.2), rng.uniform(-2.0, 2.0)
        W = make_transform(rot_z(yaw), [x, y, 0.0]) @ pick_waypoints((0.0, 0.0, 0.0))
        path = robot.solve_trajectory_ik(W, robot.home)
        _check_trajectory(robot, path, time_joint_path(path, robot.limits, RATE))


def test_the_deviation_figure_is_that_of_the_whole_hook_from_the_plan(robot):
    """The streamer's figure against an independent one: every tool point's executed path
    against its planned path re-sampled at 0.2 mm by ``se3.interpolate_poses``. The figure
    never under-reports (its polyline lies within REFERENCE_SAG_M of the plan) and is not
    loose either."""
    from ptpnet_core import se3
    from ptpnet_core.timing import REFERENCE_SAG_M

    rng = np.random.default_rng(12)
    points = robot.tool_points_E
    assert len(points) == 3  # E's origin, the finger tip, the shaft top
    for _ in range(4):
        x, y, yaw = rng.uniform(0.4, 0.6), rng.uniform(-0.2, 0.2), rng.uniform(-2.0, 2.0)
        W = make_transform(rot_z(yaw), [x, y, 0.0]) @ pick_waypoints((0.0, 0.0, 0.0))
        timed = time_joint_path(robot.solve_trajectory_ik(W, robot.home), robot.limits, RATE)
        executed = robot.fk_tool_points(timed.positions[timed.times >= timed.path_start_s])
        s = np.linspace(0.0, 1.0, 1001)
        plan = np.concatenate([se3.interpolate_poses(a, b, s) for a, b in itertools.pairwise(W)])
        planned = np.einsum("mij,pj->mpi", plan[:, :3, :3], points) + plan[:, None, :3, 3]
        truth = 0.0
        for k in range(len(points)):
            a, d = planned[:-1, k], np.diff(planned[:, k], axis=0)
            rel = executed[:, k, None] - a[None]
            u = np.clip((rel * d).sum(axis=2) / np.maximum((d * d).sum(axis=1), 1e-30), 0, 1)
            truth = max(truth, float(np.linalg.norm(rel - u[..., None] * d, axis=2)
                                     .min(axis=1).max()))
        assert timed.max_deviation_m >= truth - REFERENCE_SAG_M - 1e-6
        assert timed.max_deviation_m <= truth + 0.5e-3
        assert timed.max_deviation_m <= 0.005 - REFERENCE_SAG_M
        assert truth <= 0.005


def test_a_repaired_path_keeps_the_bound_by_the_true_deviation_too(robot):
    """The figure may fall REFERENCE_SAG_M short of the true deviation (above), so the repairs
    hold it that much inside the bound. With a 2 mm bound this placement's repair used to end
    4 um inside the bound (1.996 mm), within the figure's own error of it (the cell measured
    5.002 mm against 5 mm so)."""
    from ptpnet_core.timing import REFERENCE_SAG_M

    W = make_transform(rot_z(1.474594281211393), [0.48612560408283556, 0.034719428575256284,
                                                  0.0]) @ pick_waypoints((0.0, 0.0, 0.0))
    path = robot.solve_trajectory_ik(W, robot.home, max_dev_m=0.002)
    timed = time_joint_path(path, robot.limits, RATE)
    assert timed.repair_rounds >= 1
    assert timed.max_deviation_m <= 0.002 - REFERENCE_SAG_M


def test_the_last_repair_round_is_checked_and_a_failure_names_a_figure_beyond_the_bound(
        robot, monkeypatch):
    import re

    from ptpnet_core import timing

    W = make_transform(rot_z(2.697), [0.595, -0.249, 0.0]) @ pick_waypoints((0.0, 0.0, 0.0))
    path = robot.solve_trajectory_ik(W, robot.home)
    needed = time_joint_path(path, robot.limits, RATE).repair_rounds
    assert needed >= 2
    # Exactly enough rounds: the last repair is checked and the trajectory is returned.
    monkeypatch.setattr(timing, "MAX_REPAIR_ROUNDS", needed)
    assert time_joint_path(path, robot.limits, RATE).repair_rounds == needed
    # One short: the error names the straying segment's figure, which is beyond the bound.
    monkeypatch.setattr(timing, "MAX_REPAIR_ROUNDS", needed - 1)
    with pytest.raises(TimingError, match=f"after {needed - 1} rounds of slowing down") as info:
        time_joint_path(path, robot.limits, RATE)
    figure = float(re.search(r"by ([0-9.]+) mm", str(info.value)).group(1))
    assert figure > path.max_dev_m * 1000


def test_pass_through_velocities_properties(robot):
    limits = robot.limits
    rng = np.random.default_rng(8)
    # A straight joint-space line: velocities along it, nonzero inside, zero at the ends.
    direction = rng.normal(size=6)
    line = robot.home + np.linspace(0.0, 0.6, 8)[:, None] * direction / np.linalg.norm(direction)
    V = pass_through_velocities(line, limits)
    np.testing.assert_allclose(V[[0, -1]], 0.0)
    for v in V[1:-1]:
        assert np.linalg.norm(v) > 0
        cos = v @ direction / (np.linalg.norm(v) * np.linalg.norm(direction))
        assert cos == pytest.approx(1.0, abs=1e-9)
    # A reversal is a sharp corner: the arm stops there.
    corner = np.array([robot.home, robot.home + 0.3, robot.home])
    np.testing.assert_allclose(pass_through_velocities(corner, limits)[1], 0.0)
    # Random paths: within the velocity limit, and every segment's speed changes fit.
    for _ in range(20):
        points = robot.home + np.cumsum(rng.normal(0, 0.08, (10, 6)), axis=0)
        V = pass_through_velocities(points, limits)
        assert (np.abs(V) <= limits.velocity * (1 + 1e-12)).all()
        D = np.diff(points, axis=0)
        for k in range(len(D)):
            assert _feasible_scale(V[k], V[k + 1], D[k], 0.8 * limits.acceleration,
                                   0.8 * limits.jerk) > 0.999


def _smooth_path(robot, rng, n: int) -> np.ndarray:
    """n joint points along a gently turning direction (corners well under 60 degrees)."""
    direction = rng.normal(size=6)
    steps = []
    for _ in range(n - 1):
        direction = direction / np.linalg.norm(direction) + rng.normal(0, 0.3, 6)
        steps.append(0.06 * direction / np.linalg.norm(direction))
    return robot.home + np.vstack([np.zeros(6), np.cumsum(steps, axis=0)])


def test_beside_a_point_stopped_by_max_speed_the_velocity_follows_the_segment_from_it(robot):
    """A segment from rest to a velocity along its own direction phase-synchronises: ruckig
    moves it on the straight joint-space line. With the central-difference tangent there it
    falls back to time synchronisation and bends."""
    limits = robot.limits
    rng = np.random.default_rng(5)
    plan = _SegmentPlanner(limits)
    bend_own, bend_tangent = [], []
    for _ in range(10):
        points = _smooth_path(robot, rng, 7)
        free = pass_through_velocities(points, limits)
        assert free[1:-1].any(axis=1).all()
        V = pass_through_velocities(points, limits, max_speed=np.array(
            [np.inf, np.inf, np.inf, 0.0, np.inf, np.inf, np.inf]))
        np.testing.assert_array_equal(V[3], 0.0)
        assert V[2].any() and V[4].any()
        for i, d in ((2, points[3] - points[2]), (4, points[4] - points[3])):
            cos = V[i] @ d / (np.linalg.norm(V[i]) * np.linalg.norm(d))
            assert cos == pytest.approx(1.0, abs=1e-9)
        # Elsewhere (here beside the ends) the tangent stays.
        for i in (1, 5):
            np.testing.assert_allclose(V[i] / np.linalg.norm(V[i]),
                                       free[i] / np.linalg.norm(free[i]), atol=1e-12)
        # The segment from the stopped point on, against the same speed along the tangent.
        unit = (points[4] - points[3]) / np.linalg.norm(points[4] - points[3])
        tangent = free[4] / np.linalg.norm(free[4])
        for v1, out in ((V[4], bend_own), (np.linalg.norm(V[4]) * tangent, bend_tangent)):
            trajectory = plan(points[3], np.zeros(6), points[4], v1)
            Q = np.array([trajectory.at_time(t)[0]
                          for t in np.linspace(0.0, trajectory.duration, 50)]) - points[3]
            out.append(np.linalg.norm(Q - (Q @ unit)[:, None] * unit, axis=1).max())
    assert max(bend_own) < 1e-9
    assert min(bend_tangent) > 1e-5


def test_max_speed_caps_the_points_and_the_neighbours_follow(robot):
    limits = robot.limits
    rng = np.random.default_rng(6)
    slowed = 0
    for _ in range(20):
        points = _smooth_path(robot, rng, 10)
        free = pass_through_velocities(points, limits)
        share = rng.choice([0.0, 0.5, 1.0, np.inf], 10)
        cap = np.where(np.isinf(share), np.inf,
                       np.linalg.norm(free, axis=1) * np.where(np.isinf(share), 0.0, share))
        V = pass_through_velocities(points, limits, max_speed=cap)
        speed = np.linalg.norm(V, axis=1)
        assert (speed <= cap * (1 + 1e-12)).all()
        np.testing.assert_array_equal(V[cap == 0.0], 0.0)
        # Neighbours of a slowed point slow down too, so every segment's change still fits.
        slowed += int((speed < np.linalg.norm(free, axis=1) * (1 - 1e-9))[share > 0.5].sum())
        D = np.diff(points, axis=0)
        for k in range(len(D)):
            assert _feasible_scale(V[k], V[k + 1], D[k], 0.8 * limits.acceleration,
                                   0.8 * limits.jerk) > 0.999
    assert slowed > 10


def test_reachable_speed_is_the_largest_that_fits_its_length():
    """The closed form against the distance function: the speed fits its length and a
    relative 1e-6 more change does not (unless it is the cap), across both jerk-limited regimes
    and tiny changes beside a large start speed, where rounding of v0 + dv matters."""
    rng = np.random.default_rng(13)
    below_cap = 0
    for _ in range(3000):
        v0 = rng.uniform(0.0, 2.0) * rng.integers(0, 2)
        cap = v0 + rng.uniform(0.0, 3.0)
        length = 10.0 ** rng.uniform(-6, 0)
        accel, jerk = rng.uniform(0.5, 10.0), rng.uniform(5.0, 100.0)
        v1 = _reachable_speed(v0, cap, length, accel, jerk)
        assert v0 <= v1 <= cap
        assert _speed_change_distance(v0, v1, accel, jerk) <= length
        if v1 < cap:
            below_cap += 1
            # Where the change is tiny beside v0, v0 + dv carries few digits of dv and the
            # speed may give up a little to stay within the length.
            slack = 1e-6 if v1 - v0 > 1e-6 * v0 else 1e-2
            more = v0 + (v1 - v0) * (1.0 + slack)
            assert _speed_change_distance(v0, more, accel, jerk) > length
    assert below_cap > 1000


def test_feasible_scale_is_the_exact_bound_of_the_change_distances(robot):
    """The closed-form scale against the distance function itself: every joint's speed
    change fits at it, and just above it (when it is below 1) some joint's does not."""
    accel, jerk = 0.8 * robot.limits.acceleration, 0.8 * robot.limits.jerk
    rng = np.random.default_rng(11)

    def change(u0, u1):
        return np.array([_speed_change_distance(x, y, a, j)
                         for x, y, a, j in zip(u0, u1, accel, jerk, strict=True)])

    def fits(s, v0, v1, d):
        along0, along1 = v0 * d >= 0, v1 * d >= 0
        a0, a1 = np.where(along0, np.abs(v0), 0.0), np.where(along1, np.abs(v1), 0.0)
        b0, b1 = np.where(along0, 0.0, np.abs(v0)), np.where(along1, 0.0, np.abs(v1))
        zero = np.zeros_like(v0)
        return bool((change(s * a0, s * a1) <= np.abs(d) + 1e-12).all()
                    and (change(s * b0, zero) <= OVERSHOOT_RAD).all()
                    and (change(s * b1, zero) <= OVERSHOOT_RAD).all())

    below_one = 0
    for _ in range(300):
        # Speeds from slow to the limits, travels from a fraction of a milliradian to 0.3 rad,
        # some joints against their travel.
        v0 = rng.uniform(-0.2, 1.0, 6) * robot.limits.velocity * rng.uniform(0.01, 1.0)
        v1 = rng.uniform(-0.2, 1.0, 6) * robot.limits.velocity * rng.uniform(0.01, 1.0)
        d = rng.uniform(0.0, 1.0, 6) * 10.0 ** rng.uniform(-4, -0.5)
        s = _feasible_scale(v0, v1, d, accel, jerk)
        assert 0.0 <= s <= 1.0
        assert fits(s, v0, v1, d), (v0, v1, d, s)
        if s < 1.0:
            below_one += 1
            assert not fits(s * (1.0 + 1e-6), v0, v1, d), (v0, v1, d, s)
    assert below_one > 100  # the draw exercises the bound, not only the easy case


def test_a_straight_joint_line_is_timed_near_the_line(robot):
    # Ruckig's phase synchronisation keeps rest-to-rest segments exactly on the line; with
    # pass-through velocities it falls back to time synchronisation, which bends a little.
    rng = np.random.default_rng(9)
    direction = rng.normal(size=6)
    direction /= np.linalg.norm(direction)
    line = robot.home + np.linspace(0.0, 0.5, 6)[:, None] * direction
    poses = robot.fk_batch(line)
    path = robot.solve_trajectory_ik(poses[[0]], robot.home)
    straight = replace(path, positions=line, poses_base=poses, segment=np.zeros(6, dtype=int),
                       waypoints_base=poses[[0, -1]], max_dev_m=1.0)
    timed = time_joint_path(straight, robot.limits, RATE, from_q_start=False)
    offsets = timed.positions - robot.home
    along = offsets @ direction
    assert np.linalg.norm(offsets - along[:, None] * direction, axis=1).max() < 0.01
    assert (np.diff(along) >= -1e-9).all()
    assert along[-1] == pytest.approx(0.5)
    single = replace(straight, positions=line[[0, -1]], poses_base=poses[[0, -1]],
                     segment=np.zeros(2, dtype=int))
    rest = time_joint_path(single, robot.limits, RATE, from_q_start=False)
    offsets = rest.positions - robot.home
    along = offsets @ direction
    np.testing.assert_allclose(offsets, along[:, None] * direction, atol=1e-9)
    assert timed.duration_s < rest.duration_s * 1.5


def test_timing_errors_name_the_problem(robot, path):
    with pytest.raises(TimingError, match="control_rate_hz must be a number in"):
        time_joint_path(path, robot.limits, 0.0)
    with pytest.raises(TimingError, match="control_rate_hz"):
        time_joint_path(path, robot.limits, float("nan"))
    outside = replace(path, positions=path.positions + np.array([0, 5.0, 0, 0, 0, 0]))
    with pytest.raises(TimingError, match="leaves the position limits"):
        time_joint_path(outside, robot.limits, RATE)
    with pytest.raises(TimingError, match=r"must be \(M, 6\)"):
        time_joint_path(replace(path, positions=path.positions[:, :5]), robot.limits, RATE)
    # A joint path whose straight lines already stray from the planned path cannot be fixed by
    # timing: the error gives the figure.
    detour = path.positions.copy()
    detour[len(detour) // 2] += 0.3
    with pytest.raises(TimingError, match=r"leaves the planned Cartesian path by \d+\.\d+ mm"):
        time_joint_path(replace(path, positions=detour), robot.limits, RATE)


def test_approaches_that_turn_the_hook_are_timed_within_a_1_mm_bound(robot, monkeypatch):
    # The hook turning on the way in (up to ±34° about z and ±23° about x per waypoint): its
    # finger tip and shaft top swing along arcs that leave the chord of a dense step by r·θ²/8.
    # The IK counts that sag against its share of the bound; measured against the chord
    # alone, the joint lines looked tight and the timing, which measures against the plan,
    # refused such paths "even at rest" (11 of 40 such approaches at 1 mm).
    from ptpnet_core.se3 import rot_x

    rng = np.random.default_rng(0)
    base = pick_waypoints()
    approaches = []
    for _ in range(8):
        W = base.copy()
        for i in range(1, 7):
            W[i, :3, :3] = W[i, :3, :3] @ rot_z(rng.uniform(-0.6, 0.6)) @ rot_x(
                rng.uniform(-0.4, 0.4))
        approaches.append(W)

    def time_all():
        refused = 0
        for W in approaches:
            path = robot.solve_trajectory_ik(W, robot.home, max_dev_m=0.001)
            try:
                timed = time_joint_path(path, robot.limits, RATE)
            except TimingError:
                refused += 1
                continue
            assert timed.max_deviation_m <= 0.001
        return refused

    assert time_all() == 0
    # Without the sag the same approaches are refused: the check above can fail.
    monkeypatch.setattr(robot, "_chord_sag", lambda T_a, T_b: 0.0)
    assert time_all() > 0


# -- stopping a moving arm ------------------------------------------------------------------

@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.6, 0.9])
def test_a_stop_from_any_state_of_a_pick_comes_to_rest_within_the_limits(robot, timed,
                                                                         fraction):
    k = int(fraction * (len(timed.times) - 1))
    p0, v0, a0 = timed.positions[k], timed.velocities[k], timed.accelerations[k]
    assert np.abs(v0).max() > 0.05  # the arm is moving there
    stop = stop_motion(p0, v0, a0, robot.limits, RATE)
    assert len(stop.times) == math.ceil(stop.duration_s * RATE - 1e-9)
    assert np.allclose(stop.times, np.arange(1, len(stop.times) + 1) / RATE)
    assert np.array_equal(stop.velocities[-1], np.zeros(6))
    assert np.array_equal(stop.accelerations[-1], np.zeros(6))
    # Continuous with the state it starts from: the first step is what that velocity and
    # acceleration make of one period, within a jerk's worth.
    dt = 1.0 / RATE
    first = p0 + v0 * dt + a0 * dt**2 / 2
    assert np.abs(stop.positions[0] - first).max() <= robot.limits.jerk.max() * dt**3
    # Within the limits, from the setpoints themselves as a controller sees them.
    P = np.vstack([p0, stop.positions])
    V = np.diff(P, axis=0) / dt
    A = np.diff(np.vstack([v0, stop.velocities]), axis=0) / dt
    assert (np.abs(V) <= robot.limits.velocity * (1 + 1e-6) + 1e-9).all()
    assert (np.abs(stop.accelerations) <= robot.limits.acceleration * (1 + 1e-6)).all()
    assert (np.abs(A) <= robot.limits.acceleration * (1 + 1e-6) + 1e-6).all()
    # No joint turns back: each keeps the direction it had until it rests.
    assert ((np.diff(P, axis=0) * np.sign(v0)) >= -1e-9).all()
    assert np.allclose(stop.travel_rad, np.abs(stop.positions[-1] - p0))
    # The quickest stop: no joint stops sooner than |v| / a_max, and the slowest one stops no
    # later than a simple strategy would: turn the acceleration to full braking at the jerk
    # limit, brake, and ease off (all joints end together with the slowest).
    amax, jmax, speed = robot.limits.acceleration, robot.limits.jerk, np.abs(v0)
    assert stop.duration_s >= (speed / amax).max() - 1e-9
    simple = ((np.abs(a0) + amax) / jmax + (speed + a0**2 / (2 * jmax)) / amax + amax / jmax)
    assert stop.duration_s <= simple.max() + dt


def test_a_stop_at_rest_is_empty_and_a_bad_state_is_refused(robot):
    stop = stop_motion(robot.home, np.zeros(6), np.zeros(6), robot.limits)
    assert stop.duration_s == 0 and stop.positions.shape == (0, 6)
    with pytest.raises(TimingError, match="velocity must be 6 finite numbers"):
        stop_motion(robot.home, np.array([0.1, math.nan, 0, 0, 0, 0]), np.zeros(6),
                    robot.limits)
    with pytest.raises(TimingError, match="position must be 6 finite numbers"):
        stop_motion(robot.home[:5], np.zeros(6), np.zeros(6), robot.limits)
    with pytest.raises(TimingError, match="control rate must be positive"):
        stop_motion(robot.home, np.ones(6) * 0.1, np.zeros(6), robot.limits, 0.0)
