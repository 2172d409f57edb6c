"""The RRT expert on generated shoes of every family and on a real scan: the 9-waypoint contract
(start, searched goal, lift), proper rotations, a collision-free executed trajectory that the
judge says picks the shoe; failures with reasons; plus the config, goal pose, waypoint spreading
and rotation sampling on their own."""

import dataclasses
import itertools
import math
import time

import numpy as np
import pytest
from scipy import stats

from ptpnet_core import expert, judge, rrt, se3
from ptpnet_core.catalog import GENERATED_FAMILIES, resolve_shoe, scan_names
from ptpnet_core.errors import ConfigError, GeometryError, ShoeFormatError
from ptpnet_core.shoe import ShoeGoal

SHOES = [f"{family}_000" for family in GENERATED_FAMILIES] + scan_names()[:1]


@pytest.fixture(scope="module")
def config():
    return expert.load_expert_config()


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("sdf_cache")


@pytest.fixture(scope="module")
def shoes_and_checkers(config, cache_dir):
    built = {}

    def get(name):
        if name not in built:
            shoe = resolve_shoe(name)
            built[name] = (shoe, expert.make_checker(shoe, config, cache_dir=cache_dir))
        return built[name]

    return get


def test_a_real_scan_is_among_the_test_shoes():
    assert len(SHOES) == len(GENERATED_FAMILIES) + 1, "no real scan found under shared/shoes"


@pytest.mark.parametrize("name", SHOES)
def test_expert_plans_a_free_hooking_trajectory_that_picks_its_shoe(name, config,
                                                                     shoes_and_checkers):
    shoe, checker = shoes_and_checkers(name)
    plan = expert.plan_expert(shoe, config, seed=0, checker=checker)
    assert plan.status == "success", plan.reason
    W = plan.waypoints_S
    assert W.shape == (9, 4, 4)
    assert se3.is_rotation(W[:, :3, :3], tol=1e-9).all()
    np.testing.assert_allclose(W[0], expert.start_pose(shoe, config), atol=1e-12)
    # The goal is one of the shoe's searched goals (the best one unless the judge turned it
    # down), within the search box around the annotation; the lift rises straight from it.
    search = checker.goal_search(shoe, config)
    if not search.candidates:  # a tight opening: planned at the narrow margin
        assert "at the narrow margin" in plan.goal
        search = checker.goal_search(shoe, dataclasses.replace(
            config, clearance_margin_m=config.narrow_clearance_margin_m))
    tried = search.candidates[:plan.goals_tried]
    assert any(np.array_equal(plan.goal_S, c.T_S_E) for c in tried)
    np.testing.assert_allclose(W[7], plan.goal_S, atol=1e-12)
    np.testing.assert_allclose(W[8, :3, :3], plan.goal_S[:3, :3], atol=1e-12)
    np.testing.assert_allclose(W[8, :3, 3], plan.goal_S[:3, 3] + [0, 0, 0.20], atol=1e-12)
    offset = W[7, :3, 3] - shoe.goal.position
    along = float(offset @ shoe.goal.finger_direction)
    assert min(config.goal_along_finger_m) - 1e-9 <= along <= max(config.goal_along_finger_m)
    assert abs(offset[2] - along * shoe.goal.finger_direction[2]) <= 0.015 + 1e-9
    # The judge, run here on the waypoints, picks the shoe, as the plan says it did.
    assert plan.verdict is not None and plan.verdict.success, plan.verdict
    path = judge.densify_waypoints(W, checker.hook, checker.judge_config.max_step_m)
    again = judge.judge_pick(shoe, np.eye(4), path, checker.hook, checker.judge_config,
                             sdf=checker.judge_sdf)
    assert again.outcome == judge.Outcome.PICKED, again.message
    # The executed trajectory, re-interpolated here with se3 (not the planner's samples), finely
    # (no hook point moves more than 1 mm between samples): free before the lift...
    approach = checker.collision.path_poses(W[:8], step_m=0.001)
    assert checker.clearance(approach).min() >= -config.penetration_tolerance_m
    # ... and the lift stays off the table (it may touch the shoe: that is the pick).
    lift = se3.interpolate_poses(W[7], W[8], np.linspace(0, 1, 50))
    centres, radius = checker.hook.collision_spheres()
    lowest = (np.einsum("kij,sj->ksi", lift[:, :3, :3], centres) + lift[:, None, :3, 3])[..., 2]
    assert lowest.min() - radius >= config.table_z_m
    # The dense path the planner reports is that trajectory, start to lift.
    np.testing.assert_allclose(plan.dense_path_S[0], W[0], atol=1e-12)
    np.testing.assert_allclose(plan.dense_path_S[-1], W[8], atol=1e-12)
    out = plan.to_json()
    assert out["status"] == "success" and len(out["waypoints"]) == 9
    assert all(len(w) == 12 for w in out["waypoints"])
    assert out["verdict"]["outcome"] == "picked"
    np.testing.assert_allclose(se3.waypoints_to_matrices(np.array(out["waypoints"])), W,
                               atol=1e-9)
    assert plan.collision_checks > 0 and plan.plan_time_s > 0


