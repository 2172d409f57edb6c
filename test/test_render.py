"""The renderer: exact geometry (noise-free depth back-projects onto the surface; depth and mask
agree with a brute-force ray caster), shading, materials, scene helpers, errors and the
``ptpnet render`` verb."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.catalog import GENERATED_FAMILIES, resolve_shoe
from ptpnet_core.cli import main
from ptpnet_core.errors import ConfigError, GeometryError, RenderError
from ptpnet_core.materials import (
    PALETTES,
    Material,
    TableMaterial,
    shoe_material,
    table_material,
)
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.render import (
    Distractor,
    Lighting,
    Scene,
    SceneRenderer,
    box_mesh,
    cylinder_mesh,
    look_at,
    orbit_camera,
    random_distractors,
    random_scene,
    render,
    upright_pose,
)
from ptpnet_core.se3 import invert, make_transform, rot_x, rot_z, transform_points
from ptpnet_core.shoe import Shoe, ShoeGoal
from ptpnet_core.shoe_io import load_shoe

CAMERA = PinholeCamera(640, 480, 615.96, 616.12, 321.53, 240.09)
SCAN = "/work/shared/shoes/11pro_SL_TRX_FG"
GREY = Material((0.5, 0.5, 0.5), (0.5, 0.5, 0.5), texture_amplitude=0.0, grain=0.0,
                specular=0.0)


# ---------------------------------------------------------------- test geometry

def icosphere(radius: float, subdivisions: int) -> TriangleMesh:
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t),
         (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    vertices = [np.array(p, float) / np.linalg.norm(p) for p in v]
    faces = f
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(a, b, cache=cache):
            key = (min(a, b), max(a, b))
            if key not in cache:
                p = vertices[a] + vertices[b]
                vertices.append(p / np.linalg.norm(p))
                cache[key] = len(vertices) - 1
            return cache[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    # Sit the sphere on the table (frame on its lowest point).
    return TriangleMesh(np.array(vertices) * radius + [0, 0, radius], np.array(faces))


def u_shape() -> TriangleMesh:
    """Two walls on a floor (three closed boxes): a mesh with a cavity a camera can see into."""
    parts = [(box_mesh((0.2, 0.1, 0.02)), [0, 0, 0]),
             (box_mesh((0.02, 0.1, 0.1)), [-0.09, 0, 0.02]),
             (box_mesh((0.02, 0.1, 0.1)), [0.09, 0, 0.02])]
    vertices, faces, offset = [], [], 0
    for mesh, shift in parts:
        vertices.append(mesh.vertices + shift)
        faces.append(mesh.faces + offset)
        offset += len(mesh.vertices)
    return TriangleMesh(np.concatenate(vertices), np.concatenate(faces))


def open_box() -> TriangleMesh:
    """A box without its top: not watertight, so its inside (back faces) must be drawn."""
    box = box_mesh((0.08, 0.06, 0.05))
    normals = box.face_normals()
    return TriangleMesh(box.vertices, box.faces[normals[:, 2] < 0.5])


def as_shoe(mesh: TriangleMesh, family: str = "scan") -> Shoe:
    return Shoe(name="test", family=family, mesh=mesh, points=mesh.vertices,
                goal=ShoeGoal(np.zeros(3), np.array([1.0, 0, 0])))


def grey_scene(shoe: Shoe, T_W_shoe=None, distractors=(), lighting=None) -> Scene:
    return Scene(shoe=shoe, T_W_shoe=np.eye(4) if T_W_shoe is None else T_W_shoe,
                 material=GREY, table=TableMaterial("cloth", (0.5, 0.5, 0.5), contrast=0.0,
                                                    specular=0.0),
                 lighting=lighting or Lighting(), distractors=tuple(distractors))


# ---------------------------------------------------------------- references

def ray_cast(triangles_cam: list[np.ndarray], pixels: np.ndarray, camera: PinholeCamera,
             T_camera_W: np.ndarray, table_half: tuple[float, float]) -> tuple[np.ndarray, ...]:
    """Brute force: for each pixel (row, col) the depth and index of the nearest surface among
    the table (index -2), nothing (-1, depth 0) and each object's triangles (index = object)."""
    rays = np.stack([(pixels[:, 1] - camera.cx) / camera.fx,
                     (pixels[:, 0] - camera.cy) / camera.fy, np.ones(len(pixels))], axis=1)
    best = np.full(len(pixels), np.inf)
    which = np.full(len(pixels), -1)
    for obj, tri in enumerate(triangles_cam):
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        e1, e2 = b - a, c - a
        for i, d in enumerate(rays):
            # Möller–Trumbore against every triangle at once.
            p = np.cross(d, e2)
            det = np.einsum("ij,ij->i", e1, p)
            ok = np.abs(det) > 1e-15
            inv = np.where(ok, 1 / np.where(ok, det, 1), 0)
            s = -a
            u = np.einsum("ij,ij->i", s, p) * inv
            q = np.cross(s, e1)
            v = (q @ d) * inv
            t = np.einsum("ij,ij->i", e2, q) * inv
            hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
            if hit.any():
                tmin = t[hit].min()
                if tmin < best[i]:
                    best[i], which[i] = tmin, obj
    T_W_camera = invert(T_camera_W)
    origin = T_W_camera[:3, 3]
    dirs = rays @ T_W_camera[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = -origin[2] / dirs[:, 2]
    hit_w = origin + t_table[:, None] * dirs
    on_table = ((t_table > 0) & (np.abs(hit_w[:, 0]) <= table_half[0])
                & (np.abs(hit_w[:, 1]) <= table_half[1]))
    table_first = on_table & (t_table < best)
    best[table_first] = t_table[table_first]
    which[table_first] = -2
    best[~np.isfinite(best)] = 0
    return best, which


def closest_distance(points: np.ndarray, mesh: TriangleMesh, within: float) -> np.ndarray:
    """Exact distance from each point to the mesh surface, for points within ``within`` of it
    (larger distances are reported as inf). Only triangles whose bounding box, grown by
    ``within``, contains the point are examined, which cannot miss a triangle that close."""
    tri = mesh.triangles
    lo, hi = tri.min(axis=1) - within, tri.max(axis=1) + within
    out = np.full(len(points), np.inf)
    for i, p in enumerate(points):
        cand = np.nonzero(((p >= lo) & (p <= hi)).all(axis=1))[0]
        if len(cand):
            out[i] = point_triangle_distance(p, tri[cand]).min()
    return out


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(T,) exact distances from point p to triangles (T, 3, 3) (Ericson, Real-Time Collision
    Detection §5.1.5: closest point by Voronoi region)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    closest = np.empty_like(a)
    done = np.zeros(len(a), bool)

    def put(mask, value):
        nonlocal done
        m = mask & ~done
        closest[m] = value[m]
        done |= m

    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), a)
        put((d3 >= 0) & (d4 <= d3), b)
        put((d6 >= 0) & (d5 <= d6), c)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + (d1 / (d1 - d3))[:, None] * ab)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + (d2 / (d2 - d6))[:, None] * ac)
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + w[:, None] * (c - b))
        denom = 1 / (va + vb + vc)
        put(np.ones(len(a), bool),
            a + (vb * denom)[:, None] * ab + (vc * denom)[:, None] * ac)
    return np.linalg.norm(p - closest, axis=1)


