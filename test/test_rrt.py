"""RRT-Connect, shortcut smoothing and edge discretisation on toy problems: a small rigid body
in SE(3) and a wall with (or without) a hole."""

import itertools

import numpy as np
import pytest

from ptpnet_core import rrt, se3
from ptpnet_core.errors import ConfigError, GeometryError

WALL_HALF_THICKNESS = 0.02
HOLE_RADIUS = 0.05
MARGIN = 0.004
RESOLUTION = 2 * MARGIN  # δ = 2m: a free edge is guaranteed clearance ≥ 0
# The body: a small rod with a crossbar, points in its own frame (metres).
BODY = np.array([[0.0, 0, 0], [0.03, 0, 0], [0.015, 0, 0], [0.0, 0.01, 0], [0.0, -0.01, 0],
                 [0.0, 0, 0.012]])
BODY_RADIUS = float(np.linalg.norm(BODY, axis=1).max())
START = se3.make_transform(np.eye(3), [-0.3, 0.05, 0.1])
GOAL = se3.make_transform(se3.rot_z(np.pi / 2) @ se3.rot_x(1.0), [0.3, -0.1, -0.05])
BOX = (np.array([-0.4, -0.3, -0.3]), np.array([0.4, 0.3, 0.3]))


def wall_distance(points, hole=True):
    """1-Lipschitz signed bound on the distance to a slab |x| ≤ w (minus a cylinder of radius h
    about the x axis when ``hole``): max of the two signed distances."""
    slab = np.abs(points[..., 0]) - WALL_HALF_THICKNESS
    if not hole:
        return slab
    rho = np.linalg.norm(points[..., 1:], axis=-1)
    return np.maximum(slab, HOLE_RADIUS - rho)


def body_points(T):
    """(M, P, 3) body points in the world for (M, 4, 4) poses."""
    return np.einsum("mij,pj->mpi", T[:, :3, :3], BODY) + T[:, None, :3, 3]


def clearance(T, hole=True):
    return wall_distance(body_points(np.asarray(T).reshape(-1, 4, 4)), hole).min(axis=1)


def make_problem(hole=True, rotations=None):
    checker = rrt.DiscretisedEdgeChecker(lambda T: clearance(T, hole), BODY_RADIUS, RESOLUTION,
                                         MARGIN)
    primitives = rrt.RrtPrimitives(
        sample=rrt.box_pose_sampler(*BOX, rotations),
        distance=rrt.kuffner_distance(0.1),
        steer=rrt.make_steer(0.05, BODY_RADIUS),
        edge_free=checker.edge_free,
        pose_free=checker.pose_free,
        checks=checker.count,
    )
    return checker, primitives


def dense_min_clearance(path, hole=True, per_edge=400):
    """The slow obvious reference: clearance at many evenly spaced poses along every edge."""
    s = np.linspace(0.0, 1.0, per_edge)
    poses = np.concatenate([se3.interpolate_poses(a, b, s) for a, b in itertools.pairwise(path)])
    return clearance(poses, hole).min()


def random_rotation(rng):
    return se3.quaternion_to_matrix(rng.normal(size=4))


@pytest.mark.parametrize("seed", range(8))
def test_finds_a_free_path_through_the_hole(seed):
    checker, primitives = make_problem()
    result = rrt.rrt_connect(START, GOAL, primitives, rrt.RrtParams(5000, 30.0, 0.1),
                             np.random.default_rng(seed))
    assert result.status is rrt.PlanStatus.SUCCESS, result.message
    assert result.success
    path = result.path
    np.testing.assert_array_equal(path[0], START)
    np.testing.assert_array_equal(path[-1], GOAL)
    assert se3.is_rotation(path[:, :3, :3], tol=1e-9).all()
    # Free by the reference, to the guaranteed clearance m − δ/2 = 0.
    assert dense_min_clearance(path) >= checker.guaranteed_clearance_m() - 1e-9
    # The path really goes through the hole: the body's origin crosses x = 0 inside the hole.
    dense = np.concatenate([se3.interpolate_poses(a, b, np.linspace(0, 1, 200))
                            for a, b in itertools.pairwise(path)])
    crossing = dense[np.abs(dense[:, 0, 3]) < WALL_HALF_THICKNESS]
    assert len(crossing) and (np.linalg.norm(crossing[:, 1:3, 3], axis=1) < HOLE_RADIUS).all()
    assert result.iterations >= 1
    assert result.collision_checks == checker.checks


