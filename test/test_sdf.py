"""Signed-distance grids against a slow obvious reference (brute-force point–triangle distance,
sign by ray parity along generic directions) on closed meshes, a box with an open pocket, a mesh
with a hole and the real scans; plus out-of-grid values, gradients, files and bad input."""

import math

import numpy as np
import pytest

from ptpnet_core import se3
from ptpnet_core.errors import GeometryError, MeshFormatError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.mesh_io import read_mesh
from ptpnet_core.paths import scans_dir
from ptpnet_core.sdf import BAND_VOXELS, SignedDistanceGrid, cached_grid, grid_cache_key

H = 0.002
# Far from the surface a node holds the exact distance to a nearby triangle (not always the
# nearest): an upper bound, allowed to exceed the truth by this much.
FAR_ERROR = 0.3 * H
# Trilinear interpolation of a 1-Lipschitz function errs by at most the weighted mean distance
# to the cell corners, which is at most √3/2 voxels; plus the node error.
QUERY_TOL = math.sqrt(3) / 2 * H + FAR_ERROR


# -- slow obvious references ------------------------------------------------------------------

def _point_triangle_distances(p, a, b, c):
    """Distances between points p and triangles (a, b, c), broadcast together: to the plane if
    the foot lies inside the triangle, else to the nearest of the three edges."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    height = np.sum((p - a) * n, axis=-1)
    foot = p - height[..., None] * n
    inside = np.ones(foot.shape[:-1], dtype=bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.sum(np.cross(v - u, foot - u) * n, axis=-1) >= 0
    best = np.where(inside, np.abs(height), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.clip(np.sum((p - u) * e, axis=-1) / np.sum(e * e, axis=-1), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (u + t[..., None] * e), axis=-1))
    return best


def ref_unsigned(points, tri):
    """Distance from each point to the nearest triangle, by trying every pair."""
    if len(points) < len(tri):
        return np.array([_point_triangle_distances(p, tri[:, 0], tri[:, 1], tri[:, 2]).min()
                         for p in points])
    return np.min([_point_triangle_distances(points, *t) for t in tri], axis=0)


RAY_DIRECTIONS = np.array([[0.31, 0.52, 0.79], [-0.63, 0.27, 0.42], [0.17, -0.83, -0.37]])


def ref_inside(points, tri):
    """Majority over three generic ray directions of the parity of ray–triangle hits
    (Möller–Trumbore)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    e1, e2 = b - a, c - a
    votes = np.zeros(len(points), dtype=int)
    for d in RAY_DIRECTIONS / np.linalg.norm(RAY_DIRECTIONS, axis=1, keepdims=True):
        pvec = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pvec)
        for i, p in enumerate(points):
            s = p - a
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.einsum("ij,ij->i", s, pvec) / det
                q = np.cross(s, e1)
                v = (q @ d) / det
                t = np.einsum("ij,ij->i", e2, q) / det
            hits = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
            votes[i] += hits.sum() % 2
    return votes >= 2


def ref_signed(points, tri):
    return np.where(ref_inside(points, tri), -1.0, 1.0) * ref_unsigned(points, tri)


# -- meshes -----------------------------------------------------------------------------------

def quads_to_mesh(vertices, quads):
    quads = np.asarray(quads)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return TriangleMesh(np.asarray(vertices, dtype=np.float64), faces)


def box_mesh(lo, hi):
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    q = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return quads_to_mesh(v, q)


def pocket_box(outer_lo=(0.0, 0.0, 0.0), outer_hi=(0.08, 0.05, 0.04),
               pocket_lo=(0.015, 0.012), pocket_hi=(0.065, 0.038), floor_z=0.01):
    """A box with a box-shaped pocket open at the top (like a shoe's opening), closed and
    outward-oriented."""
    (x0, y0, z0), (x1, y1, z1) = outer_lo, outer_hi
    (a0, b0), (a1, b1), f = pocket_lo, pocket_hi, floor_z
    v = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1),
         (a0, b0, z1), (a1, b0, z1), (a1, b1, z1), (a0, b1, z1),
         (a0, b0, f), (a1, b0, f), (a1, b1, f), (a0, b1, f)]
    q = [(0, 3, 2, 1), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7),
         (4, 5, 9, 8), (5, 6, 10, 9), (6, 7, 11, 10), (7, 4, 8, 11),
         (8, 9, 13, 12), (9, 10, 14, 13), (10, 11, 15, 14), (11, 8, 12, 15), (12, 13, 14, 15)]
    return quads_to_mesh(v, q)


