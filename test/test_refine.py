"""The depth-guided clearance refinement (ptpnet_core.refine) against a visible wall."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.hook import load_hook
from ptpnet_core.paths import config_dir
from ptpnet_core.refine import (
    RefineConfig,
    refine_against_points,
    refine_trajectory,
    rejection,
    visible_points,
)

W, H = 160, 120
K = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
WALL_Z = 0.5
# E's axes in the camera frame: the finger along camera x, the shaft up (camera -y), so that
# the lift (along E's z) rises toward the top of the image.
R_E = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@pytest.fixture(scope="module")
def hook():
    return load_hook()


def wall(depth_z: float = WALL_Z) -> tuple[np.ndarray, np.ndarray]:
    """A flat wall facing the camera at depth ``depth_z``, masked in the middle of the image."""
    depth = np.full((H, W), depth_z, dtype=np.float32)
    mask = np.zeros((H, W), dtype=bool)
    mask[20:100, 30:130] = True
    return depth, mask


def trajectory(approach_z: float, goal_z: float = 0.44) -> np.ndarray:
    """Seven approach waypoints sweeping across the wall at depth ``approach_z`` (E's origin),
    the goal in front of it and the lift 0.2 m up."""
    xs = np.linspace(-0.06, 0.06, 7)
    positions = [[x, 0.0, approach_z] for x in xs]
    positions.append([0.08, 0.0, goal_z])
    positions.append([0.08, -0.2, goal_z])
    return np.stack([se3.make_transform(R_E, p) for p in positions])


def sphere_gaps(T: np.ndarray, points: np.ndarray, hook, config: RefineConfig,
                step_m: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """Independently of the module: every collision sphere up to hook_height_m, along the
    executed interpolation sampled at 1 mm, its gap to the nearest point minus the radius;
    with the fraction of the approach each sample sits at on its edge and the edge index."""
    centres, radius = hook.collision_spheres()
    centres = centres[centres[:, 2] <= config.hook_height_m]
    tree = cKDTree(points)
    gaps, where = [], []
    for i in range(len(T) - 2):
        s = np.linspace(0.0, 1.0, 200)
        poses = se3.interpolate_poses(T[i], T[i + 1], s)
        X = np.einsum("mij,kj->mki", poses[:, :3, :3], centres) + poses[:, None, :3, 3]
        d, _ = tree.query(X.reshape(-1, 3))
        gaps.append(d.reshape(X.shape[:2]).min(axis=1) - radius)
        where.append(np.stack([np.full(len(s), i), s], axis=1))
    return np.concatenate(gaps), np.concatenate(where)


def test_an_approach_through_a_visible_wall_is_pushed_clear(hook):
    depth, mask = wall()
    config = RefineConfig()
    # The rod's centreline lies in E's x-z plane, here at one depth: every sphere sweeps 3 mm
    # in front of the wall, 1 mm into it and 4 mm short of the 3 mm clearance.
    T = trajectory(WALL_Z - 0.003)
    points = visible_points(depth, mask, K, config.max_points)
    gaps, _ = sphere_gaps(T, points, hook, config)
    assert gaps.min() < -0.0009  # it does go into the wall
    result = refine_trajectory(T, depth, mask, K, hook, config)
    assert result.applied and "moved" in result.reason
    assert result.intrusion_before_m == pytest.approx(
        hook.rod_radius_m + config.clearance_m - 0.003, abs=5e-4)
    assert result.intrusion_after_m <= 2e-4
    # No waypoint turns; shifts are capped, the goal's more tightly, and the lift keeps its
    # place above the goal.
    np.testing.assert_array_equal(result.trajectory[:, :3, :3], T[:, :3, :3])
    np.testing.assert_allclose(result.trajectory[:, :3, 3] - T[:, :3, 3], result.shifts_m)
    norms = np.linalg.norm(result.shifts_m, axis=1)
    assert norms.max() <= config.max_shift_m + 1e-12
    assert norms[-2] <= config.max_goal_shift_m + 1e-12
    np.testing.assert_array_equal(result.shifts_m[-1], result.shifts_m[-2])
    # Checked again at 1 mm along the executed interpolation with every sphere: the approach
    # keeps the clearance (less the thinning of spheres and samples), except next to the goal.
    gaps, where = sphere_gaps(result.trajectory, points, hook, config)
    last = (where[:, 0] == len(T) - 3) & (where[:, 1] > 0.9)
    assert gaps[~last].min() >= config.clearance_m - 0.0006
    # The wall faces the camera: the approach was moved toward the camera and up (-y).
    moved = result.shifts_m[:-2]
    assert (moved[:, 2] < 0).all() and (moved[:, 1] <= 1e-12).all()


def test_the_goal_moves_out_of_the_surface_by_at_most_its_cap_or_not_at_all(hook):
    depth, mask = wall()
    # The goal itself 3 mm in front of the wall: 4 mm short of the clearance.
    T = trajectory(WALL_Z - 0.003, goal_z=WALL_Z - 0.003)
    config = RefineConfig()
    moved = refine_trajectory(T, depth, mask, K, hook, config)
    goal_shift = moved.shifts_m[-2]
    assert 0.003 <= np.linalg.norm(goal_shift) <= config.max_goal_shift_m + 1e-12
    assert goal_shift[2] < 0  # toward the camera, off the wall
    np.testing.assert_array_equal(moved.shifts_m[-1], goal_shift)
    fixed = refine_trajectory(T, depth, mask, K, hook, RefineConfig(max_goal_shift_m=0.0))
    np.testing.assert_array_equal(fixed.trajectory[-2:], T[-2:])
    assert fixed.applied and not fixed.shifts_m[-2:].any()


def test_a_clear_approach_is_left_alone(hook):
    depth, mask = wall()
    T = trajectory(WALL_Z - 0.05)
    result = refine_trajectory(T, depth, mask, K, hook, RefineConfig())
    assert not result.applied and "clear" in result.reason
    np.testing.assert_array_equal(result.trajectory, T)
    assert result.intrusion_before_m == result.intrusion_after_m == 0.0
    assert not result.shifts_m.any()


def test_an_approach_left_inside_the_visible_surface_is_rejected(hook):
    depth, mask = wall()
    # E's origin on the wall: the rod's spheres sit half in it. With 1 mm of shift allowed the
    # refinement cannot get them out.
    T = trajectory(WALL_Z)
    stuck = RefineConfig(max_shift_m=0.001, max_goal_shift_m=0.0005)
    result = refine_trajectory(T, depth, mask, K, hook, stuck)
    inside = result.intrusion_after_m - stuck.clearance_m
    assert inside > 0.001
    why = rejection(result, stuck)
    assert f"passes {inside * 1e3:.1f} mm inside the shoe surface" in why
    assert "not executed" in why
    # Allowed that deep, or with the check off, it passes.
    assert rejection(result, replace(stuck, reject_penetration_m=inside + 1e-4)) == ""
    assert rejection(result, replace(stuck, reject=False)) == ""
    # Without the refinement nothing is measured, so nothing is rejected.
    off = replace(stuck, enabled=False)
    assert rejection(refine_trajectory(T, depth, mask, K, hook, off), off) == ""
    # With room to move, the refinement clears the same approach: nothing to reject.
    cleared = refine_trajectory(T, depth, mask, K, hook, RefineConfig())
    assert cleared.intrusion_after_m <= RefineConfig().clearance_m
    assert rejection(cleared, RefineConfig()) == ""


def test_disabled_or_nothing_visible_changes_nothing(hook):
    depth, mask = wall()
    T = trajectory(WALL_Z - 0.003)
    off = refine_trajectory(T, depth, mask, K, hook, RefineConfig(enabled=False))
    assert not off.applied and off.reason == "refinement disabled"
    np.testing.assert_array_equal(off.trajectory, T)
    for bad_depth, bad_mask in ((depth, np.zeros_like(mask)),
                                (np.full_like(depth, np.nan), mask),
                                (np.zeros_like(depth), mask)):
        result = refine_trajectory(T, bad_depth, bad_mask, K, hook, RefineConfig())
        assert not result.applied and "visible shoe points" in result.reason
        np.testing.assert_array_equal(result.trajectory, T)


def test_the_refinement_never_makes_its_own_measure_worse(hook):
    # Random approaches around the wall, some through it: what comes back is never more
    # short of the clearance than what went in, and anything applied is strictly better.
    depth, mask = wall()
    rng = np.random.default_rng(3)
    config = RefineConfig(iterations=5)
    applied = 0
    for _ in range(12):
        T = trajectory(WALL_Z + rng.uniform(-0.012, 0.002))
        T[:-2, :3, 3] += rng.normal(0.0, 0.01, (len(T) - 2, 3))
        turns = Rotation.from_rotvec(rng.normal(0.0, 0.2, (len(T) - 2, 3))).as_matrix()
        T[:-2, :3, :3] = turns @ R_E
        result = refine_trajectory(T, depth, mask, K, hook, config)
        assert result.intrusion_after_m <= result.intrusion_before_m
        if result.applied:
            applied += 1
            assert result.intrusion_after_m < result.intrusion_before_m
    assert applied >= 3


def test_looking_up_only_the_spheres_a_shift_can_bring_near_changes_no_answer(hook,
                                                                            monkeypatch):
    # The rounds look up only spheres whose unshifted distance, less how far the shifts can
    # have moved them, is within the clearance. Looking up every sphere every round (the
    # unpruned refinement) gives every answer the same: approaches through a wall, pushed
    # toward a block that stands in front of it.
    import ptpnet_core.refine as refine

    rng = np.random.default_rng(11)
    config = RefineConfig()
    cols = np.arange(W)[None, :]
    cases = []
    for _ in range(12):
        depth, mask = wall()
        # A block standing in front of the wall beside the approach's end: the pushes off
        # the wall move the finger toward the camera, near the block's face, whose points
        # start out of the spheres' reach.
        block = cols >= rng.integers(100, 116)
        depth = np.where(block, depth - rng.uniform(0.012, 0.03), depth)
        depth = (depth + rng.normal(0.0, 0.001, depth.shape)).astype(np.float32)
        T = trajectory(WALL_Z - rng.uniform(0.001, 0.006))
        T[:-2, :3, 3] += rng.normal(0.0, 0.003, (len(T) - 2, 3))
        cases.append((T, depth, mask))
    pruned = [refine_trajectory(T, d, m, K, hook, config) for T, d, m in cases]
    monkeypatch.setattr(refine, "_PRUNE_LOOKUPS", False)
    full = [refine_trajectory(T, d, m, K, hook, config) for T, d, m in cases]
    assert sum(r.applied for r in full) >= 3
    for a, b in zip(pruned, full, strict=True):
        np.testing.assert_array_equal(a.trajectory, b.trajectory)
        assert (a.applied, a.iterations, a.intrusion_before_m, a.intrusion_after_m) == \
            (b.applied, b.iterations, b.intrusion_before_m, b.intrusion_after_m)


def test_any_point_set_can_be_refined_against_as_the_frame_is(hook):
    """The pushes against the frame's visible points are the pushes against those points given
    directly; a whole surface behind them (hidden from the camera) pushes the hook off too."""
    depth, mask = wall()
    config = RefineConfig()
    T = trajectory(WALL_Z - 0.003)
    points = visible_points(depth, mask, K, config.max_points)
    framed = refine_trajectory(T, depth, mask, K, hook, config)
    direct = refine_against_points(T, points, hook, config)
    np.testing.assert_array_equal(direct.trajectory, framed.trajectory)
    assert direct.intrusion_after_m == framed.intrusion_after_m
    # A wall the camera does not see: an approach sweeping just behind it is pushed back.
    behind = points + np.array([0.0, 0.0, 0.006])
    T_behind = trajectory(WALL_Z + 0.009, goal_z=0.52)
    assert refine_trajectory(T_behind, depth, mask, K, hook, config).intrusion_before_m == 0.0
    pushed = refine_against_points(T_behind, behind, hook, config)
    assert pushed.applied and pushed.intrusion_before_m > 0.003
    assert pushed.intrusion_after_m < pushed.intrusion_before_m
    with pytest.raises(GeometryError, match=r"points must be finite \(P, 3\)"):
        refine_against_points(T, points[:, :2], hook, config)
    with pytest.raises(GeometryError, match=r"points must be finite"):
        refine_against_points(T, np.full((60, 3), np.nan), hook, config)
    with pytest.raises(GeometryError, match="NaN or inf"):
        bad = T.copy()
        bad[2, 1, 3] = np.inf
        refine_against_points(bad, points, hook, config)
    few = refine_against_points(T, points[:10], hook, config)
    assert not few.applied and "visible shoe points" in few.reason


def test_bad_inputs_are_named(hook):
    depth, mask = wall()
    T = trajectory(WALL_Z - 0.003)
    config = RefineConfig()
    nan = T.copy()
    nan[3, 0, 3] = np.nan
    with pytest.raises(GeometryError, match="NaN or inf"):
        refine_trajectory(nan, depth, mask, K, hook, config)
    with pytest.raises(GeometryError, match=r"\(N >= 3, 4, 4\)"):
        refine_trajectory(T[:2], depth, mask, K, hook, config)
    with pytest.raises(GeometryError, match="one \\(H, W\\) size"):
        refine_trajectory(T, depth, mask[:, :-1], K, hook, config)
    with pytest.raises(GeometryError, match="intrinsic"):
        refine_trajectory(T, depth, mask, np.zeros((3, 3)), hook, config)
    flat = T.copy()
    flat[-1] = flat[-2]
    result = refine_trajectory(flat, depth, mask, K, hook, config)
    assert not result.applied and "no lift direction" in result.reason


def test_config_is_checked_and_the_cell_and_the_evaluation_agree():
    with pytest.raises(ConfigError, match=r"refine\.clearance_m must be in"):
        RefineConfig(clearance_m=-0.001)
    with pytest.raises(ConfigError, match=r"refine\.iterations must be an integer"):
        RefineConfig(iterations=2.5)
    with pytest.raises(ConfigError, match=r"refine\.enabled must be true or false"):
        RefineConfig(enabled="yes")
    with pytest.raises(ConfigError, match=r"refine\.restart_offsets_m must hold at most 8"):
        RefineConfig(restart_offsets_m=(0.01, 0.2))
    with pytest.raises(ConfigError, match=r"refine\.restart_offsets_m must be a list"):
        RefineConfig(restart_offsets_m=0.01)
    assert RefineConfig.from_dict({"restart_offsets_m": [-0.01]}).restart_offsets_m == (-0.01,)
    with pytest.raises(ConfigError, match=r"unknown keys \['clearence_m'\]"):
        RefineConfig.from_dict({"clearence_m": 0.003})
    # The offline figures are only the cell's if both refine the same way.
    evaluation = yaml.safe_load((config_dir() / "eval.yaml").read_text())["refine"]
    cell = yaml.safe_load((config_dir() / "inference.yaml").read_text())
    cell = cell["inference"]["ros__parameters"]["refine"]
    assert RefineConfig.from_dict(evaluation) == RefineConfig.from_dict(cell)
    assert asdict(RefineConfig.from_dict(cell)) == asdict(RefineConfig())


@pytest.mark.parametrize("spread", [0.3, 40.0])  # a shoe's points; points far apart (big cells)
def test_point_grid_answers_as_a_kd_tree_with_a_distance_bound(spread):
    from scipy.spatial import cKDTree

    from ptpnet_core.refine import _PointGrid

    rng = np.random.default_rng(4)
    points = rng.uniform(0.0, spread, (3000, 3)) + np.array([0.1, -0.2, 0.5])
    points[:500] = points[0] + rng.normal(0.0, 0.004, (500, 3))  # a dense patch
    bound = 0.0145
    grid = _PointGrid(points, bound)
    queries = np.concatenate([points[rng.integers(0, len(points), 2000)]
                              + rng.normal(0.0, 0.01, (2000, 3)),
                              rng.uniform(-1.0, spread + 1.0, (2000, 3))])
    d, j = grid.query(queries)
    d_ref = cKDTree(points).query(queries, distance_upper_bound=bound)[0]
    found = np.isfinite(d_ref)
    assert found.sum() > 1000
    np.testing.assert_array_equal(np.isfinite(d), found)
    np.testing.assert_allclose(d[found], d_ref[found], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(j[~found], len(points))
    # The same nearest point (or one exactly as near).
    same = np.linalg.norm(points[j[found]] - queries[found], axis=1)
    np.testing.assert_allclose(same, d_ref[found], rtol=0, atol=1e-15)
    # A row mask answers only those rows.
    look = rng.random(len(queries)) < 0.3
    d_look, j_look = grid.query(queries, look)
    np.testing.assert_array_equal(d_look[look], d[look])
    assert np.isinf(d_look[~look]).all() and (j_look[~look] == len(points)).all()