def test_same_seed_same_plan(config, shoes_and_checkers):
    shoe, checker = shoes_and_checkers("sneaker_000")
    a = expert.plan_expert(shoe, config, 7, checker)
    b = expert.plan_expert(shoe, config, 7, checker)
    assert a.success
    np.testing.assert_array_equal(a.waypoints_S, b.waypoints_S)
    np.testing.assert_array_equal(a.rrt_path_S, b.rrt_path_S)
    # The second plan used the search the first one left on the checker.
    assert b.goal_search_s < 0.01


def test_goal_inside_the_material_is_reported_not_planned(config, shoes_and_checkers):
    shoe, checker = shoes_and_checkers("pump_000")
    in_sole = dataclasses.replace(
        shoe, goal=ShoeGoal(np.r_[0.0, 0.0, shoe.params["insole_z_m"] / 2], [1.0, 0, 0]))
    unsearched = dataclasses.replace(config, goal_search=False)
    plan = expert.plan_expert(in_sole, unsearched, 0, checker)
    assert plan.status == "goal_in_collision" and "goal" in plan.reason
    assert plan.waypoints_S.shape == (0, 4, 4) and plan.iterations == 0


def test_a_goal_with_no_picking_pose_near_it_says_why(config, shoes_and_checkers):
    shoe, checker = shoes_and_checkers("pump_000")
    _, hi = shoe.mesh.bounds()
    beside = dataclasses.replace(shoe, goal=ShoeGoal([0.0, hi[1] + 0.06, 0.05], [1.0, 0, 0]))
    plan = expert.plan_expert(beside, config, 0, checker)
    assert plan.status == "no_goal" and plan.iterations == 0 and plan.verdict is None
    n = len(config.goal_along_finger_m) * len(config.goal_height_m) * len(
        config.goal_pitch_down_deg) * len(config.goal_yaw_deg)
    assert f"no goal pose among the {n} around the annotation picks the shoe" in plan.reason
    assert "is outside the cavity" in plan.reason


def test_goal_pose_follows_the_finger_and_keeps_z_up():
    rng = np.random.default_rng(0)
    shoe = resolve_shoe("oxford_000")
    for _ in range(30):
        finger = rng.normal(size=3)
        finger[2] *= 0.5
        tilted = dataclasses.replace(shoe, goal=ShoeGoal(rng.normal(size=3) * 0.1, finger))
        T = expert.goal_pose(tilted)
        x, z = T[:3, 0], T[:3, 2]
        assert se3.is_rotation(T[:3, :3], tol=1e-12)
        np.testing.assert_allclose(x, finger / np.linalg.norm(finger), atol=1e-12)
        assert z[2] > 0 and abs(np.dot(z, [0, 0, 1])) >= abs(np.dot(T[:3, 1], [0, 0, 1]))
        np.testing.assert_allclose(T[:3, 3], tilted.goal.position)
    vertical = dataclasses.replace(shoe, goal=ShoeGoal([0, 0, 0.05], [0, 0, -1.0]))
    with pytest.raises(ShoeFormatError, match=r"finger_direction .* is vertical"):
        expert.goal_pose(vertical)


