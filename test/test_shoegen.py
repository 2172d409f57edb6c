"""Procedural shoes: closed surfaces in S with a reachable cavity, deterministic per seed, and
families that differ where a hook must go."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from ptpnet_core import shoegen
from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.shoegen import (
    EXTENT_RANGE_M,
    FAMILIES,
    GOAL_ABOVE_INSOLE_M,
    N_POINTS,
    ShoeParams,
    family_ranges,
    make_shoe,
    sample_params,
    shoe_from_params,
)

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def shoes():
    """Every family at every seed in SEEDS, built once for the whole module."""
    return {(f, s): make_shoe(f, s) for f in FAMILIES for s in SEEDS}


ALL = [pytest.param(f, s, id=f"{f}_{s:03d}") for f in FAMILIES for s in SEEDS]
VARIED_SEEDS = (0, 1)


@pytest.fixture(scope="module")
def varied_shoes():
    """The varied training shoes (``make_shoe(..., varied=True)``) at VARIED_SEEDS."""
    return {(f, s): make_shoe(f, s, varied=True) for f in FAMILIES for s in VARIED_SEEDS}


VARIED = [pytest.param(f, s, id=f"{f}_v{s:03d}") for f in FAMILIES for s in VARIED_SEEDS]


# ----------------------------------------------------------------------------------------------
# Reference geometry written here, independent of the generator.


def _ray_hits(origins: np.ndarray, dirs: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Möller–Trumbore for M rays against F triangles at once.

    :returns: (M, F) ray parameter t of each hit (the hit is origin + t·dir), NaN for a miss.
    """
    v0, v1, v2 = tri[:, 0], tri[:, 1], tri[:, 2]
    e1 = v1 - v0
    e2 = v2 - v0
    pvec = np.cross(dirs[:, None, :], e2[None])
    det = np.einsum("fk,mfk->mf", e1, pvec)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = origins[:, None, :] - v0[None]
    u = np.einsum("mfk,mfk->mf", tvec, pvec) * inv
    qvec = np.cross(tvec, e1[None])
    v = np.einsum("mk,mfk->mf", dirs, qvec) * inv
    t = np.einsum("fk,mfk->mf", e2, qvec) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1)
    return np.where(hit, t, np.nan)