def test_straight_edge_is_taken_when_free():
    _, primitives = make_problem()
    a = se3.make_transform(np.eye(3), [-0.3, 0.0, 0.0])
    b = se3.make_transform(se3.rot_z(0.5), [-0.2, 0.1, 0.0])
    result = rrt.rrt_connect(a, b, primitives, rrt.RrtParams(), np.random.default_rng(0))
    assert result.success and result.iterations == 0 and len(result.path) == 2


def test_same_seed_same_path_and_different_seed_different_path():
    paths = []
    for seed in (3, 3, 4):
        _, primitives = make_problem()
        result = rrt.rrt_connect(START, GOAL, primitives, rrt.RrtParams(5000, 30.0),
                                 np.random.default_rng(seed))
        assert result.success
        paths.append(result.path)
    np.testing.assert_array_equal(paths[0], paths[1])
    assert paths[0].shape != paths[2].shape or not np.array_equal(paths[0], paths[2])


def test_colliding_start_is_rejected_up_front():
    checker, primitives = make_problem()
    inside_wall = se3.make_transform(np.eye(3), [0.0, 0.2, 0.0])
    result = rrt.rrt_connect(inside_wall, GOAL, primitives, rrt.RrtParams(),
                             np.random.default_rng(0))
    assert result.status is rrt.PlanStatus.START_IN_COLLISION
    assert "start" in result.message and "collision" in result.message
    assert result.iterations == 0 and len(result.path) == 0
    assert result.collision_checks == 1 == checker.checks


def test_colliding_goal_is_rejected_up_front():
    checker, primitives = make_problem()
    # Free origin, but the crossbar reaches into the wall: the whole body counts.
    touching = se3.make_transform(np.eye(3), [WALL_HALF_THICKNESS + 0.005, 0.2, 0.0])
    touching = touching @ se3.make_transform(se3.rot_z(np.pi), [0, 0, 0])
    assert clearance(touching)[0] < 0
    result = rrt.rrt_connect(START, touching, primitives, rrt.RrtParams(),
                             np.random.default_rng(0))
    assert result.status is rrt.PlanStatus.GOAL_IN_COLLISION
    assert "goal" in result.message
    assert result.iterations == 0 and result.collision_checks == 2 == checker.checks


def test_iteration_budget_is_respected_on_an_impossible_problem():
    _, primitives = make_problem(hole=False)
    drawn = []

    def counting_sample(rng):
        drawn.append(1)
        return primitives.sample(rng)

    counted = rrt.RrtPrimitives(counting_sample, primitives.distance, primitives.steer,
                                primitives.edge_free, primitives.pose_free, primitives.checks)
    result = rrt.rrt_connect(START, GOAL, counted, rrt.RrtParams(60, 1e6, 0.1),
                             np.random.default_rng(1))
    assert result.status is rrt.PlanStatus.ITERATION_LIMIT
    assert result.iterations == 60 and "60 iterations" in result.message
    # Every iteration drew one sample or took the goal-biased root (about 10 %).
    assert 40 <= len(drawn) <= 60
    assert len(result.path) == 0