def test_point_triangle_distance_reference_is_right():
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], float)
    cases = {(0.2, 0.2, 0.5): 0.5, (-1, 0, 0): 1.0, (2, 0, 0): 1.0, (0.5, -1, 0): 1.0,
             (1, 1, 0): 0.5 ** 0.5, (0.25, 0.25, 0): 0.0}
    for p, expected in cases.items():
        assert point_triangle_distance(np.array(p, float), tri)[0] == pytest.approx(expected)


# ---------------------------------------------------------------- geometry

def test_box_and_cylinder_are_closed_and_outward():
    box = box_mesh((0.1, 0.2, 0.3))
    assert box.is_watertight()
    assert box.volume() == pytest.approx(0.1 * 0.2 * 0.3)
    np.testing.assert_allclose(box.bounds(), [[-0.05, -0.1, 0], [0.05, 0.1, 0.3]])
    cyl = cylinder_mesh(0.05, 0.1, segments=24)
    assert cyl.is_watertight()
    polygon = 0.5 * 24 * 0.05 ** 2 * np.sin(2 * np.pi / 24)
    assert cyl.volume() == pytest.approx(polygon * 0.1)
    with pytest.raises(GeometryError, match="box size must be positive"):
        box_mesh((0.1, 0.0, 0.1))


def _random_view(rng: np.random.Generator, target=(0.0, 0.0, 0.03)) -> np.ndarray:
    return orbit_camera(np.asarray(target), rng.uniform(0.35, 0.9),
                        np.radians(rng.uniform(15, 80)), rng.uniform(-np.pi, np.pi))


