"""Hook collision checking against a slow obvious reference (nearest distance between the hook's
dense centreline cloud and the shoe's dense surface cloud, minus the rod radius), table contact,
penetration depth, batching, early exit, paths and bad input."""

import itertools
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ptpnet_core import se3
from ptpnet_core.collision import PARALLEL_MIN_POSES, HookCollisionChecker, measure_checks_per_s
from ptpnet_core.errors import GeometryError
from ptpnet_core.hook import PARTS, load_hook
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.mesh_io import read_mesh
from ptpnet_core.paths import scans_dir
from ptpnet_core.sdf import SignedDistanceGrid

H = 0.001
PADDING = 0.02
# A shoe-like solid standing on the table (z = 0): a box with a pocket open at the top.
OUTER = (np.zeros(3), np.array([0.12, 0.07, 0.06]))
POCKET = (np.array([0.02, 0.015, 0.015]), np.array([0.10, 0.055, 0.06]))


def pocket_box_mesh():
    (x0, y0, z0), (x1, y1, z1) = OUTER
    (a0, b0, f), (a1, b1, _) = POCKET
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1),
         (a0, b0, z1), (a1, b0, z1), (a1, b1, z1), (a0, b1, z1),
         (a0, b0, f), (a1, b0, f), (a1, b1, f), (a0, b1, f)]
    q = np.array([(0, 3, 2, 1), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7),
                  (4, 5, 9, 8), (5, 6, 10, 9), (6, 7, 11, 10), (7, 4, 8, 11),
                  (8, 9, 13, 12), (9, 10, 14, 13), (10, 11, 15, 14), (11, 8, 12, 15),
                  (12, 13, 14, 15)])
    mesh = TriangleMesh(np.array(v, dtype=float), np.concatenate([q[:, :3], q[:, [0, 2, 3]]]))
    assert mesh.is_watertight()
    return mesh


def surface_rectangles():
    """The same surface as axis-aligned rectangles (corner, edge u, edge v)."""
    (x0, y0, z0), (x1, y1, z1) = OUTER
    (a0, b0, f), (a1, b1, _) = POCKET
    X, Y, Z = np.eye(3)
    return [
        ((x0, y0, z0), (x1 - x0) * X, (y1 - y0) * Y),  # bottom
        ((x0, y0, z0), (x1 - x0) * X, (z1 - z0) * Z), ((x0, y1, z0), (x1 - x0) * X, z1 * Z),
        ((x0, y0, z0), (y1 - y0) * Y, (z1 - z0) * Z), ((x1, y0, z0), (y1 - y0) * Y, z1 * Z),
        # the top, a ring around the opening, as four rectangles
        ((x0, y0, z1), (x1 - x0) * X, (b0 - y0) * Y), ((x0, b1, z1), (x1 - x0) * X, (y1 - b1) * Y),
        ((x0, b0, z1), (a0 - x0) * X, (b1 - b0) * Y), ((a1, b0, z1), (x1 - a1) * X, (b1 - b0) * Y),
        # pocket walls and floor
        ((a0, b0, f), (a1 - a0) * X, (z1 - f) * Z), ((a0, b1, f), (a1 - a0) * X, (z1 - f) * Z),
        ((a0, b0, f), (b1 - b0) * Y, (z1 - f) * Z), ((a1, b0, f), (b1 - b0) * Y, (z1 - f) * Z),
        ((a0, b0, f), (a1 - a0) * X, (b1 - b0) * Y),
    ]


def surface_cloud(spacing):
    """Dense points on the surface: a lattice on each rectangle, at most ``spacing`` apart
    along each edge, so every surface point is within spacing/√2 of one of them."""
    clouds = []
    for corner, u, v in surface_rectangles():
        nu = math.ceil(np.linalg.norm(u) / spacing) + 1
        nv = math.ceil(np.linalg.norm(v) / spacing) + 1
        s, t = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="ij")
        clouds.append(np.asarray(corner) + s.reshape(-1, 1) * u + t.reshape(-1, 1) * v)
    return np.concatenate(clouds)


def inside_solid(points):
    in_outer = np.all((points > OUTER[0]) & (points < OUTER[1]), axis=-1)
    in_pocket = np.all((points > POCKET[0]) & (points < POCKET[1] + [0, 0, 1.0]), axis=-1)
    return in_outer & ~in_pocket


CLOUD_SPACING = 0.0007
CENTRELINE_SPACING = 0.00025