def test_time_budget_is_respected_on_an_impossible_problem():
    _, primitives = make_problem(hole=False)
    ticks = itertools.count()

    def clock():  # every reading advances a fake clock by 10 ms
        return next(ticks) * 0.01

    result = rrt.rrt_connect(START, GOAL, primitives, rrt.RrtParams(10**9, 0.5),
                             np.random.default_rng(2), clock=clock)
    assert result.status is rrt.PlanStatus.TIME_LIMIT
    assert "0.5 s" in result.message
    # The clock is read at least once an iteration, so at most 50 iterations fit in 0.5 s.
    assert 1 <= result.iterations <= 50
    assert result.time_s >= 0.5


def test_bad_poses_and_params_are_reported():
    _, primitives = make_problem()
    bad = START.copy()
    bad[:3, :3] *= 2
    with pytest.raises(GeometryError, match="start pose has a rotation block"):
        rrt.rrt_connect(bad, GOAL, primitives, rrt.RrtParams(), np.random.default_rng(0))
    with pytest.raises(GeometryError, match="goal pose must be a finite 4x4"):
        rrt.rrt_connect(START, np.full((4, 4), np.nan), primitives, rrt.RrtParams(),
                        np.random.default_rng(0))
    with pytest.raises(ConfigError, match="goal_bias must lie in"):
        rrt.RrtParams(goal_bias=1.0)
    with pytest.raises(ConfigError, match="max_iterations must be an integer >= 1"):
        rrt.RrtParams(max_iterations=0)
    with pytest.raises(ConfigError, match="time_limit_s must be a positive"):
        rrt.RrtParams(time_limit_s=0.0)
    with pytest.raises(ConfigError, match="resolution_m must be > 0"):
        rrt.DiscretisedEdgeChecker(clearance, 0.1, 0.0, 0.01)