SURFACES = {
    "generated sneaker": lambda: resolve_shoe("sneaker_000"),
    "generated high heel": lambda: resolve_shoe("high_heel_001"),
    "scan": lambda: load_shoe(SCAN),
    "box": lambda: as_shoe(box_mesh((0.25, 0.1, 0.1))),
    "icosphere": lambda: as_shoe(icosphere(0.06, 3)),
    "cavity": lambda: as_shoe(u_shape()),
}


@pytest.mark.parametrize("name", sorted(SURFACES))
def test_noise_free_depth_backprojects_onto_the_surface(name):
    shoe = SURFACES[name]()
    rng = np.random.default_rng(abs(hash(name)) % 1000)
    for _ in range(3):
        T_W_shoe = upright_pose(rng.uniform(-np.pi, np.pi), *rng.uniform(-0.05, 0.05, 2))
        scene = random_scene(shoe, rng, T_W_shoe=T_W_shoe)
        T_camera_W = _random_view(rng)
        frame = SceneRenderer(scene, CAMERA).render(T_camera_W, rng)
        rows, cols = np.nonzero(frame.mask)
        assert len(rows) > 500, "the shoe must be in view"
        pick = rng.choice(len(rows), size=min(300, len(rows)), replace=False)
        z = frame.depth_clean_m[rows[pick], cols[pick]]
        assert (z > 0).all()
        points_cam = CAMERA.backproject(np.stack([cols[pick], rows[pick]], 1), z)
        points_shoe = transform_points(invert(frame.T_camera_shoe), points_cam)
        dist = closest_distance(points_shoe, shoe.mesh, within=0.002)
        assert dist.max() < 0.002, f"{name}: a depth pixel lies {dist.max()} m off the mesh"
        # Exact up to float32 storage of depth, not merely within the 2 mm budget.
        assert np.median(dist) < 1e-5


@pytest.mark.parametrize("seed", range(4))
def test_depth_and_mask_match_a_brute_force_ray_caster(seed):
    rng = np.random.default_rng(seed)
    shoe = as_shoe(u_shape())
    T_W_shoe = upright_pose(rng.uniform(-np.pi, np.pi), 0.0, 0.0)
    distractors = (
        Distractor(open_box(), upright_pose(rng.uniform(-3, 3), 0.16, 0.05), GREY),
        Distractor(cylinder_mesh(0.03, 0.12, 20), upright_pose(0, -0.12, -0.12), GREY),
    )
    scene = grey_scene(shoe, T_W_shoe, distractors)
    T_camera_W = _random_view(rng, target=(0.0, 0.0, 0.02))
    frame = SceneRenderer(scene, CAMERA).render(T_camera_W, rng)
    # Half the samples inside the shoe's image, half anywhere.
    rows, cols = np.nonzero(frame.mask)
    inside = rng.choice(len(rows), 200)
    anywhere = np.stack([rng.integers(0, CAMERA.height, 200), rng.integers(0, CAMERA.width, 200)])
    pixels = np.concatenate([np.stack([rows[inside], cols[inside]], 1), anywhere.T])
    objects = [(shoe.mesh, T_W_shoe)] + [(d.mesh, d.T_W_object) for d in distractors]
    triangles = [transform_points(T_camera_W @ T, mesh.vertices)[mesh.faces]
                 for mesh, T in objects]
    depth_ref, which = ray_cast(triangles, pixels, CAMERA, T_camera_W,
                                (scene.table_size_m[0] / 2, scene.table_size_m[1] / 2))
    depth = frame.depth_clean_m[pixels[:, 0], pixels[:, 1]]
    mask = frame.mask[pixels[:, 0], pixels[:, 1]]
    # Pixel centres exactly on a shared edge may go to either face; allow one such sample.
    mismatched = (mask != (which == 0)) | ~np.isclose(depth, depth_ref, rtol=1e-5, atol=1e-6)
    assert mismatched.sum() <= 1, pixels[mismatched]
    assert (which == 1).any() or (which == 2).any() or seed > 0


def test_the_inside_of_an_open_mesh_is_drawn():
    # Looking down into a topless box held 2 cm above the table: the floor inside is visible
    # (its inner side is a back face), so the pixel at the box centre sees the floor.
    shoe = as_shoe(open_box())
    T_camera_W = look_at([0, 0, 0.5], [0, 0, 0], up_W=[0, 1, 0])
    lifted = make_transform(np.eye(3), [0, 0, 0.02])
    frame = render(grey_scene(shoe, lifted), CAMERA, T_camera_W, np.random.default_rng(0))
    centre = frame.depth_clean_m[240, 321]
    assert centre == pytest.approx(0.48, abs=1e-6)
    assert frame.mask[240, 321]
    # The floor's outward normal points down, away from the camera; the shading flips it.
    assert frame.cos_incidence[240, 321] == pytest.approx(1.0, abs=1e-3)