class Reference:
    """The slow obvious clearance: min over dense hook centreline points of min(±distance to the
    nearest shoe cloud point − r, z − table − r), negative distance inside the solid."""

    def __init__(self, hook, table_z):
        self.line = hook.centreline(CENTRELINE_SPACING)
        self.radius = hook.rod_radius_m
        self.table_z = table_z
        self.tree = cKDTree(surface_cloud(CLOUD_SPACING))

    def __call__(self, T):
        points = np.einsum("mij,kj->mki", T[:, :3, :3], self.line) + T[:, None, :3, 3]
        flat = points.reshape(-1, 3)
        d = self.tree.query(flat)[0]
        signed = np.where(inside_solid(flat), -d, d).reshape(points.shape[:2])
        return np.minimum(signed, points[..., 2] - self.table_z).min(axis=1) - self.radius


@pytest.fixture(scope="module")
def hook():
    return load_hook()


@pytest.fixture(scope="module")
def sdf():
    return SignedDistanceGrid.from_mesh(pocket_box_mesh(), voxel_m=H, padding_m=PADDING)


@pytest.fixture(scope="module")
def checker(hook, sdf):
    return HookCollisionChecker(hook, sdf, table_z=0.0)


def random_poses(rng, n, margin=0.04):
    """Hook poses with the catch point in or around the solid, rotations uniform among those
    whose shaft leans up at least a little (as when the hook hangs from a robot over a table)."""
    R = se3.sample_uniform_rotations(rng, 8 * n)
    R = R[R[:, 2, 2] > 0.2][:n]
    assert len(R) == n
    t = rng.uniform(OUTER[0] - margin, OUTER[1] + margin, (n, 3))
    t[:, 2] = rng.uniform(0.0, 0.1, n)
    return se3.make_transform(R, t)


def hanging_poses(rng, n):
    """Upright hooks (finger along x, shaft up) with the catch point somewhere in the pocket."""
    # Finger 2–12 mm above the floor, shaft 5–10 mm from the heel-side wall, finger 8–20 mm
    # from the side walls: some poses free, some touching.
    lo = POCKET[0] + [0.012, 0.012, 0.0086]
    hi = np.array([POCKET[0][0] + 0.017, POCKET[1][1] - 0.012, POCKET[0][2] + 0.0186])
    t = lo + (hi - lo) * rng.random((n, 3))
    R = np.stack([se3.rot_z(a) for a in rng.uniform(-0.1, 0.1, n)])
    return se3.make_transform(R, t)


def test_clearance_matches_the_point_cloud_reference(hook, checker):
    rng = np.random.default_rng(0)
    T = np.concatenate([random_poses(rng, 250), hanging_poses(rng, 150)])
    ref = Reference(hook, 0.0)(T)
    got = checker.clearance(T)
    # Where the two may differ: trilinear interpolation (√3/2 voxel) plus the grid's far-field
    # error (0.3 voxel, see test_sdf); the checker's spheres are spaced s along the centreline
    # (it may miss the closest point by s/2); the reference's clouds put every surface point
    # within spacing/√2 of a cloud point and every centreline point within half its spacing.
    tol = ((math.sqrt(3) / 2 + 0.3) * H + hook.sphere_spacing_m / 2
           + CLOUD_SPACING / math.sqrt(2) + CENTRELINE_SPACING / 2)
    near = ref < PADDING / 2  # every sphere that matters lies inside the grid
    assert near.sum() > 250
    assert (ref[near] < 0).sum() > 50 and (ref[near] > 0).sum() > 50
    err = np.abs(got[near] - ref[near])
    assert err.max() <= tol
    assert np.median(err) <= 0.3 * tol
    # Far away the grid is conservative enough: it never reports contact there.
    assert (got[~near] > 0).all()


def test_table_contact_is_exact_away_from_the_shoe(hook, sdf):
    table_z = 0.01
    checker = HookCollisionChecker(hook, sdf, table_z=table_z)
    finger_z = hook.finger_tip()[2]  # lowest centreline height in E
    heights = np.linspace(-0.02, 0.05, 15)
    T = se3.make_transform(np.eye(3), np.stack([np.full(15, -0.3), np.zeros(15), heights], 1))
    expected = heights + finger_z - hook.rod_radius_m - table_z
    np.testing.assert_allclose(checker.clearance(T), expected, atol=1e-12)
    assert (checker.clearance(T) < 0).sum() == (expected < 0).sum() > 0
    # Tilted: the lowest sphere decides.
    rng = np.random.default_rng(1)
    T = se3.make_transform(se3.sample_uniform_rotations(rng, 50), [-0.4, 0.0, 0.3])
    centres, r = hook.collision_spheres()
    z = np.einsum("mj,kj->mk", T[:, 2, :3], centres) + T[:, 2, 3:]
    np.testing.assert_allclose(checker.clearance(T), z.min(axis=1) - r - table_z, atol=1e-12)


