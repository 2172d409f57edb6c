"""The success judge: hand-built attempts on a generated shoe, path segmentation, densification,
ray casting, invariance to where the shoe stands, bad input and config errors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.expert import load_expert_config, make_checker, plan_expert, searched_goals
from ptpnet_core.hook import load_hook
from ptpnet_core.judge import (
    JudgeConfig,
    Outcome,
    cast_rays,
    densify_waypoints,
    judge_pick,
    load_judge_config,
    mass_centre,
    segment_lift,
)
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.sdf import SignedDistanceGrid
from ptpnet_core.shoegen import make_shoe


@pytest.fixture(scope="module")
def hook():
    return load_hook()


@pytest.fixture(scope="module")
def config():
    return load_judge_config()


@pytest.fixture(scope="module")
def oxford(hook, tmp_path_factory):
    """The generated oxford, its grid, and its expert plan (9 waypoints T_S_E)."""
    shoe = make_shoe("oxford", 0)
    expert_config = load_expert_config()
    checker = make_checker(shoe, expert_config, hook, cache_dir=tmp_path_factory.mktemp("sdf"))
    plan = plan_expert(shoe, expert_config, 0, checker=checker)
    assert plan.success, plan.reason
    return shoe, SignedDistanceGrid.from_mesh(shoe.mesh, voxel_m=0.002), plan.waypoints_S


def pose(p, R=None) -> np.ndarray:
    return se3.make_transform(np.eye(3) if R is None else R, np.asarray(p, dtype=np.float64))


def withdrawn(shoe, plan, hook, tip_past_edge_m: float) -> np.ndarray:
    """The expert's approach to the goal, then back along the finger until its tip (the rod's
    end) is ``tip_past_edge_m`` past the front edge of the opening, then a 0.20 m lift."""
    rod_end = hook.finger_tip()[0] + hook.rod_radius_m
    back = se3.make_transform(np.eye(3), [0.0, 0.0, 0.0])
    back[0, 3] = shoe.params["opening_x_max_m"] + tip_past_edge_m - rod_end - plan[-2][0, 3]
    T = back @ plan[-2]
    lift = T.copy()
    lift[2, 3] += 0.2
    return np.concatenate([plan[:-1], T[None], lift[None]])


def judge(shoe, sdf, waypoints_S, hook, config, T_W_S=None):
    T_W_S = np.eye(4) if T_W_S is None else T_W_S
    path_W = densify_waypoints(T_W_S @ waypoints_S, hook, config.max_step_m)
    return judge_pick(shoe, T_W_S, path_W, hook, config, sdf=sdf)


# -- hand-built attempts ---------------------------------------------------------------------


def test_the_expert_plan_picks_its_shoe(oxford, hook, config):
    shoe, sdf, plan = oxford
    v = judge(shoe, sdf, plan, hook, config)
    assert v.outcome is Outcome.PICKED and v.success, v.message
    assert v.message.startswith("picked: caught")
    assert v.max_penetration_m <= config.shoe_tolerance_m
    # The finger touches the underside of the upper, ahead of the opening, after some lift.
    assert v.contact_point_m[0] > shoe.params["opening_x_max_m"] - 0.003
    assert 0 < v.engage_height_m < 0.2
    assert v.shoe_clearance_m > config.table_clearance_m


def test_picked_verdict_does_not_depend_on_where_the_shoe_stands(oxford, hook, config):
    shoe, sdf, plan = oxford
    rng = np.random.default_rng(7)
    reference = judge(shoe, sdf, plan, hook, config)
    for _ in range(4):
        T_W_S = pose([*rng.uniform(-0.5, 0.5, 2), 0.0], se3.rot_z(rng.uniform(-np.pi, np.pi)))
        v = judge(shoe, sdf, plan, hook, config, T_W_S)
        assert v.outcome is reference.outcome
        assert v.engage_height_m == pytest.approx(reference.engage_height_m, abs=2e-3)
        assert v.hang_angle_rad == pytest.approx(reference.hang_angle_rad, abs=math.radians(2))


def test_a_finger_only_just_under_the_throat_slips_off(oxford, hook, config):
    # The finger reaches 6 mm past the front edge of the opening: it catches the throat but
    # holds it by its tip alone, and the shoe comes off as it swings.
    shoe, sdf, plan = oxford
    v = judge(shoe, sdf, withdrawn(shoe, plan, hook, 0.006), hook, config)
    assert v.outcome is Outcome.SLIPS_OFF, v.message
    assert "mm of the finger has shoe material" in v.message
    assert v.engage_height_m is not None


def test_the_same_plan_shifted_sideways_misses(oxford, hook, config):
    shoe, sdf, plan = oxford
    shifted = plan.copy()
    shifted[:, 1, 3] += 0.05
    v = judge(shoe, sdf, shifted, hook, config)
    # 5 cm puts the hook at the shoe's side wall (half-width 5 cm): it comes down beside the
    # shoe without touching it and ends outside the cavity.
    assert v.outcome is Outcome.NEAR_MISS, v.message
    assert v.message.startswith("near miss: at the end of the approach the hook is not inside")
    assert "no shoe material along" in v.message and "+y" in v.message


def test_a_hook_in_a_high_heels_heel_cup_is_inside_its_cavity_at_every_height(hook, config,
                                                                             tmp_path_factory):
    # The footbed falls away from the heel seat to the forefoot, so a level ray toward the toe
    # leaves the shoe over the toe box or grazes the footbed, by turns as the height changes.
    # The cavity test asks for material behind, on both sides and below: the verdict must not
    # flip with the height while the hook stays in the heel cup.
    shoe = make_shoe("high_heel", 0)
    expert_config = load_expert_config()
    checker = make_checker(shoe, expert_config, hook, cache_dir=tmp_path_factory.mktemp("sdf"))
    goal = searched_goals(shoe, expert_config, checker)[1].candidates[0].T_S_E
    toward_toe, outcomes = [], []
    for dz in np.arange(-6.0, 6.5, 1.0) / 1000:
        T = goal.copy()
        T[2, 3] += dz
        lift = T.copy()
        lift[2, 3] += 0.2
        v = judge_pick(shoe, np.eye(4), np.stack([T, lift]), hook, config, sdf=checker.judge_sdf)
        outcomes.append(v.outcome)
        toward_toe.append(cast_rays(shoe.mesh, T[None, :3, 3], np.array([[1.0, 0.0, 0.0]]))[0])
    assert Outcome.NEAR_MISS not in outcomes, outcomes
    assert outcomes.count(Outcome.PICKED) >= len(outcomes) // 2, outcomes
    # The premise: at some of these heights the ray toward the toe meets nothing.
    assert np.isinf(toward_toe).any() and np.isfinite(toward_toe).any(), toward_toe


def test_a_plan_shifted_into_the_side_wall_penetrates(oxford, hook, config):
    shoe, sdf, plan = oxford
    shifted = plan.copy()
    shifted[:, 1, 3] += 0.03
    v = judge(shoe, sdf, shifted, hook, config)
    assert v.outcome is Outcome.PENETRATES_SHOE, v.message
    assert v.max_penetration_m > config.shoe_tolerance_m
    assert f"{v.max_penetration_m * 1000:.1f} mm" in v.message
    assert "tolerance 2.0 mm" in v.message


def test_a_path_through_the_table_hits_it(oxford, hook, config):
    shoe, sdf, _plan = oxford
    waypoints = np.stack([pose([0, 0.15, 0.2]), pose([0, 0.15, 0.005]), pose([0, 0.15, 0.205])])
    v = judge(shoe, sdf, waypoints, hook, config)
    assert v.outcome is Outcome.HITS_TABLE, v.message
    # The finger's underside is 10.6 mm below E's origin.
    assert v.max_table_penetration_m == pytest.approx(0.0106 - 0.005, abs=5e-4)
    assert "below the table top" in v.message and "tolerance 1.0 mm" in v.message


def test_a_path_without_a_lift_does_not_pick(oxford, hook, config):
    shoe, sdf, plan = oxford
    v = judge(shoe, sdf, plan[:-1], hook, config)
    assert v.outcome is Outcome.NO_ENGAGEMENT and v.end_of_approach_index is None
    assert "no final lift" in v.message


def test_a_lift_that_settles_in_micrometre_steps_is_still_a_lift(oxford, hook, config):
    # A timed (executed) path decelerates into its last pose in steps of tens of micrometres,
    # and the joint-space motion curls sideways by a fraction of that. Step by step those steps
    # are "tilted" more than 30°; at the judge's resolution the lift is straight up. Measured
    # in the cell, this alone failed every pick as an approach penetration.
    shoe, sdf, plan = oxford
    path = densify_waypoints(plan, hook, config.max_step_m)
    end = path[-1]
    tail = np.repeat(end[None], 6, axis=0)
    for k, (dz, dx) in enumerate([(86e-6, 58e-6), (63e-6, 50e-6), (43e-6, 34e-6),
                                  (22e-6, 14e-6), (5e-6, 4e-6), (0.0, 0.0)]):
        tail[k:, 2, 3] += dz
        tail[k:, 0, 3] += dx
    v = judge_pick(shoe, np.eye(4), np.concatenate([path, tail]), hook, config, sdf=sdf)
    assert v.outcome is Outcome.PICKED, v.message
    # A lift that really leans is still refused: 45° from vertical over its last 5 cm.
    leaning = path.copy()
    top = len(leaning) - 26
    leaning[top:, 0, 3] += np.linspace(0.0, 0.05, 26)
    bad = judge_pick(shoe, np.eye(4), leaning, hook, config, sdf=sdf)
    assert bad.outcome is not Outcome.PICKED


# -- bad input -------------------------------------------------------------------------------


def test_nan_pose_is_bad_input(oxford, hook, config):
    shoe, sdf, plan = oxford
    path = densify_waypoints(plan, hook, config.max_step_m)
    path[5, 0, 3] = np.nan
    v = judge_pick(shoe, np.eye(4), path, hook, config, sdf=sdf)
    assert v.outcome is Outcome.BAD_INPUT and not v.success
    assert v.message == "bad input: path_W holds NaN or inf (pose 5)"


@pytest.mark.parametrize(("path", "T_W_S", "expected"), [
    (np.eye(4)[None], np.eye(4), "path_W needs at least 2 poses, got 1"),
    (np.zeros((3, 3, 3)), np.eye(4), "path_W must have shape (N, 4, 4), got (3, 3, 3)"),
    (np.stack([np.eye(4), np.diag([2.0, 1, 1, 1])]), np.eye(4),
     "path_W is not a rigid transform (pose 1: det R = 2"),
    (np.stack([np.eye(4)] * 2), np.full((4, 4), np.inf), "T_W_shoe holds NaN or inf"),
    (np.stack([np.eye(4)] * 2), np.eye(3), "T_W_shoe must have shape (N, 4, 4), got (1, 3, 3)"),
])
def test_malformed_input_is_bad_input(oxford, hook, config, path, T_W_S, expected):
    shoe, sdf, _plan = oxford
    v = judge_pick(shoe, T_W_S, path, hook, config, sdf=sdf)
    assert v.outcome is Outcome.BAD_INPUT
    assert v.message.startswith(f"bad input: {expected}")


def test_densify_rejects_bad_waypoints(hook):
    with pytest.raises(GeometryError, match="waypoints holds NaN"):
        densify_waypoints(np.full((2, 4, 4), np.nan), hook, 0.002)
    with pytest.raises(GeometryError, match="max_step_m must be > 0, got 0"):
        densify_waypoints(np.stack([np.eye(4)] * 2), hook, 0.0)


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"judge.shoe_tolerance_m must be >= 0, got -0.001"):
        JudgeConfig(shoe_tolerance_m=-0.001)
    with pytest.raises(ConfigError, match=r"judge.engage_normal_z must lie in \(-1, 0\)"):
        JudgeConfig(engage_normal_z=0.3)
    with pytest.raises(ConfigError, match=r"unknown judge config keys \['max_stp_m'\]"):
        JudgeConfig.from_dict({"max_stp_m": 0.002})
    with pytest.raises(ConfigError, match=r"judge\.capture_height_m must be a finite number"):
        JudgeConfig(capture_height_m=float("nan"))


# -- pieces ----------------------------------------------------------------------------------


def test_segment_lift_finds_where_the_final_rise_begins():
    config = JudgeConfig()
    rng = np.random.default_rng(0)
    for _ in range(50):
        n_approach = int(rng.integers(2, 40))
        z_approach = 0.25 + np.cumsum(rng.normal(0, 0.01, n_approach))
        # The approach ends going down (or level), so the lift starts at its last pose.
        z_approach[-1] = z_approach[-2] - rng.uniform(0, 0.01)
        rise = np.cumsum(rng.uniform(0, 0.02, int(rng.integers(6, 30))))
        rise *= rng.uniform(0.11, 0.3) / rise[-1]
        z = np.concatenate([z_approach, z_approach[-1] + rise])
        horizontal = np.concatenate([rng.uniform(0, 0.01, n_approach),
                                     np.diff(np.r_[0.0, rise]) * rng.uniform(0, 0.5, len(rise))])
        assert segment_lift(z, horizontal, config) == n_approach - 1


def test_segment_lift_rejects_short_or_slanted_rises():
    config = JudgeConfig()
    z = np.array([0.1, 0.05, 0.05 + 0.09])  # 9 cm: less than half the nominal 20 cm
    assert segment_lift(z, np.zeros(3), config) is None
    z = np.array([0.1, 0.05, 0.25])
    assert segment_lift(z, np.array([0, 0, 0.0]), config) == 1
    assert segment_lift(z, np.array([0, 0, 0.2]), config) is None  # 45° from vertical


def test_densify_bounds_the_step_of_every_hook_point(hook):
    rng = np.random.default_rng(3)
    points = np.concatenate([hook.surface_mesh().vertices, hook.collision_spheres()[0]])
    for max_step in (0.002, 0.01):
        for _ in range(5):
            waypoints = se3.sample_uniform_poses(rng, 4, [-0.2] * 3, [0.2] * 3)
            dense = densify_waypoints(waypoints, hook, max_step)
            moved = [np.linalg.norm(se3.transform_points(b, points)
                                    - se3.transform_points(a, points), axis=1).max()
                     for a, b in itertools.pairwise(dense)]
            assert max(moved) <= max_step + 1e-12
            # Every waypoint is on the dense path, the ends exactly.
            np.testing.assert_array_equal(dense[0], waypoints[0])
            np.testing.assert_allclose(dense[-1], waypoints[-1], atol=1e-12)
            for w in waypoints:
                assert np.abs(dense - w).max(axis=(1, 2)).min() < 1e-9
            # Not wastefully dense: within 2x of the longest step any hook point makes.
            assert max(moved) > max_step / 2


def box_mesh(lo, hi) -> TriangleMesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                   lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    f = [[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7],
         [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]]
    return TriangleMesh(v, np.array(f))


def test_cast_rays_matches_the_distance_to_box_faces():
    box = box_mesh([-0.1, -0.05, 0.0], [0.2, 0.05, 0.08])
    assert box.volume() > 0
    rng = np.random.default_rng(1)
    origins = rng.uniform([-0.09, -0.04, 0.01], [0.19, 0.04, 0.07], (200, 3))
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    directions = axes[rng.integers(0, 6, 200)]
    hi, lo = np.array([0.2, 0.05, 0.08]), np.array([-0.1, -0.05, 0.0])
    expected = np.where(directions > 0, (hi - origins) * directions,
                        (origins - lo) * -directions).sum(axis=1)
    np.testing.assert_allclose(cast_rays(box, origins, directions), expected, atol=1e-12)
    outside = cast_rays(box, [[0.0, 0.0, 0.2]], [[0.0, 0.0, 1.0]])
    assert outside[0] == np.inf


def test_mass_centre_is_the_volume_centroid(oxford):
    box = box_mesh([-0.1, -0.05, 0.0], [0.2, 0.05, 0.08])
    np.testing.assert_allclose(mass_centre(box), [0.05, 0.0, 0.04], atol=1e-12)
    shoe, _, _ = oxford
    T = pose([0.3, -0.2, 0.1], se3.rot_z(0.7))
    np.testing.assert_allclose(mass_centre(shoe.mesh.transformed(T)),
                               se3.transform_points(T, mass_centre(shoe.mesh)[None])[0],
                               atol=1e-9)
    # A solid's centroid lies inside its bounding box, well above the sole's bottom.
    lo, hi = shoe.mesh.bounds()
    c = mass_centre(shoe.mesh)
    assert (c > lo).all() and (c < hi).all()