def test_table_pixels_lie_on_the_table_plane():
    rng = np.random.default_rng(4)
    scene = random_scene(resolve_shoe("pump_000"), rng, distractors=2)
    T_camera_W = _random_view(rng)
    frame = SceneRenderer(scene, CAMERA).render(T_camera_W, rng)
    points, _ = CAMERA.depth_to_points(frame.depth_clean_m)
    points_W = transform_points(invert(T_camera_W), points)
    on_table = np.abs(points_W[:, 2]) < 1e-6
    above = points_W[:, 2] > 1e-6
    assert on_table.mean() > 0.5
    assert (on_table | above).all(), "nothing may be seen below the table"


def test_frame_types_shapes_and_pose():
    rng = np.random.default_rng(0)
    shoe = resolve_shoe("oxford_000")
    T_W_shoe = upright_pose(0.4, 0.03, -0.02)
    scene = random_scene(shoe, rng, T_W_shoe=T_W_shoe)
    T_camera_W = _random_view(rng)
    frame = render(scene, CAMERA, T_camera_W, rng)
    assert frame.color.shape == (480, 640, 3) and frame.color.dtype == np.uint8
    assert frame.gray.shape == (480, 640) and frame.gray.dtype == np.uint8
    assert frame.depth_m.dtype == np.float32 and frame.depth_clean_m.dtype == np.float32
    assert frame.mask.dtype == bool
    np.testing.assert_allclose(frame.T_camera_shoe, T_camera_W @ T_W_shoe)
    np.testing.assert_array_equal(frame.depth_m, frame.depth_clean_m)
    # gray is the standard luma of colour.
    luma = cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY).astype(int)
    assert np.abs(luma - frame.gray.astype(int)).max() <= 1


def test_shoe_pose_override_equals_a_scene_with_that_pose():
    rng = np.random.default_rng(1)
    shoe = resolve_shoe("loafer_000")
    scene = random_scene(shoe, rng, T_W_shoe=upright_pose(0.0))
    T_camera_W = _random_view(rng)
    moved = upright_pose(1.1, 0.04, 0.02)
    a = SceneRenderer(scene, CAMERA).render(T_camera_W, rng, T_W_shoe=moved)
    rebuilt = Scene(shoe=shoe, T_W_shoe=moved, material=scene.material, table=scene.table,
                    lighting=scene.lighting)
    b = SceneRenderer(rebuilt, CAMERA).render(T_camera_W, rng)
    np.testing.assert_array_equal(a.color, b.color)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(a.T_camera_shoe, b.T_camera_shoe)


def test_threaded_shading_gives_the_same_frame():
    rng = np.random.default_rng(8)
    scene = random_scene(resolve_shoe("sneaker_002"), rng, distractors=2)
    T_camera_W = _random_view(rng)
    frames = [SceneRenderer(scene, CAMERA, threads=t).render(T_camera_W, np.random.default_rng(0),
                                                              noise=_noise())
              for t in (1, 3)]
    for field in ("color", "gray", "depth_m", "depth_clean_m", "mask", "cos_incidence"):
        np.testing.assert_array_equal(getattr(frames[0], field), getattr(frames[1], field))
    with pytest.raises(RenderError, match="threads must be >= 1, got 0"):
        SceneRenderer(scene, CAMERA, threads=0)


def test_same_seed_gives_the_same_frame():
    shoe = resolve_shoe("boot_000")
    frames = []
    for _ in range(2):
        rng = np.random.default_rng(9)
        scene = random_scene(shoe, rng, distractors=1)
        frames.append(render(scene, CAMERA, _random_view(rng), rng,
                             noise=_noise()))
    for field in ("color", "depth_m", "mask"):
        np.testing.assert_array_equal(getattr(frames[0], field), getattr(frames[1], field))


