"""The hook: its frame E (catch point, finger, shaft, mount), collision spheres that cover the rod
within the documented gap, a closed surface mesh, and named configuration errors."""

import math

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError
from ptpnet_core.hook import BEND, FINGER, PARTS, SHAFT, Hook, load_hook
from ptpnet_core.paths import config_dir


def random_hooks(n=12, seed=0):
    """Valid hooks of varied geometry (default mount)."""
    rng = np.random.default_rng(seed)
    hooks = []
    for _ in range(n):
        r = rng.uniform(0.002, 0.008)
        hooks.append(Hook(rod_radius_m=r, shaft_length_m=rng.uniform(0.05, 0.3),
                          bend_radius_m=r * rng.uniform(1.2, 5.0),
                          finger_length_m=rng.uniform(0.01, 0.08),
                          sphere_spacing_m=r / 2 * rng.uniform(0.3, 1.0), T_flange_E=np.eye(4)))
    return hooks


HOOKS = [load_hook(), *random_hooks()]


def true_surface_points(hook, per_ring=72, spacing=None):
    """(P, 3) points on the exact rod surface in E: circles of radius r about the centreline
    (rings every ``spacing`` along it) and the finger's hemispherical tip."""
    r = hook.rod_radius_m
    spacing = spacing or r / 20
    line = hook.centreline(spacing)
    tangents = np.gradient(line, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    n1 = np.array([0.0, 1.0, 0.0])
    n2 = np.cross(tangents, n1)
    ang = np.linspace(0, 2 * np.pi, per_ring, endpoint=False)
    rings = (line[:, None] + r * (np.cos(ang)[None, :, None] * n1
                                  + np.sin(ang)[None, :, None] * n2[:, None]))
    rng = np.random.default_rng(1)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 0] = np.abs(u[:, 0])
    tip = hook.finger_tip() + r * u
    return np.concatenate([rings.reshape(-1, 3), tip])


def nearest(points, refs):
    """Distance from each of (P, 3) points to the nearest of (Q, 3) refs, and its index."""
    return cKDTree(refs).query(points)


def distance_to_centreline(hook, points):
    return nearest(points, hook.centreline(hook.rod_radius_m / 200))[0]


def test_default_hook_has_the_documented_size():
    hook = load_hook()
    assert hook.rod_radius_m == pytest.approx(0.004)
    assert 0.15 <= hook.shaft_length_m <= 0.2
    assert 0.012 <= hook.bend_radius_m <= 0.015
    assert 0.04 <= hook.finger_length_m <= 0.05
    assert load_hook(config_dir() / "hook.yaml").rod_radius_m == hook.rod_radius_m


@pytest.mark.parametrize("hook", HOOKS)
def test_catch_point_is_on_the_inside_of_the_bend(hook):
    r, R = hook.rod_radius_m, hook.bend_radius_m
    c = hook.bend_centre()
    line = hook.centreline(r / 200)
    i = np.argmin(np.linalg.norm(line, axis=1))
    nearest = line[i]
    # The origin is on the rod surface ...
    assert np.linalg.norm(nearest) == pytest.approx(r, abs=1e-7)
    # ... next to the bend (its centreline point is on the bend's circle), halfway round ...
    assert np.linalg.norm(nearest - c) == pytest.approx(R, rel=1e-12)
    np.testing.assert_allclose((nearest - c) / R, [-1 / math.sqrt(2), 0, -1 / math.sqrt(2)],
                               atol=0.01)
    # ... and on its inside: between the centreline and the centre of curvature.
    assert np.linalg.norm(nearest) + np.linalg.norm(c) == pytest.approx(R, abs=1e-7)
    # So it sits in the crook: right of the shaft, above the finger.
    assert hook.shaft_top()[0] + r < 0 < hook.finger_tip()[0]
    assert hook.finger_tip()[2] + r < 0 < hook.shaft_top()[2]