@pytest.mark.parametrize("seed", range(25))
def test_edge_discretisation_bounds_every_body_points_motion(seed):
    rng = np.random.default_rng(seed)
    radius = rng.uniform(0.05, 0.3)
    delta = rng.uniform(0.002, 0.02)
    # Large turns, near-π turns and tiny turns (where slerp becomes normalised lerp).
    angle = [rng.uniform(0, np.pi), np.pi - rng.uniform(0, 1e-3), rng.uniform(0, 0.06)][seed % 3]
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R_a = random_rotation(rng)
    R_b = R_a @ se3.quaternion_to_matrix(np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis])
    T_a = se3.make_transform(R_a, rng.normal(scale=0.2, size=3))
    T_b = se3.make_transform(R_b, T_a[:3, 3] + rng.normal(scale=0.1, size=3))
    checks = rrt.discretise_edge(T_a, T_b, radius, delta)
    n = len(checks) - 1
    np.testing.assert_allclose(checks[0], T_a, atol=1e-12)
    np.testing.assert_allclose(checks[-1], T_b, atol=1e-12)
    # Body points anywhere in the ball of that radius, the sphere surface included.
    p = rng.normal(size=(300, 3))
    p *= (radius * rng.uniform(0.5, 1.0, size=300) ** (1 / 3) / np.linalg.norm(p, axis=1))[:, None]
    p[:50] *= radius / np.linalg.norm(p[:50], axis=1)[:, None]
    # Fine intermediate configurations: each body point stays within δ/2 of its position at the
    # nearer neighbouring check, so consecutive checks are at most δ apart.
    sub = 16  # fine samples per check interval
    fine = se3.interpolate_poses(T_a, T_b, np.linspace(0, 1, sub * n + 1))
    x = np.einsum("kij,pj->kpi", fine[:, :3, :3], p) + fine[:, None, :3, 3]
    at_checks = x[::sub]
    assert np.linalg.norm(np.diff(at_checks, axis=0), axis=2).max() <= delta * (1 + 1e-9)
    step_of = np.minimum(np.arange(len(fine)) // sub, n - 1)
    to_left = np.linalg.norm(x - at_checks[step_of], axis=2)
    to_right = np.linalg.norm(x - at_checks[step_of + 1], axis=2)
    assert np.minimum(to_left, to_right).max() <= delta / 2 * (1 + 1e-9)
    # And not wastefully many steps: within one of the bound divided by δ.
    assert n <= rrt.motion_bound(T_a, T_b, radius) * 1.001 / delta + 1


@pytest.mark.parametrize("seed", range(10))
def test_a_free_edge_keeps_clearance_at_least_margin_minus_half_resolution(seed):
    rng = np.random.default_rng(seed)
    checker = rrt.DiscretisedEdgeChecker(clearance, BODY_RADIUS, 0.02, 0.005)
    free_edges = 0
    while free_edges < 20:
        T_a = se3.make_transform(random_rotation(rng), rng.uniform(*BOX))
        T_b = se3.make_transform(random_rotation(rng), rng.uniform(*BOX))
        if checker.edge_free(T_a, T_b):
            free_edges += 1
            dense = se3.interpolate_poses(T_a, T_b, np.linspace(0, 1, 3000))
            assert clearance(dense).min() >= checker.guaranteed_clearance_m() - 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_shortcut_never_lengthens_and_keeps_the_path_free(seed):
    checker, primitives = make_problem()
    result = rrt.rrt_connect(START, GOAL, primitives, rrt.RrtParams(5000, 30.0),
                             np.random.default_rng(100 + seed))
    assert result.success
    rng = np.random.default_rng(seed)
    path = result.path
    lengths = [rrt.path_length(path, BODY_RADIUS)]
    for _ in range(5):
        path = rrt.shortcut_path(path, checker.edge_free, rng, iterations=20,
                                 radius_m=BODY_RADIUS)
        lengths.append(rrt.path_length(path, BODY_RADIUS))
        np.testing.assert_array_equal(path[0], START)
        np.testing.assert_array_equal(path[-1], GOAL)
        assert dense_min_clearance(path) >= checker.guaranteed_clearance_m() - 1e-9
    assert (np.diff(lengths) <= 1e-12).all()
    pruned = rrt.prune_vertices(path, checker.edge_free)
    assert len(pruned) <= len(path)
    assert rrt.path_length(pruned, BODY_RADIUS) <= lengths[-1] + 1e-12
    assert dense_min_clearance(pruned) >= checker.guaranteed_clearance_m() - 1e-9


def test_shortcut_straightens_a_zigzag_in_free_space():
    rng = np.random.default_rng(0)
    ts = np.array([[-0.35, 0, 0], [-0.3, 0.2, 0.1], [-0.25, -0.2, 0.0], [-0.2, 0.2, -0.1],
                   [-0.15, 0.0, 0.0]])
    path = se3.make_transform(np.broadcast_to(np.eye(3), (5, 3, 3)), ts)
    checker = rrt.DiscretisedEdgeChecker(clearance, BODY_RADIUS, RESOLUTION, MARGIN)
    smoothed = rrt.shortcut_path(path, checker.edge_free, rng, 100, BODY_RADIUS)
    pruned = rrt.prune_vertices(smoothed, checker.edge_free)
    # All of it is left of the wall, so the straight edge is free and the length is the chord.
    assert len(pruned) == 2
    assert rrt.path_length(smoothed, BODY_RADIUS) < 0.5 * rrt.path_length(path, BODY_RADIUS)


def test_pose_at_length_walks_the_path_by_arc_length():
    rng = np.random.default_rng(5)
    path = se3.make_transform(np.stack([random_rotation(rng) for _ in range(4)]),
                              rng.normal(size=(4, 3)))
    seg = rrt.segment_lengths(path, 0.2)
    cum = np.r_[0, np.cumsum(seg)]
    poses, _ = rrt.pose_at_length(path, 0.2, cum)
    np.testing.assert_allclose(poses, path, atol=1e-9)
    # A point a fraction u along an edge splits its length exactly as u : 1 − u.
    u = 0.3
    mid, where = rrt.pose_at_length(path, 0.2, cum[1] + u * seg[1])
    assert where[0] == 1
    first = rrt.motion_bound(path[1], mid[0], 0.2)
    np.testing.assert_allclose(first, u * seg[1], rtol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_jitted_fast_paths_match_se3(seed):
    rng = np.random.default_rng(seed)
    R = se3.quaternion_to_matrix(rng.normal(size=(200, 4)))
    # Include the awkward ones: identity, half turns about each axis, near-half turns.
    R = np.concatenate([R, np.eye(3)[None], np.stack([se3.rot_x(np.pi), se3.rot_y(np.pi),
                                                      se3.rot_z(np.pi), se3.rot_x(np.pi - 1e-7)])])
    np.testing.assert_allclose(rrt.quaternions(R), se3.matrix_to_quaternion(R), atol=1e-12)
    T = se3.make_transform(R, rng.normal(size=(len(R), 3)))
    s = np.r_[0.0, rng.random(7), 1.0]
    for a, b in zip(T[:-1:7], T[1::7], strict=False):
        # Also a tiny turn, where slerp switches to normalised lerp.
        tiny = a @ se3.make_transform(se3.rot_z(rng.uniform(0, 0.05)), rng.normal(size=3))
        for other in (b, tiny):
            np.testing.assert_allclose(rrt.interpolate(a, other, s),
                                       se3.interpolate_poses(a, other, s), atol=1e-12)
    np.testing.assert_allclose(rrt.kuffner_distance(0.7)(T[0], T), se3.se3_distance(T[0], T, 0.7),
                               atol=1e-12)
    dR = np.swapaxes(T[:-1, :3, :3], 1, 2) @ T[1:, :3, :3]
    reference = (np.linalg.norm(T[1:, :3, 3] - T[:-1, :3, 3], axis=1)
                 + 0.3 * se3.rotation_angle(dR))
    np.testing.assert_allclose(rrt.motion_bound(T[:-1], T[1:], 0.3), reference, atol=1e-9)


def test_zoned_checker_asks_more_clearance_away_from_its_centre():
    # Clearance = height of the body origin above the plane z = 0.
    def height(T):
        return np.asarray(T).reshape(-1, 4, 4)[:, 2, 3].copy()

    checker = rrt.ZonedEdgeChecker(height, 0.01, 0.001, 0.004, 0.010, [0.0, 0.0, 0.0], 0.05)

    def at(x, z):
        return se3.make_transform(np.eye(3), [x, 0.0, z])

    # 6 mm above the plane: free near the centre (margin 4 mm), not 10 cm away (10 mm).
    assert checker.pose_free(at(0.02, 0.006))
    assert not checker.pose_free(at(0.10, 0.006))
    assert checker.pose_free(at(0.10, 0.011))
    np.testing.assert_array_equal(checker.margins(np.stack([at(0.02, 0.0), at(0.10, 0.0)])),
                                  [0.004, 0.010])
    # An edge at 6 mm is free inside the zone and stops being free where it leaves it.
    assert checker.edge_free(at(0.0, 0.006), at(0.04, 0.006))
    assert not checker.edge_free(at(0.0, 0.006), at(0.08, 0.006))
    assert not checker.path_free(np.stack([at(0.0, 0.006), at(0.04, 0.006), at(0.08, 0.006)]))
    # The zone follows its centre.
    checker.set_zone_centre([0.10, 0.0, 0.0])
    assert checker.pose_free(at(0.10, 0.006)) and not checker.pose_free(at(0.0, 0.006))
    with pytest.raises(ConfigError, match="far_margin_m"):
        rrt.ZonedEdgeChecker(height, 0.01, 0.001, 0.004, 0.002, [0, 0, 0], 0.05)
    with pytest.raises(ConfigError, match="zone_radius_m"):
        rrt.ZonedEdgeChecker(height, 0.01, 0.001, 0.004, 0.010, [0, 0, 0], 0.0)
    with pytest.raises(ConfigError, match="zone_centre"):
        checker.set_zone_centre([0.0, np.nan, 0.0])