def _crossings(mesh, origins: np.ndarray, direction: np.ndarray) -> list[np.ndarray]:
    """For each of the (M, 3) origins, the ray parameters t of every crossing of the line
    origin + t·direction with the mesh. Only triangles whose bounding box, projected along the
    direction, contains the projected origin can be crossed: a cheap pre-filter per origin."""
    tri = mesh.triangles
    unit = direction / np.linalg.norm(direction)
    u = np.cross(unit, [0.0, 0.0, 1.0] if abs(unit[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(unit, u)
    pu, pw = tri @ u, tri @ w
    u_lo, u_hi, w_lo, w_hi = pu.min(axis=1), pu.max(axis=1), pw.min(axis=1), pw.max(axis=1)
    out = []
    for origin in origins:
        ou, ow = origin @ u, origin @ w
        near = np.flatnonzero((u_lo <= ou) & (u_hi >= ou) & (w_lo <= ow) & (w_hi >= ow))
        t = _ray_hits(origin[None], direction[None], tri[near])[0]
        out.append(t[~np.isnan(t)])
    return out


def _inside(mesh, points: np.ndarray) -> np.ndarray:
    """(M,) True where a point is inside the closed mesh, by the parity of ray crossings; three
    skew directions vote, so a ray grazing an edge cannot decide alone."""
    directions = np.array([[0.5773, 0.3217, 0.7505], [-0.2311, 0.9013, 0.3665],
                           [0.7071, -0.6124, -0.3535]])
    votes = np.zeros(len(points), dtype=int)
    for d in directions:
        votes += [int((t > 1e-12).sum()) % 2 for t in _crossings(mesh, points, d)]
    return votes >= 2


def _segment_hits(mesh, start: np.ndarray, end: np.ndarray) -> int:
    """Number of surface crossings on the segment from start to end (3,)."""
    start = np.asarray(start, dtype=float)
    t = _crossings(mesh, start[None], np.asarray(end, dtype=float) - start)[0]
    return int(((t >= 0) & (t <= 1)).sum())


def test_reference_geometry_on_a_cube():
    # Cube [0,1]^3 as 12 outward triangles: checks the helpers the other tests rely on.
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    cube = TriangleMesh(v, faces)
    assert cube.is_watertight() and cube.volume() == pytest.approx(1.0)
    pts = np.array([[0.5, 0.5, 0.5], [0.1, 0.9, 0.2], [1.5, 0.5, 0.5], [0.5, -0.1, 0.5]])
    np.testing.assert_array_equal(_inside(cube, pts), [True, True, False, False])
    assert _segment_hits(cube, np.array([0.3, 0.4, 2.0]), np.array([0.3, 0.4, 0.5])) == 1
    assert _segment_hits(cube, np.array([0.3, 0.4, 2.0]), np.array([0.3, 0.4, -1.0])) == 2
    assert _segment_hits(cube, np.array([0.3, 0.4, 2.0]), np.array([0.3, 0.4, 1.2])) == 0


# ----------------------------------------------------------------------------------------------
# Surface


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_closed_outward_surface_within_budget(shoes, family, seed):
    shoe = shoes[family, seed]
    mesh = shoe.mesh
    assert mesh.is_watertight()
    assert mesh.boundary_edge_count() == 0
    assert mesh.volume() > 50e-6  # at least 50 cm³ of material
    assert len(mesh.faces) < 40_000
    # Outward: a point pushed a little along a face normal is outside the solid, a point pushed
    # against it inside (a few faces in tight creases may see the other side of the crease).
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(mesh.faces), 60, replace=False)
    centres = mesh.triangles[idx].mean(axis=1)
    normals = mesh.face_normals()[idx]
    assert (~_inside(mesh, centres + 0.0003 * normals)).mean() > 0.95
    assert _inside(mesh, centres - 0.0003 * normals).mean() > 0.95


def test_mesh_matches_the_implicit_solid():
    # Grid nodes far from the surface must be inside the mesh exactly where the field says so.
    for family in FAMILIES:
        params = sample_params(family, np.random.default_rng(7))
        mesh, h = shoegen._extract_surface(params)
        field, origin = shoegen._solid_field(params, h)
        rng = np.random.default_rng(1)
        far = np.argwhere(np.abs(field) > 1.5 * h)
        inside_nodes = far[field[tuple(far.T)] > 0]
        outside_nodes = far[field[tuple(far.T)] < 0]
        pick = np.concatenate([inside_nodes[rng.choice(len(inside_nodes), 60)],
                               outside_nodes[rng.choice(len(outside_nodes), 60)]])
        expected = field[tuple(pick.T)] > 0
        np.testing.assert_array_equal(_inside(mesh, origin + pick * h), expected,
                                      err_msg=family)


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_extent_in_documented_ranges(shoes, family, seed):
    shoe = shoes[family, seed]
    ext = shoe.extent()
    for axis, (lo, hi) in enumerate(EXTENT_RANGE_M[family]):
        assert lo <= ext[axis] <= hi, (axis, ext)
    assert 0.22 <= ext[0] <= 0.32
    h = shoe.params["voxel_m"]
    assert ext[0] == pytest.approx(shoe.params["length_m"], abs=h)
    assert ext[1] == pytest.approx(shoe.params["width_m"], abs=h)


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_sits_on_the_ground_with_the_footprint_centred(shoes, family, seed):
    shoe = shoes[family, seed]
    lo, hi = shoe.mesh.bounds()
    assert lo[2] == 0.0
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-12)
    v = shoe.mesh.vertices
    length = hi[0] - lo[0]
    on_ground = v[v[:, 2] < 0.002]
    # Both the heel end and the forefoot touch the ground ...
    assert on_ground[:, 0].min() < lo[0] + 0.25 * length
    assert on_ground[:, 0].max() > lo[0] + 0.6 * length
    waist = on_ground[(on_ground[:, 0] > lo[0] + 0.3 * length)
                      & (on_ground[:, 0] < lo[0] + 0.5 * length)]
    if family == "high_heel":
        # ... but a high heel stands on its tip and the ball, with the arch in the air, and
        # its tip is small.
        assert len(waist) == 0
        heel_tip = on_ground[on_ground[:, 0] < lo[0] + 0.25 * length]
        assert np.ptp(heel_tip[:, 1]) < 0.015
    elif family != "pump":
        assert len(waist) > 0


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_point_cloud_on_the_surface(shoes, family, seed):
    shoe = shoes[family, seed]
    assert shoe.points.shape == (N_POINTS, 3)
    # Every point lies on a face, so within a voxel diagonal of one of the mesh's vertices.
    dist, _ = cKDTree(shoe.mesh.vertices).query(shoe.points)
    assert dist.max() < np.sqrt(3) * shoe.params["voxel_m"]
    # Spread over the whole shoe, from the ground to the top.
    lo, hi = shoe.mesh.bounds()
    np.testing.assert_allclose(shoe.points.min(axis=0), lo, atol=0.004)
    np.testing.assert_allclose(shoe.points.max(axis=0), hi, atol=0.004)


# ----------------------------------------------------------------------------------------------
# Goal and opening


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_goal_in_the_cavity_above_the_insole(shoes, family, seed):
    shoe = shoes[family, seed]
    p = shoe.params
    g = shoe.goal.position
    assert g[2] == pytest.approx(p["insole_z_m"] + GOAL_ABOVE_INSOLE_M)
    assert p["opening_x_min_m"] < g[0] < p["opening_x_max_m"]
    assert abs(g[1]) < 1e-4
    below_insole = g - [0.0, 0.0, GOAL_ABOVE_INSOLE_M + 0.45 * p["sole_thickness_m"]]
    above_sole = g - [0.0, 0.0, GOAL_ABOVE_INSOLE_M - 0.004]
    assert _inside(shoe.mesh, np.stack([g, below_insole, above_sole])).tolist() == [
        False, True, False]


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_opening_reachable_from_above(shoes, family, seed):
    shoe = shoes[family, seed]
    p = shoe.params
    g = shoe.goal.position
    top = p["collar_z_max_m"] + 0.05
    # Straight down through the goal to the insole: nothing in the way; a little further: the
    # insole itself.
    assert _segment_hits(shoe.mesh, np.array([g[0], g[1], top]),
                         np.array([g[0], g[1], p["insole_z_m"] + 0.003])) == 0
    assert _segment_hits(shoe.mesh, np.array([g[0], g[1], top]),
                         np.array([g[0], g[1], p["insole_z_m"] - 0.003])) == 1
    # The opening is a hole of substance, not a pinhole: probes around the goal are free too.
    dx = 0.3 * (p["opening_x_max_m"] - p["opening_x_min_m"]) / 2
    dy = 0.3 * p["opening_half_width_m"]
    for ox, oy in ((dx, 0.0), (-dx, 0.0), (0.0, dy), (0.0, -dy)):
        x, y = g[0] + ox, g[1] + oy
        assert _segment_hits(shoe.mesh, np.array([x, y, top]), np.array([x, y, g[2]])) == 0


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_cavity_runs_toward_the_toe(shoes, family, seed):
    # From the goal along the finger the cavity is free for 3 cm toward the toe, and a probe
    # along it meets the shoe further on (the vamp or toe box closes the cavity in front).
    shoe = shoes[family, seed]
    g = shoe.goal.position
    finger = shoe.goal.finger_direction
    assert _segment_hits(shoe.mesh, g, g + 0.03 * finger) == 0
    assert _segment_hits(shoe.mesh, g, g + 0.5 * finger) >= 1
    # Level (+x) except where the insole falls steeply under the finger (only a high heel's
    # arch does), then down along it, never up.
    if family == "high_heel":
        assert finger[0] > 0.7 and finger[1] == 0.0 and finger[2] <= 0.0
    else:
        np.testing.assert_array_equal(finger, [1.0, 0.0, 0.0])


@pytest.mark.parametrize(("family", "seed"), ALL)
def test_params_are_plain_yaml_data(shoes, family, seed):
    shoe = shoes[family, seed]
    p = shoe.params
    for key in ("opening_x_min_m", "opening_x_max_m", "insole_z_m", "collar_z_m", "seed"):
        assert key in p
    assert all(type(v) in (float, int, str, bool) for v in p.values()), p
    assert yaml.safe_load(yaml.safe_dump(p)) == p
    assert p["collar_z_min_m"] <= p["collar_z_m"] <= p["collar_z_max_m"]
    assert p["opening_x_min_m"] < p["opening_x_max_m"]
    assert p["insole_z_m"] < p["collar_z_max_m"]


# ----------------------------------------------------------------------------------------------
# Seeds and families


def test_same_seed_same_shoe_and_name(shoes):
    again = make_shoe("sneaker", 1)
    first = shoes["sneaker", 1]
    assert again.name == first.name == "sneaker_001"
    np.testing.assert_array_equal(again.mesh.vertices, first.mesh.vertices)
    np.testing.assert_array_equal(again.mesh.faces, first.mesh.faces)
    np.testing.assert_array_equal(again.points, first.points)
    np.testing.assert_array_equal(again.goal.position, first.goal.position)
    assert again.params == first.params
    assert make_shoe("boot", 7).name == "boot_007"


def test_different_seeds_and_families_give_distinct_shoes(shoes):
    keys = list(shoes)
    for a, b in itertools.combinations(keys, 2):
        pa = shoes[a].params
        pb = shoes[b].params
        assert pa["length_m"] != pb["length_m"], (a, b)
        assert not np.array_equal(shoes[a].goal.position, shoes[b].goal.position), (a, b)


def test_sampled_params_stay_in_family_ranges():
    for family in FAMILIES:
        ranges = family_ranges(family)
        rng = np.random.default_rng(3)
        for _ in range(50):
            p = sample_params(family, rng)
            for f in dataclasses.fields(ShoeParams):
                value = getattr(p, f.name)
                if f.name == "heel_style":
                    assert value == {"high_heel": "stiletto", "pump": "block"}.get(family,
                                                                                   "flat")
                elif f.name == "width_m":
                    lo, hi = ranges["width_to_length"]
                    assert lo * p.length_m - 1e-12 <= value <= hi * p.length_m + 1e-12
                else:
                    lo, hi = ranges[f.name]
                    assert lo <= value <= hi, (family, f.name, value)


def _features(shoe) -> dict[str, float]:
    p = shoe.params
    lo, hi = shoe.mesh.bounds()
    return {
        "rim_above_insole_m": p["collar_z_m"] - p["insole_z_m"],
        "opening_length_frac": (p["opening_x_max_m"] - p["opening_x_min_m"]) / (hi[0] - lo[0]),
        "goal_x_frac": (shoe.goal.position[0] - lo[0]) / (hi[0] - lo[0]),
        "opening_back_frac": (p["opening_x_min_m"] - lo[0]) / (hi[0] - lo[0]),
        "opening_half_width_m": p["opening_half_width_m"],
        "goal_z_m": shoe.goal.position[2],
        "rim_z_m": p["collar_z_m"],
    }


def test_families_differ_where_the_hook_goes(shoes):
    feats = {f: [_features(shoes[f, s]) for s in SEEDS] for f in FAMILIES}

    def span(family, key):
        values = [x[key] for x in feats[family]]
        return min(values), max(values)

    # Rim height above the insole: boot shaft >> padded sneaker collar >> low-cut pump.
    assert span("boot", "rim_above_insole_m")[0] > span("sneaker", "rim_above_insole_m")[1] + 0.05
    assert span("sneaker", "rim_above_insole_m")[0] > span("pump", "rim_above_insole_m")[1] + 0.02
    # The pump's opening reaches back to the heel counter; the sneaker's, behind a padded
    # collar, is set forward of it.
    assert span("pump", "opening_back_frac")[1] + 0.03 < span("sneaker", "opening_back_frac")[0]
    # A high heel's goal sits high over its arched sole, far above a pump's.
    assert span("high_heel", "goal_z_m")[0] > span("pump", "goal_z_m")[1] + 0.01
    # Every pair of families is told apart by at least one of the features over these seeds.
    for a, b in itertools.combinations(FAMILIES, 2):
        separated = [k for k in feats[a][0]
                     if span(a, k)[0] > span(b, k)[1] or span(b, k)[0] > span(a, k)[1]]
        assert separated, (a, b)


# ----------------------------------------------------------------------------------------------
# Bad input


def test_unknown_family_is_named():
    with pytest.raises(ConfigError, match=r"unknown shoe family 'clog'.*oxford, high_heel"):
        make_shoe("clog", 0)
    with pytest.raises(ConfigError, match="'clog'"):
        sample_params("clog", np.random.default_rng(0))


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_bad_seed_is_named(seed):
    with pytest.raises(ConfigError, match="seed must be a non-negative integer"):
        make_shoe("pump", seed)


def test_out_of_range_param_names_the_field():
    good = sample_params("oxford", np.random.default_rng(0))
    with pytest.raises(ConfigError, match=r"ShoeParams.length_m must be a number in "
                                          r"\[0.22, 0.32\], got 0.5"):
        dataclasses.replace(good, length_m=0.5)
    with pytest.raises(ConfigError, match=r"ShoeParams\.heel_style must be one of"):
        dataclasses.replace(good, heel_style="wedge")
    with pytest.raises(ConfigError, match="must be 0 for a flat heel"):
        dataclasses.replace(good, heel_top_radius_m=0.01)
    with pytest.raises(ConfigError, match="opening_x1_frac"):
        dataclasses.replace(good, opening_x0_frac=0.2, opening_x1_frac=0.3)
    heel = sample_params("high_heel", np.random.default_rng(0))
    with pytest.raises(ConfigError, match="heel_tip_radius_m must be in"):
        dataclasses.replace(heel, heel_tip_radius_m=heel.heel_top_radius_m + 0.001)
    with pytest.raises(PtpnetError, match="params must be ShoeParams, got dict"):
        shoe_from_params("oxford", dataclasses.asdict(good), "x")


def test_shoe_from_params_rebuilds_a_sampled_shoe(shoes):
    # The stored params (less the measured figures) rebuild the same surface.
    shoe = shoes["loafer", 2]
    names = {f.name for f in dataclasses.fields(ShoeParams)}
    params = ShoeParams(**{k: v for k, v in shoe.params.items() if k in names})
    rebuilt = shoe_from_params("loafer", params, "copy")
    np.testing.assert_array_equal(rebuilt.mesh.vertices, shoe.mesh.vertices)
    np.testing.assert_array_equal(rebuilt.goal.position, shoe.goal.position)
    assert rebuilt.name == "copy" and rebuilt.family == "loafer"


# ----------------------------------------------------------------------------------------------
# Varied shoes: the family's outline, the opening and insole drawn from wider ranges


@pytest.mark.parametrize(("family", "seed"), VARIED)
def test_varied_shoe_is_a_pickable_shoe(varied_shoes, family, seed):
    # What makes a shoe a training shoe holds for the varied ones too: a closed surface, the
    # goal in the cavity above the insole under an opening the hook can go down through.
    shoe = varied_shoes[family, seed]
    assert shoe.name == f"{family}_v{seed:03d}" and shoe.params["varied"] is True
    assert shoe.mesh.is_watertight() and shoe.mesh.volume() > 50e-6
    p = shoe.params
    g = shoe.goal.position
    assert g[2] == pytest.approx(p["insole_z_m"] + GOAL_ABOVE_INSOLE_M)
    assert p["opening_x_min_m"] < g[0] < p["opening_x_max_m"]
    top = p["collar_z_max_m"] + 0.05
    assert _segment_hits(shoe.mesh, np.array([g[0], g[1], top]),
                         np.array([g[0], g[1], p["insole_z_m"] + 0.003])) == 0
    assert _segment_hits(shoe.mesh, g, g + 0.03 * shoe.goal.finger_direction) == 0
    assert _inside(shoe.mesh, (g - [0.0, 0.0, GOAL_ABOVE_INSOLE_M + 0.004])[None])[0]


def test_varied_shoes_move_the_goal_where_the_families_do_not():
    # The point of a varied shoe: its goal's place behind the heel and its height no longer
    # follow from the family. Over 12 seeds each, the varied shoes of a family spread the goal
    # along the shoe and in height at least twice as far as the plain ones.
    def goal_offsets(shoe):
        lo, _ = shoe.mesh.bounds()
        return shoe.goal.position[0] - lo[0], shoe.goal.position[2]

    for family in ("sneaker", "pump", "boot"):
        plain = np.array([goal_offsets(make_shoe(family, s)) for s in range(12)])
        varied = np.array([goal_offsets(make_shoe(family, s, varied=True)) for s in range(12)])
        spread_plain = np.ptp(plain, axis=0)
        spread_varied = np.ptp(varied, axis=0)
        assert np.all(spread_varied > 2 * spread_plain), (family, spread_plain, spread_varied)


def test_varied_and_plain_shoes_are_distinct_and_reproducible(shoes, varied_shoes):
    again = make_shoe("pump", 1, varied=True)
    first = varied_shoes["pump", 1]
    np.testing.assert_array_equal(again.mesh.vertices, first.mesh.vertices)
    assert again.params == first.params
    # A plain shoe is not changed by the varied one of its seed existing, and differs from it.
    plain = shoes["pump", 1]
    assert plain.name == "pump_001" and plain.params["varied"] is False
    assert plain.params["length_m"] != first.params["length_m"]


def test_varied_names_resolve_through_the_catalogue():
    from ptpnet_core.catalog import generated_name, parse_generated_name, resolve_shoe

    assert generated_name("boot", 4, varied=True) == "boot_v004"
    assert parse_generated_name("boot_v004") == ("boot", 4, True)
    assert parse_generated_name("boot_004") == ("boot", 4, False)
    assert parse_generated_name("boot_x004") is None
    shoe = resolve_shoe("loafer_v002")
    np.testing.assert_array_equal(shoe.mesh.vertices,
                                  make_shoe("loafer", 2, varied=True).mesh.vertices)