@pytest.mark.parametrize("hook", HOOKS)
def test_finger_points_along_x_and_shaft_along_z(hook):
    centres, _ = hook.collision_spheres()
    parts = hook.part_of_sphere
    finger, shaft = centres[parts == FINGER], centres[parts == SHAFT]
    np.testing.assert_array_equal(hook.finger_points(), finger)
    assert np.all(np.diff(finger[:, 0]) > 0)
    np.testing.assert_allclose(finger[:, 1:], np.broadcast_to(finger[0, 1:], finger[:, 1:].shape))
    np.testing.assert_allclose(finger[-1], hook.finger_tip(), atol=1e-12)
    assert finger[-1, 0] - finger[0, 0] == pytest.approx(
        hook.finger_length_m - hook.finger_length_m / len(finger), rel=1e-9)
    assert np.all(np.diff(shaft[:, 2]) < 0)  # from the flange down to the bend
    np.testing.assert_allclose(shaft[:, [0, 1]], np.broadcast_to(shaft[0, [0, 1]],
                                                                 shaft[:, [0, 1]].shape))
    assert shaft[0, 2] - shaft[-1, 2] == pytest.approx(hook.shaft_length_m, rel=1e-12)
    bend = centres[parts == BEND]
    np.testing.assert_allclose(np.linalg.norm(bend - hook.bend_centre(), axis=1),
                               hook.bend_radius_m, rtol=1e-12)
    # Parts follow each other from the flange to the tip.
    assert np.all(np.diff(parts) >= 0) and set(parts.tolist()) == {SHAFT, BEND, FINGER}
    assert PARTS[SHAFT] == "shaft" and PARTS[BEND] == "bend" and PARTS[FINGER] == "finger"


def test_mount_puts_the_shaft_on_the_flange_z_axis():
    hook = load_hook()
    T = hook.T_flange_E
    assert se3.is_rotation(T[:3, :3], 1e-12)
    top = se3.transform_points(T, hook.shaft_top()[None])[0]
    np.testing.assert_allclose(top, 0.0, atol=1e-9)
    centres, _ = hook.collision_spheres()
    shaft = se3.transform_points(T, centres[hook.part_of_sphere == SHAFT])
    np.testing.assert_allclose(shaft[:, :2], 0.0, atol=1e-9)  # on the flange's z axis
    assert np.all(shaft[1:, 2] > 0)  # going out of the flange
    # The finger points along +x of E; E's z points back toward the flange.
    np.testing.assert_allclose(T[:3, :3] @ [0, 0, 1.0], [0, 0, -1.0], atol=1e-12)


@pytest.mark.parametrize("hook", HOOKS)
def test_spheres_cover_the_centreline(hook):
    centres, radius = hook.collision_spheres()
    assert radius == hook.rod_radius_m
    assert len(centres) == len(hook.part_of_sphere)
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    assert steps.max() <= hook.sphere_spacing_m + 1e-12 <= radius / 2 + 1e-12
    dense = hook.centreline(radius / 100)
    assert nearest(dense, centres)[0].max() <= hook.sphere_spacing_m / 2 + 1e-9
    np.testing.assert_array_equal(centres[0], hook.shaft_top())


@pytest.mark.parametrize("hook", HOOKS)
def test_sphere_union_covers_the_rod_within_the_documented_gap(hook):
    centres, radius = hook.collision_spheres()
    surface = true_surface_points(hook)
    outside = nearest(surface, centres)[0] - radius
    gap = hook.coverage_gap_m()
    assert outside.max() <= gap + 1e-9
    assert outside.max() >= 0.95 * gap  # the bound is tight, not just safe
    assert gap <= radius * 0.04  # spacing <= r/2 keeps the gap under 4 % of r


def test_default_gap_is_under_a_third_of_a_millimetre():
    assert load_hook().coverage_gap_m() < 0.0003


@pytest.mark.parametrize("hook", HOOKS)
def test_max_radius_bounds_every_rod_and_sphere_point(hook):
    reach = hook.max_radius_m()
    assert np.linalg.norm(true_surface_points(hook), axis=1).max() <= reach + 1e-12
    assert np.linalg.norm(hook.surface_mesh().vertices, axis=1).max() <= reach + 1e-12
    # Exact for the union of collision spheres, which is what collision checking moves.
    centres, radius = hook.collision_spheres()
    assert reach == pytest.approx(np.linalg.norm(centres, axis=1).max() + radius, abs=1e-12)