def test_penetration_depth_inside_the_floor(hook, checker):
    # Finger 5 mm above the underside, inside the floor slab and the wall beyond it.
    z = 0.005 - hook.finger_tip()[2]
    T = se3.make_transform(np.eye(3), [0.05, 0.035, z])
    parts = checker.clearance_per_part(T)
    assert parts["finger"] == pytest.approx(-0.005 - hook.rod_radius_m, abs=1e-6)
    # The bend climbs through the 15 mm floor; its deepest sphere is near the slab's middle
    # plane, 7.5 mm in (where trilinear interpolation rounds the kink by up to half a voxel).
    assert -0.0075 - hook.rod_radius_m - 1e-6 <= parts["bend"] <= -0.007 - hook.rod_radius_m
    assert parts["shaft"] > parts["bend"]  # it only grazes the floor, up in the pocket's air
    assert checker.clearance(T) == min(parts.values())
    assert not checker.is_free(T)


def numpy_clearances(hook, sdf, T, table_z):
    """(M, K) clearance of every sphere, computed plainly."""
    centres, r = hook.collision_spheres()
    world = np.einsum("mij,kj->mki", T[:, :3, :3], centres) + T[:, None, :3, 3]
    return np.minimum(sdf.query(world), world[..., 2] - table_z) - r


def check_against_numpy(hook, sdf, checker, T):
    each = numpy_clearances(hook, sdf, T, checker.table_z)
    # Exact: skipping groups of spheres by their Lipschitz bound never skips the minimum.
    np.testing.assert_allclose(checker.clearance(T), each.min(axis=1), rtol=0, atol=1e-12)
    parts = checker.clearance_per_part(T)
    for i, name in enumerate(PARTS):
        np.testing.assert_allclose(parts[name], each[:, hook.part_of_sphere == i].min(axis=1),
                                   rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.minimum.reduce([parts[p] for p in PARTS]),
                                  checker.clearance(T))
    for margin in (-0.003, 0.0, 0.005):
        np.testing.assert_array_equal(checker.is_free(T, margin), each.min(axis=1) > margin)


def test_kernel_equals_the_numpy_formula(hook, sdf, checker):
    rng = np.random.default_rng(2)
    check_against_numpy(hook, sdf, checker, np.concatenate([random_poses(rng, 300),
                                                             hanging_poses(rng, 100)]))


def test_kernel_equals_the_numpy_formula_on_a_scan(hook):
    name = sorted(p.name for p in scans_dir().iterdir() if (p / "mesh.ply").is_file())[0]
    sdf = SignedDistanceGrid.from_mesh(read_mesh(scans_dir() / name / "mesh.ply"))
    checker = HookCollisionChecker(hook, sdf, table_z=0.0)
    rng = np.random.default_rng(8)
    lo, hi = sdf.bounds()
    R = se3.sample_uniform_rotations(rng, 8000)
    R = R[R[:, 2, 2] > 0.0][:2000]
    T = se3.make_transform(R, rng.uniform(lo + 0.03, hi - 0.03, (len(R), 3)))
    check_against_numpy(hook, sdf, checker, T)
    assert 0.1 < checker.is_free(T).mean() < 0.9


def test_batched_equals_one_by_one(checker):
    rng = np.random.default_rng(3)
    T = random_poses(rng, PARALLEL_MIN_POSES + 88)  # the threaded kernel
    batched = checker.clearance(T)
    singles = np.array([checker.clearance(t) for t in T])  # the one-thread kernel
    assert singles.shape == (len(T),) and checker.clearance(T[0]).shape == ()
    np.testing.assert_array_equal(batched, singles)
    np.testing.assert_array_equal(checker.clearance(T[:24].reshape(2, 3, 4, 4, 4)),
                                  batched[:24].reshape(2, 3, 4))