def test_noise_is_applied_only_to_depth_m():
    rng = np.random.default_rng(2)
    scene = random_scene(resolve_shoe("sneaker_001"), rng)
    T_camera_W = _random_view(rng)
    renderer = SceneRenderer(scene, CAMERA)
    clean = renderer.render(T_camera_W, np.random.default_rng(0))
    noisy = renderer.render(T_camera_W, np.random.default_rng(0), noise=_noise())
    np.testing.assert_array_equal(clean.depth_clean_m, noisy.depth_clean_m)
    np.testing.assert_array_equal(clean.color, noisy.color)
    valid = noisy.depth_m > 0
    assert 0.8 < valid.mean() < 1.0
    assert np.abs(noisy.depth_m[valid] - noisy.depth_clean_m[valid]).max() < 0.05


# ---------------------------------------------------------------- shading and materials

def test_lambert_shading_of_the_table_follows_the_light_angle():
    # Camera straight above a flat, untextured, matte table: brightness ∝ ambient + diffuse·cos.
    shoe = as_shoe(box_mesh((0.02, 0.02, 0.02)))
    T_camera_W = look_at([0, 0, 0.8], [0, 0, 0], up_W=[0, 1, 0])
    means = {}
    for elevation in (90, 30):
        e = np.radians(elevation)
        light = Lighting(direction=(np.cos(e), 0, np.sin(e)), ambient=0.2, diffuse=0.6)
        frame = render(grey_scene(shoe, upright_pose(0, 0.3, 0.3), lighting=light), CAMERA,
                       T_camera_W, np.random.default_rng(0))
        means[elevation] = frame.gray[~frame.mask].astype(float).mean()
    assert means[90] == pytest.approx(255 * 0.5 * (0.2 + 0.6), abs=1)
    assert means[90] / means[30] == pytest.approx((0.2 + 0.6) / (0.2 + 0.6 * 0.5), rel=0.02)


@pytest.mark.parametrize("family", [*GENERATED_FAMILIES])
def test_generated_shoes_are_textured_and_coloured_by_family(family):
    rng = np.random.default_rng(len(family))
    shoe = resolve_shoe(f"{family}_000")
    scene = random_scene(shoe, rng, T_W_shoe=upright_pose(0.5))
    frame = render(scene, CAMERA, _random_view(rng), rng)
    assert frame.mask.sum() > 2000
    # Texture and shading: the shoe's grayscale is not flat.
    assert frame.gray[frame.mask].std() > 3
    uppers = PALETTES[family][0]
    albedo = np.asarray(scene.material.base_rgb)
    assert min(np.abs(albedo - np.asarray(u)).max() for u in uppers) < 0.25


def test_shoe_material_is_seeded_and_valid_for_every_family():
    for family in PALETTES:
        a = shoe_material(family, np.random.default_rng(3))
        b = shoe_material(family, np.random.default_rng(3))
        assert a == b
        assert all(0 <= c <= 1 for c in a.base_rgb + a.sole_rgb)
    with pytest.raises(ConfigError, match="no material palette for shoe family 'clog'"):
        shoe_material("clog", np.random.default_rng(0))


def test_sole_band_takes_the_sole_colour():
    material = Material((0.9, 0.1, 0.1), (0.1, 0.1, 0.9), sole_height_m=0.02,
                        texture_amplitude=0.0, grain=0.0)
    albedo = material.face_albedo(box_mesh((0.2, 0.1, 0.1)))
    bottom = box_mesh((0.2, 0.1, 0.1)).triangles.mean(axis=1)[:, 2] < 0.02
    np.testing.assert_allclose(albedo[bottom], [[0.1, 0.1, 0.9]] * bottom.sum(), atol=1e-6)
    np.testing.assert_allclose(albedo[~bottom], [[0.9, 0.1, 0.1]] * (~bottom).sum(), atol=1e-6)