@pytest.mark.parametrize("hook", HOOKS)
def test_surface_mesh_is_closed_and_on_the_rod(hook):
    around = 24
    mesh = hook.surface_mesh(around=around)
    assert mesh.is_watertight()
    r, R = hook.rod_radius_m, hook.bend_radius_m
    length = hook.shaft_length_m + hook.finger_length_m + R * math.pi / 2
    polygon = around / (2 * math.pi) * math.sin(2 * math.pi / around)  # n-gon / circle area
    exact = math.pi * r * r * length + 2 / 3 * math.pi * r ** 3
    assert mesh.volume() == pytest.approx(exact * polygon, rel=0.02)
    assert (mesh.face_areas() > 0).all()
    # Every vertex is within r of the centreline, and all but the two cap centres at exactly r.
    d = distance_to_centreline(hook, mesh.vertices)
    assert d.max() <= r + 1e-7  # the sampled centreline cuts the bend's corners by ~1e-8
    assert np.sum(d < r - 1e-6) <= 2 + around * 6  # cap centre, pole and the tip's rings
    # Outward: every face normal points away from the centreline.
    tri = mesh.triangles
    centroid = tri.mean(axis=1)
    line = hook.centreline(r / 50)
    foot = line[nearest(centroid, line)[1]]
    assert (np.einsum("ij,ij->i", mesh.face_normals(), centroid - foot) >= -1e-12).all()


def test_centreline_includes_both_ends_and_rejects_bad_spacing():
    hook = load_hook()
    line = hook.centreline(0.01)
    np.testing.assert_array_equal(line[0], hook.shaft_top())
    np.testing.assert_array_equal(line[-1], hook.finger_tip())
    with pytest.raises(ConfigError, match="spacing must be a positive number, got 0"):
        hook.centreline(0.0)


def write_hook(tmp_path, **changes):
    data = yaml.safe_load((config_dir() / "hook.yaml").read_text())
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    path = tmp_path / "hook.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(("changes", "message"), [
    ({"rod_radius_m": None}, "missing: rod_radius_m"),
    ({"rod_radius_m": -0.004}, "rod_radius_m must be a positive finite number, got -0.004"),
    ({"rod_radius_m": "thick"}, "'rod_radius_m' must be a number, got 'thick'"),
    ({"shaft_length_m": 0}, "shaft_length_m must be a positive finite number, got 0"),
    ({"bend_radius_m": 0.003}, "bend_radius_m must exceed rod_radius_m"),
    ({"finger_length_m": True}, "'finger_length_m' must be a number, got True"),
    ({"sphere_spacing_m": 0.0025}, "sphere_spacing_m must be at most rod_radius_m / 2 = 0.002"),
    ({"colour": "red"}, "unknown hook field\\(s\\): colour"),
    ({"mount": {"xyz": [0, 0], "rpy": [0, 0, 0]}}, "'mount.xyz' must be a list of 3 finite"),
    ({"mount": {"xyz": [0, 0, 0]}}, "'mount' must be a mapping with keys xyz and rpy"),
    ({"mount": {"xyz": [0, 0, 0], "rpy": [0, float("nan"), 0]}},
     "'mount.rpy' must be a list of 3 finite numbers"),
])
def test_bad_hook_files_name_the_field(tmp_path, changes, message):
    path = write_hook(tmp_path, **changes)
    with pytest.raises(ConfigError, match=message) as info:
        load_hook(path)
    assert str(path) in str(info.value)


def test_missing_or_malformed_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read hook file"):
        load_hook(tmp_path / "none.yaml")
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping, got list"):
        load_hook(path)


def test_non_rigid_mount_is_rejected():
    with pytest.raises(ConfigError, match="T_flange_E must be a finite rigid 4x4"):
        Hook(0.004, 0.18, 0.013, 0.045, 0.002, np.diag([2.0, 1, 1, 1]))