def test_is_free_agrees_with_clearance(checker):
    rng = np.random.default_rng(4)
    T = np.concatenate([random_poses(rng, 400), hanging_poses(rng, 200)])
    clearance = checker.clearance(T)
    for margin in (-0.004, 0.0, 0.003, 0.01):
        np.testing.assert_array_equal(checker.is_free(T, margin), clearance > margin)
    # A margin exactly at a pose's clearance is not free.
    assert not checker.is_free(T[:1], float(clearance[0]))[0]
    free = checker.is_free(T)
    assert 0.1 < free.mean() < 0.9


def test_path_poses_move_no_hook_point_more_than_a_step(hook, checker):
    rng = np.random.default_rng(5)
    waypoints = random_poses(rng, 6)
    step = 0.003
    poses = checker.path_poses(waypoints, step)
    np.testing.assert_array_equal(poses[0], waypoints[0])
    np.testing.assert_allclose(poses[-1], waypoints[-1], atol=1e-12)
    points = hook.surface_mesh().vertices
    world = np.einsum("mij,kj->mki", poses[:, :3, :3], points) + poses[:, None, :3, 3]
    moved = np.linalg.norm(np.diff(world, axis=0), axis=2).max(axis=1)
    assert moved.max() <= step
    assert moved.max() >= 0.5 * step  # not wastefully fine


def test_path_clearance_bounds_the_continuous_path(checker, sdf):
    rng = np.random.default_rng(6)
    for _ in range(5):
        waypoints = np.concatenate([hanging_poses(rng, 2), random_poses(rng, 2)])
        step = 0.002
        got = checker.path_clearance(waypoints, step)
        assert got <= checker.clearance(waypoints).min()
        dense = np.concatenate([se3.interpolate_poses(a, b, np.linspace(0, 1, 3000))
                                for a, b in itertools.pairwise(waypoints)])
        truth = checker.clearance(dense).min()
        assert got - sdf.lipschitz() * step / 2 <= truth <= got


def test_measure_checks_per_s_reports_a_rate(checker):
    rate = measure_checks_per_s(checker, 2000, np.random.default_rng(7))
    assert math.isfinite(rate) and rate > 0
    with pytest.raises(GeometryError, match="need at least one pose to time, got n = 0"):
        measure_checks_per_s(checker, 0, np.random.default_rng(7))


def test_bad_input(hook, sdf, checker):
    good = se3.make_transform(np.eye(3), [0.0, 0.0, 0.1])
    with pytest.raises(GeometryError, match=r"must have shape \(\.\.\., 4, 4\), got \(4, 3\)"):
        checker.clearance(np.zeros((4, 3)))
    with pytest.raises(GeometryError, match=r"got \(16,\)"):
        checker.clearance(np.zeros(16))
    bad = np.stack([good, good, good])
    bad[1, 0, 3] = np.nan
    with pytest.raises(GeometryError, match=r"contain NaN or inf \(pose 1 of 3\)"):
        checker.clearance(bad)
    with pytest.raises(GeometryError, match="NaN or inf"):
        checker.is_free(bad)
    with pytest.raises(GeometryError, match="NaN or inf"):
        checker.clearance_per_part(bad)
    scaled = good.copy()
    scaled[:3, :3] *= 1.01
    with pytest.raises(GeometryError, match=r"proper rotation blocks .*pose 0 of 1 has \|RᵀR − I\|"
                                            r" = 2\.01e-02"):
        checker.clearance(scaled)
    mirrored = good.copy()
    mirrored[0, 0] = -1.0
    with pytest.raises(GeometryError, match=r"det = -1\.0000"):
        checker.clearance(mirrored)
    lifted = good.copy()
    lifted[3, 2] = 0.5
    with pytest.raises(GeometryError, match=r"bottom row \[0, 0, 0, 1\], pose 0 of 1 has "
                                            r"\[0\.0, 0\.0, 0\.5, 1\.0\]"):
        checker.clearance(lifted)
    with pytest.raises(GeometryError, match="margin_m must be a finite number of metres, got nan"):
        checker.is_free(good, float("nan"))
    with pytest.raises(GeometryError, match="table_z must be a finite height in metres, got inf"):
        HookCollisionChecker(hook, sdf, table_z=math.inf)
    with pytest.raises(GeometryError, match=r"a path must have shape \(K, 4, 4\) with K >= 1, got "
                                            r"\(0, 4, 4\)"):
        checker.path_clearance(np.zeros((0, 4, 4)))
    with pytest.raises(GeometryError, match="path waypoints T_S_E contain NaN"):
        checker.path_clearance(bad)
    with pytest.raises(GeometryError, match="step_m must be a positive number of metres, got 0"):
        checker.path_clearance(np.stack([good, good]), 0.0)