@pytest.mark.parametrize("kind", ["wood", "cloth"])
def test_table_textures_are_seeded_and_not_flat(kind):
    material = table_material(np.random.default_rng(5), kind)
    a = material.texture((0.4, 0.3), 0.002)
    b = material.texture((0.4, 0.3), 0.002)
    assert a.shape == (150, 200, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert a.astype(float).mean(axis=2).std() > 5


def test_material_errors_name_the_field():
    with pytest.raises(ConfigError, match="base_rgb must be 3 values in"):
        Material((1.2, 0, 0), (0, 0, 0))
    with pytest.raises(ConfigError, match="shininess must be in"):
        Material((0.5, 0.5, 0.5), (0, 0, 0), shininess=0.0)
    with pytest.raises(ConfigError, match="kind must be one of"):
        TableMaterial("marble", (0.5, 0.5, 0.5))


# ---------------------------------------------------------------- poses, scenes and errors

def test_look_at_and_orbit_aim_the_optical_axis_at_the_target():
    rng = np.random.default_rng(0)
    for _ in range(20):
        target = rng.uniform(-0.2, 0.2, 3)
        distance, elevation, azimuth = rng.uniform(0.3, 1.2), rng.uniform(0.1, 1.5), \
            rng.uniform(-np.pi, np.pi)
        T_camera_W = orbit_camera(target, distance, elevation, azimuth)
        uv, z = CAMERA.project(transform_points(T_camera_W, target[None]))
        np.testing.assert_allclose(uv[0], [CAMERA.cx, CAMERA.cy], atol=1e-6)
        assert z[0] == pytest.approx(distance)
        eye = invert(T_camera_W)[:3, 3]
        assert np.arcsin((eye - target)[2] / distance) == pytest.approx(elevation)
        # Image "down" (+y) points downwards in the world: the horizon is level.
        down_W = invert(T_camera_W)[:3, 1]
        assert down_W[2] < 0 and abs(np.cross(invert(T_camera_W)[:3, 0], [0, 0, 1])[2]) < 1e-9


def test_random_distractors_keep_clear_of_the_shoe():
    rng = np.random.default_rng(3)
    for _ in range(5):
        distractors = random_distractors(rng, 4, np.array([0.05, 0.0]), 0.18)
        assert len(distractors) == 4
        for d in distractors:
            assert d.mesh.is_watertight()
            assert np.linalg.norm(d.T_W_object[:2, 3] - [0.05, 0]) > 0.18
    with pytest.raises(RenderError, match="could not place 3 distractors"):
        random_distractors(rng, 3, np.zeros(2), 2.0)


def test_camera_below_the_table_is_rejected():
    scene = grey_scene(as_shoe(box_mesh((0.1, 0.1, 0.1))))
    T_camera_W = look_at([0.0, -0.5, -0.3], [0, 0, 0])
    with pytest.raises(RenderError, match=r"camera is at height -0.300 m; it must be above"):
        render(scene, CAMERA, T_camera_W, np.random.default_rng(0))


def test_non_rigid_poses_are_rejected():
    shoe = as_shoe(box_mesh((0.1, 0.1, 0.1)))
    with pytest.raises(GeometryError, match="T_W_shoe is not a rigid transform"):
        grey_scene(shoe, np.diag([2.0, 1, 1, 1]))
    scene = grey_scene(shoe)
    with pytest.raises(GeometryError, match="T_camera_W must be a finite 4x4"):
        render(scene, CAMERA, np.eye(3), np.random.default_rng(0))
    tilted = make_transform(rot_x(0.3) @ rot_z(0.2), [0, 0, 0])
    assert grey_scene(shoe, tilted).T_W_shoe.shape == (4, 4)


# ---------------------------------------------------------------- the CLI verb

def test_render_verb_writes_the_images_and_figures(tmp_path, capsys):
    out = tmp_path / "frame"
    code = main(["render", "--shoe", "pump_000", "--yaw", "30", "--x", "0.05", "--seed", "3",
                 "--out", str(out), "--json"])
    assert code == 0
    figures = json.loads(capsys.readouterr().out)
    color = cv2.imread(str(out / "color.png"), cv2.IMREAD_UNCHANGED)
    gray = cv2.imread(str(out / "gray.png"), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(out / "depth.png"), cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(str(out / "mask.png"), cv2.IMREAD_UNCHANGED)
    assert color.shape == (480, 640, 3) and gray.shape == (480, 640)
    assert depth.dtype == np.uint16 and set(np.unique(mask)) <= {0, 255}
    assert figures["mask_pixels"] == int((mask == 255).sum()) > 1000
    shoe_mm = depth[(mask == 255) & (depth > 0)]
    assert figures["shoe_depth_m"][0] == pytest.approx(shoe_mm.min() / 1000, abs=1e-6)
    # The default camera is 0.6 m from the table origin: the shoe is about that far.
    assert 0.4 < np.median(shoe_mm) / 1000 < 0.7
    T = np.asarray(figures["T_camera_shoe"])
    assert T.shape == (4, 4)
    assert set(figures["paths"]) == {"color", "gray", "depth", "mask"}


def test_render_verb_reports_a_shoe_out_of_view(tmp_path, capsys):
    code = main(["render", "--shoe", "pump_000", "--x", "0.7", "--y", "0.5",
                 "--out", str(tmp_path)])
    assert code == 2
    assert "is not in view" in capsys.readouterr().err


def _noise():
    from ptpnet_core.depth_model import DepthNoiseModel

    return DepthNoiseModel.from_yaml()