def icosphere(radius, centre, levels=3):
    """A subdivided octahedron projected onto a sphere: closed, outward, 8·4^levels faces."""
    v = [np.array(p, dtype=float) for p in
         [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]]
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5),
             (0, 3, 5)]
    for _ in range(levels):
        mid = {}

        def midpoint(i, j, mid=mid):
            key = (min(i, j), max(i, j))
            if key not in mid:
                p = v[i] + v[j]
                v.append(p / np.linalg.norm(p))
                mid[key] = len(v) - 1
            return mid[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        faces = new
    return TriangleMesh(np.array(v) * radius + centre, np.array(faces))


def rotated(mesh, seed):
    rng = np.random.default_rng(seed)
    T = se3.make_transform(se3.sample_uniform_rotations(rng, 1)[0], rng.uniform(-0.05, 0.05, 3))
    return mesh.transformed(T)


def random_nodes(grid, n, rng):
    idx = np.stack([rng.integers(0, s, n) for s in grid.shape], axis=1)
    return grid.origin + H * idx, grid.values[idx[:, 0], idx[:, 1], idx[:, 2]].astype(float)


def near_surface_points(mesh, n, rng, reach):
    """Points within ``reach`` of the surface: surface samples pushed along random directions."""
    p = mesh.sample_points(n, rng)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return p + d * rng.uniform(0, reach, (n, 1))


# -- the test meshes are what they claim --------------------------------------------------------

def test_test_meshes_are_closed_and_outward():
    for mesh, volume in [(box_mesh((0, 0, 0), (0.04, 0.03, 0.02)), 0.04 * 0.03 * 0.02),
                         (pocket_box(), 0.08 * 0.05 * 0.04 - 0.05 * 0.026 * 0.03),
                         (icosphere(0.03, (0, 0, 0.04)), None)]:
        assert mesh.is_watertight()
        if volume is not None:
            assert mesh.volume() == pytest.approx(volume, rel=1e-12)
        else:
            assert 0.95 * 4 / 3 * math.pi * 0.03 ** 3 < mesh.volume() < 4 / 3 * math.pi * 0.03 ** 3


# -- against the reference --------------------------------------------------------------------

MESHES = {
    "box_on_grid_lines": box_mesh((0.0, 0.0, 0.0), (0.04, 0.03, 0.02)),
    "pocket_box": pocket_box(),
    "rotated_pocket_box": rotated(pocket_box(), 3),
    "rotated_box": rotated(box_mesh((0.0, 0.0, 0.0), (0.05, 0.03, 0.02)), 4),
    "sphere": icosphere(0.03, np.array([0.0, 0.0, 0.04])),
}


@pytest.fixture(scope="module")
def grids():
    return {name: SignedDistanceGrid.from_mesh(mesh, voxel_m=H, padding_m=0.01)
            for name, mesh in MESHES.items()}


@pytest.mark.parametrize("name", sorted(MESHES))
def test_node_values_match_the_reference(grids, name):
    mesh, grid = MESHES[name], grids[name]
    rng = np.random.default_rng(0)
    points, values = random_nodes(grid, 1500, rng)
    ref = ref_signed(points, mesh.triangles)
    near = np.abs(ref) <= BAND_VOXELS * H
    assert near.sum() > 100
    # Exact near the surface (float32 storage).
    np.testing.assert_allclose(values[near], ref[near], atol=1e-7)
    # Beyond, never closer than the truth and not much farther.
    excess = np.abs(values[~near]) - np.abs(ref[~near])
    assert excess.min() >= -1e-7 and excess.max() <= FAR_ERROR
    # The sign is right wherever the reference is not on the surface.
    off = np.abs(ref) > 1e-9
    np.testing.assert_array_equal(values[off] < 0, ref[off] < 0)


@pytest.mark.parametrize("name", ["box_on_grid_lines", "pocket_box"])
def test_every_node_sign_is_right_when_faces_lie_on_grid_planes(grids, name):
    # Faces, edges and corners through nodes and columns: the tie rule must count each
    # crossing once.
    mesh, grid = MESHES[name], grids[name]
    xs, ys, zs = grid.node_coordinates()
    nodes = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    lo, hi = mesh.bounds()
    x = nodes
    inside_outer = np.all((x > lo + 1e-9) & (x < hi - 1e-9), axis=1)
    if name == "pocket_box":
        in_pocket = ((x[:, 0] > 0.015 - 1e-9) & (x[:, 0] < 0.065 + 1e-9)
                     & (x[:, 1] > 0.012 - 1e-9) & (x[:, 1] < 0.038 + 1e-9)
                     & (x[:, 2] > 0.01 - 1e-9))
        inside_outer &= ~in_pocket
    on_surface = np.abs(grid.values.reshape(-1)) < 1e-9
    np.testing.assert_array_equal((grid.values.reshape(-1) < 0)[~on_surface],
                                  inside_outer[~on_surface])


@pytest.mark.parametrize("name", sorted(MESHES))
def test_queries_near_the_surface_match_the_reference(grids, name):
    mesh, grid = MESHES[name], grids[name]
    rng = np.random.default_rng(1)
    points = near_surface_points(mesh, 600, rng, 0.012)
    ref = ref_signed(points, mesh.triangles)
    got = grid.query(points)
    err = np.abs(got - ref)
    assert err.max() <= QUERY_TOL
    assert np.median(err) <= 0.1 * H  # the bound is for the worst cell; typical error is small
    far = np.abs(ref) > QUERY_TOL
    np.testing.assert_array_equal(got[far] < 0, ref[far] < 0)


def test_pocket_air_is_positive_and_walls_negative(grids):
    grid = grids["pocket_box"]
    # Middle of the pocket, middle of the floor slab, inside a side wall.
    # Pocket air 5 mm from a wall, the floor slab 3 mm above the bottom, a side wall 5 mm in
    # (each away from a medial axis, where trilinear interpolation of the distance is exact).
    got = grid.query(np.array([[0.04, 0.017, 0.03], [0.04, 0.025, 0.003], [0.005, 0.025, 0.02]]))
    np.testing.assert_allclose(got, [0.005, -0.003, -0.005], atol=1e-7)


def test_triangle_soup_and_orientation_do_not_matter(grids):
    mesh = MESHES["rotated_pocket_box"]
    soup = TriangleMesh(mesh.triangles.reshape(-1, 3),
                        np.arange(3 * len(mesh.faces)).reshape(-1, 3))
    flipped = TriangleMesh(mesh.vertices, mesh.faces[:, ::-1])
    expected = grids["rotated_pocket_box"].values
    near = np.abs(expected) <= BAND_VOXELS * H
    for other in (soup, flipped):
        values = SignedDistanceGrid.from_mesh(other, voxel_m=H, padding_m=0.01).values
        np.testing.assert_array_equal(values < 0, expected < 0)
        np.testing.assert_allclose(values[near], expected[near], atol=1e-7)
        # Far out, ties between triangles may break differently (float rounding).
        assert np.abs(values - expected).max() <= FAR_ERROR


def test_a_hole_does_not_flood_the_inside():
    centre = np.array([0.0, 0.0, 0.04])
    closed = icosphere(0.03, centre)
    # Cut a hole about 2 cm across, facing no axis in particular, so columns along every axis
    # pass through it.
    towards = centre + 0.03 * np.array([1.0, 2.0, 3.0]) / math.sqrt(14)
    cut = np.linalg.norm(closed.triangles.mean(axis=1) - towards, axis=1) < 0.008
    hole = closed.triangles[cut]
    holed = TriangleMesh(closed.vertices, closed.faces[~cut])
    assert holed.boundary_edge_count() > 6
    grid = SignedDistanceGrid.from_mesh(holed, voxel_m=H, padding_m=0.01)
    xs, ys, zs = grid.node_coordinates()
    nodes = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    radius_to_centre = np.linalg.norm(nodes - centre, axis=1)
    inside = radius_to_centre < 0.03
    # Columns through the hole along each axis: each would flip the parity of its nodes.
    lo, hi = hole.reshape(-1, 3).min(axis=0), hole.reshape(-1, 3).max(axis=0)
    through = [np.all((nodes[:, others] > lo[others]) & (nodes[:, others] < hi[others]), axis=1)
               & inside for others in ([0, 1], [1, 2], [0, 2])]
    assert all(t.sum() > 300 for t in through)
    # A node is misjudged only if two of its three columns pass through the hole, which puts it
    # within the hole's diameter of the hole.
    points = hole.reshape(-1, 3)
    diameter = np.linalg.norm(points[:, None] - points[None], axis=2).max()
    far_from_hole = ref_unsigned(nodes, hole) > diameter
    clear_of_facets = np.abs(radius_to_centre - 0.03) > 0.002
    judged = far_from_hole & clear_of_facets
    got = grid.values.reshape(-1) < 0
    np.testing.assert_array_equal(got[judged], inside[judged])
    assert judged.sum() > 0.7 * len(nodes)
    # Hundreds of those are nodes that parity along one axis alone would have turned inside out.
    assert sum((t & judged).sum() for t in through) > 500


# -- real scans -------------------------------------------------------------------------------

SCANS = sorted(p.name for p in scans_dir().iterdir() if (p / "mesh.ply").is_file())


@pytest.fixture(scope="module")
def scan_grids():
    out = {}
    for name in SCANS:
        mesh = read_mesh(scans_dir() / name / "mesh.ply")
        out[name] = (mesh, SignedDistanceGrid.from_mesh(mesh))
    return out


def first_hits_below(point, tri, count=2):
    """z of the first ``count`` surface crossings of the vertical ray down from ``point``."""
    rel = tri[:, :, :2] - point[:2]
    nxt = np.roll(rel, -1, axis=1)
    # cross[:, k]: twice the signed area of (point, v_k, v_k+1), the weight of vertex k+2.
    cross = rel[:, :, 0] * nxt[:, :, 1] - rel[:, :, 1] * nxt[:, :, 0]
    hit = (cross > 0).all(axis=1) | (cross < 0).all(axis=1)
    weights = np.roll(cross[hit], -1, axis=1)
    z = (weights * tri[hit, :, 2]).sum(axis=1) / weights.sum(axis=1)
    return sorted(z[z < point[2]], reverse=True)[:count]


@pytest.mark.parametrize("name", SCANS)
def test_scan_is_negative_in_the_sole_and_positive_in_the_opening(scan_grids, name):
    import yaml

    mesh, grid = scan_grids[name]
    goal = np.array(yaml.safe_load((scans_dir() / name / "shoe.yaml").read_text())["goal"]
                    ["position"])
    # The goal is in the air of the collar opening, with room for the 4 mm hook rod.
    assert grid.query(goal) > 0.008
    # Straight below it: the insole's top, then the sole's underside; between them, material.
    insole, underside = first_hits_below(goal, mesh.triangles)
    assert insole - underside > 2 * H
    middle = np.array([goal[0], goal[1], (insole + underside) / 2])
    inside = grid.query(middle)
    assert -(insole - underside) / 2 - QUERY_TOL <= inside < -H
    # And below the sole, near the ground, air again.
    assert grid.query(np.array([goal[0], goal[1], underside - 0.003])) > 0


def test_scan_queries_match_the_reference(scan_grids):
    mesh, grid = scan_grids[SCANS[0]]
    rng = np.random.default_rng(2)
    points = near_surface_points(mesh, 100, rng, 0.015)
    ref = ref_signed(points, mesh.triangles)
    got = grid.query(points)
    assert np.abs(got - ref).max() <= QUERY_TOL
    far = np.abs(ref) > QUERY_TOL
    np.testing.assert_array_equal(got[far] < 0, ref[far] < 0)
    nodes, values = random_nodes(grid, 200, rng)
    ref = ref_unsigned(nodes, mesh.triangles)
    excess = np.abs(values) - ref
    assert excess.min() >= -1e-7 and excess.max() <= FAR_ERROR


# -- the rest of the contract -----------------------------------------------------------------

def test_outside_the_grid_adds_the_distance_to_the_box(grids):
    grid = grids["sphere"]
    lo, hi = grid.bounds()
    rng = np.random.default_rng(3)
    points = rng.uniform(lo - 0.2, hi + 0.2, (500, 3))
    clamped = np.clip(points, lo, hi)
    expected = grid.query(clamped) + np.linalg.norm(points - clamped, axis=1)
    np.testing.assert_allclose(grid.query(points), expected, atol=1e-12)
    outside = np.any((points < lo) | (points > hi), axis=1)
    assert (grid.query(points[outside]) >= 0.01 - 1e-7).all()  # at least the padding
    # And the true distance is never below the padding either.
    assert (ref_unsigned(points[outside][:50], MESHES["sphere"].triangles) >= 0.01).all()


def test_query_is_lipschitz(grids):
    rng = np.random.default_rng(4)
    for name, grid in grids.items():
        lo, hi = grid.bounds()
        a = rng.uniform(lo - 0.02, hi + 0.02, (2000, 3))
        b = a + rng.normal(scale=0.003, size=a.shape)
        slope = np.abs(grid.query(a) - grid.query(b)) / np.linalg.norm(a - b, axis=1)
        assert slope.max() <= grid.lipschitz() + 1e-6, name
        assert math.sqrt(3) <= grid.lipschitz() <= 1.01 * math.sqrt(3), name


def test_gradient_is_the_face_normal_near_a_face(grids):
    rng = np.random.default_rng(5)
    # The pose that made "rotated_box" from the axis-aligned box.
    T = rotated_transform(box_mesh((0.0, 0.0, 0.0), (0.05, 0.03, 0.02)), MESHES["rotated_box"])
    grid = grids["rotated_box"]
    # Points over the middle of the top face (z = 0.02), 1–3 mm inside or outside.
    local = np.column_stack([rng.uniform(0.015, 0.035, 200), rng.uniform(0.01, 0.02, 200),
                             0.02 + rng.choice([-1, 1], 200) * rng.uniform(0.001, 0.003, 200)])
    grad = grid.gradient(se3.transform_points(T, local))
    np.testing.assert_allclose(grad, np.broadcast_to(T[:3, 2], grad.shape), atol=1e-4)


def rotated_transform(base, moved):
    """The rigid transform mapping ``base``'s vertices onto ``moved``'s (same order)."""
    p, q = base.vertices, moved.vertices
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    U, _, Vt = np.linalg.svd((q - qc).T @ (p - pc))
    R = U @ Vt
    return se3.make_transform(R, qc - R @ pc)


def test_save_load_round_trip(grids, tmp_path):
    grid = grids["pocket_box"]
    grid.save(tmp_path / "g.npz")
    back = SignedDistanceGrid.load(tmp_path / "g.npz")
    np.testing.assert_array_equal(back.values, grid.values)
    np.testing.assert_array_equal(back.origin, grid.origin)
    assert back.voxel_m == grid.voxel_m
    assert back.key == grid.key == grid_cache_key(MESHES["pocket_box"], H, 0.01)
    points = np.random.default_rng(6).uniform(-0.02, 0.1, (100, 3))
    np.testing.assert_array_equal(back.query(points), grid.query(points))


def test_cache_key_changes_with_mesh_and_settings():
    mesh = MESHES["pocket_box"]
    keys = {grid_cache_key(mesh, H, 0.01), grid_cache_key(mesh, 0.003, 0.01),
            grid_cache_key(mesh, H, 0.02), grid_cache_key(MESHES["rotated_pocket_box"], H, 0.01)}
    assert len(keys) == 4


def test_bad_files(tmp_path, grids):
    with pytest.raises(MeshFormatError, match="cannot read signed-distance grid"):
        SignedDistanceGrid.load(tmp_path / "none.npz")
    np.savez(tmp_path / "partial.npz", values=np.zeros((2, 2, 2)))
    with pytest.raises(MeshFormatError, match="lacks \\['format_version', 'key', 'origin'"):
        SignedDistanceGrid.load(tmp_path / "partial.npz")
    np.savez(tmp_path / "objects.npz", values=np.array([{"a": 1}], dtype=object))
    with pytest.raises(MeshFormatError, match="cannot read signed-distance grid"):
        SignedDistanceGrid.load(tmp_path / "objects.npz")
    np.savez(tmp_path / "bad.npz", values=np.zeros((2, 2)), origin=np.zeros(3),
             voxel_m=0.002, key="", format_version=1)
    with pytest.raises(MeshFormatError, match="inconsistent: grid values must have shape"):
        SignedDistanceGrid.load(tmp_path / "bad.npz")


def _damaged(data: bytes) -> dict[str, bytes]:
    """Damaged copies of an npz file's bytes: cut short at several lengths, and with bytes
    overwritten inside a compressed member and at the start of the central directory."""
    out = {f"cut_{n}": data[:n] for n in (0, 10, 5000, len(data) // 2, len(data) - 10)}
    for name, at in (("member", len(data) // 3), ("directory", data.rindex(b"PK\x01\x02"))):
        changed = bytearray(data)
        changed[at:at + 8] = b"\xff" * 8
        out[name] = bytes(changed)
    return out


def test_a_damaged_file_is_named_and_a_damaged_cache_entry_is_rebuilt(tmp_path):
    mesh = MESHES["pocket_box"]
    grid = cached_grid(mesh, H, cache_dir=tmp_path, padding_m=0.01)
    (entry,) = tmp_path.glob("*.npz")
    good = entry.read_bytes()
    for what, data in _damaged(good).items():
        entry.write_bytes(data)
        with pytest.raises(MeshFormatError, match=f"cannot read signed-distance grid {entry}"):
            SignedDistanceGrid.load(entry)
        rebuilt = cached_grid(mesh, H, cache_dir=tmp_path, padding_m=0.01)
        np.testing.assert_array_equal(rebuilt.values, grid.values, err_msg=what)
        # The damaged entry was replaced with a good one.
        np.testing.assert_array_equal(SignedDistanceGrid.load(entry).values, grid.values)


def test_bad_input(grids):
    grid = grids["sphere"]
    with pytest.raises(GeometryError, match=r"points must have shape \(\.\.\., 3\), got \(4, 2\)"):
        grid.query(np.zeros((4, 2)))
    with pytest.raises(GeometryError, match="points contain NaN or inf"):
        grid.query(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(GeometryError, match="points contain NaN"):
        grid.gradient(np.array([np.inf, 0.0, 0.0]))
    mesh = MESHES["sphere"]
    with pytest.raises(GeometryError, match="voxel_m must be a positive number of metres, got 0"):
        SignedDistanceGrid.from_mesh(mesh, voxel_m=0.0)
    with pytest.raises(GeometryError, match="padding_m must be a non-negative number"):
        SignedDistanceGrid.from_mesh(mesh, padding_m=-0.01)
    with pytest.raises(GeometryError, match=r"needs \d+ nodes, more than 40000000"):
        SignedDistanceGrid.from_mesh(mesh, voxel_m=0.0002)
    flat = TriangleMesh(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.array([[0, 1, 2]]))
    with pytest.raises(GeometryError, match="mesh with no area"):
        SignedDistanceGrid.from_mesh(flat)
    with pytest.raises(GeometryError, match="every n >= 2, got \\(1, 3, 3\\)"):
        SignedDistanceGrid(np.zeros((1, 3, 3)), np.zeros(3), 0.002)
    with pytest.raises(GeometryError, match="voxel size must be a positive"):
        SignedDistanceGrid(np.zeros((2, 2, 2)), np.zeros(3), -1.0)


def test_grid_kernels_release_the_gil():
    # sim_arm builds a new shoe's grid on its judge thread while its 125 Hz control loop runs
    # on the main thread: a kernel holding the GIL stalled /joint_states by 0.17 s a build
    # (measured), and the streamer aborts a motion whose joint states go stale.
    from ptpnet_core import sdf

    for kernel in (sdf._band_distances, sdf._far_distances, sdf._sweep_distances,
                   sdf._column_votes, sdf._query):
        assert kernel.targetoptions.get("nogil") is True, kernel.__name__