@pytest.mark.parametrize("seed", range(10))
def test_spread_waypoints_keeps_vertices_and_traces_the_path(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 9))
    path = se3.make_transform(se3.quaternion_to_matrix(rng.normal(size=(k, 4))),
                              rng.normal(scale=0.1, size=(k, 3)))
    W = expert.spread_waypoints(path, 8, 0.2)
    assert W.shape == (8, 4, 4)
    # Every vertex is one of the waypoints, in order, exactly.
    where = [int(np.flatnonzero(np.abs(W - v).max(axis=(1, 2)) == 0)[0]) for v in path]
    assert where == sorted(where) and where[0] == 0 and where[-1] == 7
    # Interpolating between the waypoints traces the same motion: same length, and the poses at
    # equal arc lengths agree.
    length = rrt.path_length(path, 0.2)
    assert math.isclose(rrt.path_length(W, 0.2), length, rel_tol=1e-9)
    s = np.linspace(0, length, 101)
    np.testing.assert_allclose(rrt.pose_at_length(W, 0.2, s)[0],
                               rrt.pose_at_length(path, 0.2, s)[0], atol=1e-7)
    # As even as the vertices allow: splitting an edge never leaves a piece longer than an
    # unsplit edge would need to be split for (greedy is optimal for the longest piece).
    pieces = rrt.segment_lengths(W, 0.2)
    seg = rrt.segment_lengths(path, 0.2)
    best = min(max(seg / (m + 1)) for m in _allocations(len(seg), 8 - k))
    assert pieces.max() <= best * (1 + 1e-9)
    with pytest.raises(GeometryError, match="cannot be kept in 8 waypoints"):
        expert.spread_waypoints(np.repeat(path[:1], 9, axis=0), 8, 0.2)


def _allocations(n_edges, extra):
    """Every way to give ``extra`` points to ``n_edges`` edges (as arrays of counts)."""
    for bars in itertools.combinations(range(extra + n_edges - 1), n_edges - 1):
        edges = np.diff(np.r_[-1, bars, extra + n_edges - 1]) - 1
        yield edges


def test_near_goal_rotations_are_uniform_in_the_ball():
    rng = np.random.default_rng(3)
    R0 = se3.quaternion_to_matrix(rng.normal(size=4))
    limit = math.radians(40)
    sample = expert.near_rotation_sampler(R0, limit)
    R = np.stack([sample(rng) for _ in range(3000)])
    assert se3.is_rotation(R, tol=1e-9).all()
    angle = se3.rotation_angle(np.swapaxes(R0, 0, 1)[None] @ R)
    assert angle.max() <= limit + 1e-9
    # Haar measure restricted to the ball: P(angle <= a) = (a − sin a)/(limit − sin limit).
    cdf = lambda a: (a - np.sin(a)) / (limit - np.sin(limit))  # noqa: E731
    assert stats.kstest(angle, cdf).pvalue > 1e-3


def test_config_is_validated_with_named_fields(tmp_path, config):
    with pytest.raises(ConfigError, match=r"unknown planner config field.*stepsize"):
        expert.ExpertConfig.from_dict({"stepsize": 0.1})
    with pytest.raises(ConfigError, match=r"planner\.step_m must be a positive number"):
        dataclasses.replace(config, step_m=0.0)
    with pytest.raises(ConfigError, match=r"planner\.rotation_sampling must be one of"):
        dataclasses.replace(config, rotation_sampling="gaussian")
    with pytest.raises(ConfigError, match=r"planner\.n_waypoints must be an integer >= 3"):
        dataclasses.replace(config, n_waypoints=2)
    with pytest.raises(ConfigError, match=r"planner\.goal_bias must lie in"):
        dataclasses.replace(config, goal_bias=1.5)
    with pytest.raises(ConfigError, match=r"planner\.goal_pitch_down_deg must be a non-empty "
                                          r"list of numbers in \[0, 60\], got \[-5\]"):
        dataclasses.replace(config, goal_pitch_down_deg=[-5])
    with pytest.raises(ConfigError, match=r"planner\.goal_yaw_deg must be a non-empty list"):
        dataclasses.replace(config, goal_yaw_deg=[])
    with pytest.raises(ConfigError, match=r"planner\.goal_search must be true or false"):
        dataclasses.replace(config, goal_search="yes")
    with pytest.raises(ConfigError, match=r"planner\.approach_clearance_m must be a number >= 0"):
        dataclasses.replace(config, approach_clearance_m=-0.01)
    with pytest.raises(ConfigError, match=r"planner\.approach_zone_radius_m must be a positive"):
        dataclasses.replace(config, approach_zone_radius_m=0.0)
    path = tmp_path / "planner.yaml"
    path.write_text("step_m: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        expert.load_expert_config(path)
    path.write_text("step_m: 0.03\ntime_limit_s: 1.5\n")
    loaded = expert.load_expert_config(path)
    assert loaded.step_m == 0.03 and loaded.time_limit_s == 1.5 and loaded.n_waypoints == 9
    # Grids read from YAML lists become tuples, and go back out as lists.
    assert expert.ExpertConfig.from_dict(loaded.to_dict()) == loaded
    assert isinstance(loaded.to_dict()["goal_yaw_deg"], list)
    # The shipped file holds exactly the dataclass's fields.
    assert expert.load_expert_config().to_dict().keys() == config.to_dict().keys()
    # The guarantee: margin − L·δ/2 = −tolerance for the resolution the config derives.
    delta = config.edge_resolution_m(1.9)
    assert math.isclose(config.clearance_margin_m - 1.9 * delta / 2,
                        -config.penetration_tolerance_m)


def test_sdf_is_cached_and_reused(config, tmp_path):
    shoe = resolve_shoe("loafer_001")
    first = expert.shoe_sdf(shoe, config.sdf_voxel_m, tmp_path)
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1
    again = expert.shoe_sdf(shoe, config.sdf_voxel_m, tmp_path)
    np.testing.assert_array_equal(first.values, again.values)
    assert again.key == first.key
    files[0].write_bytes(b"truncated")  # a broken cache entry is rebuilt, not fatal
    rebuilt = expert.shoe_sdf(shoe, config.sdf_voxel_m, tmp_path)
    np.testing.assert_array_equal(rebuilt.values, first.values)


def test_approach_clearance_keeps_the_approach_off_the_shoe_until_near_the_goal(
        config, shoes_and_checkers):
    shoe, checker = shoes_and_checkers("pump_000")
    base = expert.plan_expert(shoe, config, 0, checker)
    far = dataclasses.replace(config, approach_clearance_m=0.010, approach_zone_radius_m=0.05)
    plan = expert.plan_expert(shoe, far, 0, checker)
    assert base.success and plan.success, plan.reason
    assert "without the approach clearance" not in plan.reason
    approach = checker.collision.path_poses(plan.waypoints_S[:8], step_m=0.001)
    clearance = checker.clearance(approach)
    outside = np.linalg.norm(approach[:, :3, 3] - plan.goal_S[:3, 3], axis=1) > 0.05
    assert outside.any()
    # Checked poses keep 10 mm; between them the guarantee is the margin's (module docstring),
    # and this 1 mm re-sampling finds none below 10 mm less half a resolution's slack.
    slack = checker.lipschitz * far.edge_resolution_m(checker.lipschitz) / 2
    assert clearance[outside].min() >= 0.010 - slack
    base_approach = checker.collision.path_poses(base.waypoints_S[:8], step_m=0.001)
    base_outside = np.linalg.norm(base_approach[:, :3, 3] - base.goal_S[:3, 3], axis=1) > 0.05
    assert clearance[outside].min() > checker.clearance(base_approach)[base_outside].min()
    # Still a pick, and still free at the margin near the goal.
    assert plan.verdict.success
    assert clearance.min() >= -config.penetration_tolerance_m


def test_a_shoe_no_plan_reaches_with_the_approach_clearance_is_planned_without_it(
        config, shoes_and_checkers):
    shoe, checker = shoes_and_checkers("pump_000")
    # 30 cm of clearance: even the start pose is too close to the table.
    impossible = dataclasses.replace(config, approach_clearance_m=0.30, time_limit_s=2.0)
    plan = expert.plan_expert(shoe, impossible, 0, checker)
    assert plan.success
    assert "planned without the approach clearance of 300 mm, which no plan kept" in plan.reason
    plain = expert.plan_expert(shoe, dataclasses.replace(impossible, approach_clearance_m=0.0), 0,
                               checker)
    np.testing.assert_array_equal(plan.waypoints_S, plain.waypoints_S)


def test_the_clearance_ladder_plans_with_the_largest_clearance_a_plan_keeps(
        config, shoes_and_checkers):
    shoe, checker = shoes_and_checkers("pump_000")
    ladder = dataclasses.replace(config, approach_clearance_m=0.30,
                                 approach_clearance_fallbacks_m=(0.20, 0.010), time_limit_s=2.0)
    plan = expert.plan_expert(shoe, ladder, 0, checker)
    assert plan.success, plan.reason
    assert "planned without the approach clearance of 300 mm" in plan.reason
    assert "planned without the approach clearance of 200 mm" in plan.reason
    assert "planned without the approach clearance of 10 mm" not in plan.reason
    # The 10 mm rung's plan, which differs from the plan at the margin alone.
    ten = expert.plan_expert(shoe, dataclasses.replace(config, approach_clearance_m=0.010), 0,
                             checker)
    np.testing.assert_array_equal(plan.waypoints_S, ten.waypoints_S)
    plain = expert.plan_expert(shoe, config, 0, checker)
    assert not np.array_equal(plan.waypoints_S, plain.waypoints_S)


@pytest.mark.parametrize("fallbacks", [(0.005, 0.010), (0.015,), (-0.001,), (math.nan,)])
def test_a_clearance_ladder_must_decrease_below_the_clearance(fallbacks):
    with pytest.raises(ConfigError, match="approach_clearance_fallbacks_m"):
        expert.ExpertConfig(approach_clearance_m=0.015, approach_clearance_fallbacks_m=fallbacks)



def test_compiling_the_planners_kernels_is_not_charged_to_its_time_budget(
        config, shoes_and_checkers, monkeypatch):
    # A cold numba cache compiles the RRT's kernels on the first plan: that took longer than
    # the 2 s budget, and a valid shoe failed with time_limit after 0 iterations. The warm-up
    # stands in for such a compilation here by outlasting the whole budget.
    shoe, checker = shoes_and_checkers("sneaker_000")
    compiled = []
    warm_up = expert._warm_up

    def slow_warm_up(*args):
        warm_up(*args)
        compiled.append(True)
        clock = time.perf_counter() + config.time_limit_s + 0.2
        while time.perf_counter() < clock:
            pass

    monkeypatch.setattr(expert, "_warm_up", slow_warm_up)
    plan = expert.plan_expert(shoe, config, 7, checker)
    assert compiled, "plan_expert did not warm its kernels up"
    assert plan.success, plan.reason
    assert plan.plan_time_s < config.time_limit_s
