"""The shoe-model folder: round trips, unit handling, the real scans, and every broken folder
with the message it must give."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from ptpnet_core.errors import ShoeFormatError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.mesh_io import read_mesh, write_mesh, write_points
from ptpnet_core.shoe import Shoe, ShoeGoal
from ptpnet_core.shoe_io import (
    SAMPLED_POINT_COUNT,
    list_shoe_folders,
    load_shoe,
    point_seed,
    save_shoe,
)

SHOES = Path(__file__).resolve().parents[2] / "shared" / "shoes"
SCANS = {"11pro_SL_TRX_FG": (12175, 20706), "adizero_F50_TRX_FG_LEA": (13650, 23144)}

_UNIT_CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                       [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
_CUBE_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                        [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])


def box_mesh(size=(0.28, 0.10, 0.12), z0: float = 0.0) -> TriangleMesh:
    """A closed box of ``size`` metres centred on x and y, standing on z = z0."""
    size = np.asarray(size, dtype=float)
    return TriangleMesh((_UNIT_CUBE - [0.5, 0.5, 0]) * size + [0, 0, z0], _CUBE_FACES)


def random_shoe(seed: int, params: dict | None = None) -> Shoe:
    rng = np.random.default_rng(seed)
    size = rng.uniform([0.2, 0.07, 0.06], [0.32, 0.12, 0.15])
    mesh = box_mesh(size)
    goal = ShoeGoal(rng.uniform(-0.4, 0.4, 3) * size + [0, 0, 0.5 * size[2]],
                    rng.normal(size=3))
    return Shoe(name=f"box_{seed:03d}", family="oxford", mesh=mesh,
                points=mesh.sample_points(300, rng), goal=goal, source="test",
                licence="CC0", notes=f"seed {seed}", params={} if params is None else params)


def write_folder(folder: Path, *, mesh: TriangleMesh | None = None, mesh_name: str = "mesh.ply",
                 **fields) -> Path:
    """A shoe folder written by hand: the given yaml fields over valid defaults; a field set
    to None is left out."""
    folder.mkdir(parents=True, exist_ok=True)
    document = {"name": folder.name, "family": "scan", "units": "m",
                "extent_m": [0.28, 0.10, 0.12],
                "goal": {"position": [-0.05, 0.0, 0.06], "finger_direction": [1.0, 0.0, 0.0]}}
    document.update(fields)
    document = {k: v for k, v in document.items() if v is not None}
    (folder / "shoe.yaml").write_text(yaml.safe_dump(document))
    write_mesh(folder / mesh_name, box_mesh() if mesh is None else mesh)
    return folder


def expect_error(folder: Path, *phrases: str) -> str:
    with pytest.raises(ShoeFormatError) as info:
        load_shoe(folder)
    message = str(info.value)
    for phrase in phrases:
        assert phrase in message, message
    return message


# ---------------------------------------------------------------------------------------------
# Round trips and the real scans


@pytest.mark.parametrize("seed", range(5))
def test_save_then_load_round_trip(tmp_path, seed):
    params = {"length_m": 0.2 + seed / 100, "seed": seed, "style": "derby", "closed": True,
              "laces": [1, 2, 3], "sole": {"thickness_m": 0.01, "layers": [0.004, 0.006]},
              "numpy_float": np.float64(0.125), "numpy_array": np.arange(3)}
    shoe = random_shoe(seed, params)
    folder = save_shoe(shoe, tmp_path / shoe.name)
    assert folder == tmp_path / shoe.name
    assert sorted(p.name for p in folder.iterdir()) == ["mesh.ply", "points.ply", "shoe.yaml"]
    back = load_shoe(folder)
    np.testing.assert_array_equal(back.mesh.vertices, shoe.mesh.vertices)
    np.testing.assert_array_equal(back.mesh.faces, shoe.mesh.faces)
    np.testing.assert_array_equal(back.points, shoe.points)
    np.testing.assert_array_equal(back.goal.position, shoe.goal.position)
    np.testing.assert_allclose(back.goal.finger_direction, shoe.goal.finger_direction,
                               rtol=0, atol=1e-15)
    assert back.params == {**params, "numpy_float": 0.125, "numpy_array": [0, 1, 2]}
    for key in ("name", "family", "source", "licence", "notes"):
        assert getattr(back, key) == getattr(shoe, key)
    document = yaml.safe_load((folder / "shoe.yaml").read_text())
    assert document["units"] == "m"
    np.testing.assert_allclose(document["extent_m"], shoe.extent())


def test_scan_without_params_writes_no_params_and_overwrites(tmp_path):
    shoe = random_shoe(7)
    save_shoe(shoe, tmp_path / "s")
    assert "params" not in yaml.safe_load((tmp_path / "s" / "shoe.yaml").read_text())
    other = random_shoe(8)
    save_shoe(other, tmp_path / "s")  # overwriting a folder replaces every file
    np.testing.assert_array_equal(load_shoe(tmp_path / "s").mesh.vertices, other.mesh.vertices)
    assert not list((tmp_path / "s").glob(".*tmp*"))


@pytest.mark.parametrize("name", sorted(SCANS))
def test_real_scans_load(name):
    folder = SHOES / name
    shoe = load_shoe(folder)
    declared = yaml.safe_load((folder / "shoe.yaml").read_text())
    assert shoe.name == name and shoe.family == "scan"
    assert (len(shoe.mesh.vertices), len(shoe.mesh.faces)) == SCANS[name]
    np.testing.assert_allclose(shoe.extent(), declared["extent_m"], atol=1e-3)
    np.testing.assert_array_equal(shoe.goal.position, declared["goal"]["position"])
    assert "CC BY 4.0" in shoe.licence
    # No points.ply: a dense cloud sampled on the mesh, the same on every load.
    assert shoe.points.shape == (SAMPLED_POINT_COUNT, 3)
    lo, hi = shoe.mesh.bounds()
    assert ((shoe.points >= lo - 1e-9) & (shoe.points <= hi + 1e-9)).all()
    np.testing.assert_array_equal(load_shoe(folder).points, shoe.points)


def test_sampled_points_lie_on_the_surface_and_depend_on_the_name(tmp_path):
    a = load_shoe(write_folder(tmp_path / "alpha"))
    b = load_shoe(write_folder(tmp_path / "beta"))
    half = np.array([0.14, 0.05])
    # Distance of each point to the box surface: zero for points on a face.
    p = a.points
    inside = np.minimum.reduce([half[0] - np.abs(p[:, 0]), half[1] - np.abs(p[:, 1]),
                                p[:, 2], 0.12 - p[:, 2]])
    np.testing.assert_allclose(inside, 0, atol=1e-12)
    assert not np.array_equal(a.points, b.points)
    assert point_seed("alpha") == point_seed("alpha") != point_seed("beta")


@pytest.mark.parametrize("mesh_name", ["mesh.obj", "mesh.stl"])
def test_obj_and_stl_meshes_load(tmp_path, mesh_name):
    shoe = load_shoe(write_folder(tmp_path / "s", mesh_name=mesh_name))
    np.testing.assert_allclose(shoe.extent(), [0.28, 0.10, 0.12], atol=1e-7)
    assert shoe.mesh.is_watertight()


@pytest.mark.parametrize("units,scale", [("cm", 100.0), ("mm", 1000.0)])
def test_cm_and_mm_meshes_are_converted_to_metres(tmp_path, units, scale):
    box = box_mesh()
    folder = write_folder(tmp_path / "s", mesh=TriangleMesh(box.vertices * scale, box.faces),
                          units=units)
    points = box.sample_points(50, np.random.default_rng(0))
    write_points(folder / "points.ply", points * scale)
    shoe = load_shoe(folder)
    np.testing.assert_allclose(shoe.mesh.vertices, box.vertices, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(shoe.points, points, rtol=1e-12, atol=1e-15)


def test_list_shoe_folders(tmp_path):
    for name in ("zeta", "alpha", "mid"):
        write_folder(tmp_path / name)
    (tmp_path / "no_yaml").mkdir()
    (tmp_path / "shoe.yaml").write_text("not a folder")
    assert list_shoe_folders(tmp_path) == [tmp_path / n for n in ("alpha", "mid", "zeta")]
    assert [p.name for p in list_shoe_folders(SHOES)] == sorted(SCANS)
    with pytest.raises(ShoeFormatError, match="not a directory of shoe-model folders"):
        list_shoe_folders(tmp_path / "missing")


# ---------------------------------------------------------------------------------------------
# Units that lie


def test_millimetre_mesh_labelled_metres(tmp_path):
    box = box_mesh()
    mm = TriangleMesh(box.vertices * 1000, box.faces)
    message = expect_error(write_folder(tmp_path / "a", mesh=mm),
                           "does not match extent_m", "looks like millimetres: set units: mm")
    assert str(tmp_path / "a" / "mesh.ply") in message
    # Without extent_m the size check catches it, with the same hint.
    expect_error(write_folder(tmp_path / "b", mesh=mm, extent_m=None),
                 "is not shoe-sized", "x is 280 m", "looks like millimetres: set units: mm")


def test_other_unit_mistakes_are_named(tmp_path):
    box = box_mesh()
    cm = TriangleMesh(box.vertices * 100, box.faces)
    expect_error(write_folder(tmp_path / "a", mesh=cm), "looks like centimetres: set units: cm")
    expect_error(write_folder(tmp_path / "b", units="mm"), "looks like metres: set units: m")
    expect_error(write_folder(tmp_path / "c", mesh=cm, units="mm"),
                 "looks like centimetres: set units: cm")


def test_extent_mismatch_without_unit_mistake_has_no_hint(tmp_path):
    message = expect_error(write_folder(tmp_path / "s", extent_m=[0.28, 0.10, 0.13]),
                           "does not match extent_m [0.28, 0.1, 0.13]", "tolerance 0.005 m",
                           str(tmp_path / "s" / "shoe.yaml"))
    assert "looks like" not in message
    # 4 mm off is within tolerance.
    load_shoe(write_folder(tmp_path / "ok", extent_m=[0.284, 0.10, 0.12]))


# ---------------------------------------------------------------------------------------------
# Broken folders


def test_missing_folder_yaml_and_mesh(tmp_path):
    expect_error(tmp_path / "nothing", "no such directory")
    (tmp_path / "empty").mkdir()
    expect_error(tmp_path / "empty", "missing shoe.yaml", str(tmp_path / "empty"))
    folder = write_folder(tmp_path / "s")
    (folder / "mesh.ply").unlink()
    expect_error(folder, "missing mesh file", "mesh.ply, mesh.obj, mesh.stl")
    write_folder(tmp_path / "two")
    write_mesh(tmp_path / "two" / "mesh.stl", box_mesh())
    expect_error(tmp_path / "two", "ambiguous mesh: found mesh.ply, mesh.stl")


def test_broken_mesh_file(tmp_path):
    folder = write_folder(tmp_path / "s")
    (folder / "mesh.ply").write_bytes((folder / "mesh.ply").read_bytes()[:-20])
    expect_error(folder, "unreadable mesh file", str(folder / "mesh.ply"), "truncated PLY body")


@pytest.mark.parametrize("text,phrases", [
    ("goal: [unclosed\n", ("unreadable YAML",)),
    ("- just\n- a list\n", ("expected a mapping of fields, got list",)),
    ("", ("expected a mapping of fields, got NoneType",)),
])
def test_unreadable_yaml(tmp_path, text, phrases):
    folder = write_folder(tmp_path / "s")
    (folder / "shoe.yaml").write_text(text)
    expect_error(folder, str(folder / "shoe.yaml"), *phrases)


@pytest.mark.parametrize("fields,phrases", [
    ({"goal": None}, ("missing field(s) goal",)),
    ({"units": None, "family": None}, ("missing field(s) family, units",)),
    ({"colour": "red"}, ("unknown field(s) colour",)),
    ({"units": "inch"}, ("units must be one of m, cm, mm, got 'inch'",)),
    ({"units": "M"}, ("units must be one of m, cm, mm, got 'M'",)),
    ({"units": ["m"]}, ("units must be one of m, cm, mm, got ['m']",)),
    ({"units": {"m": 1}}, ("units must be one of m, cm, mm, got {'m': 1}",)),
    ({"units": 1}, ("units must be one of m, cm, mm, got 1",)),
    ({"name": 42}, ("name must be a non-empty string, got 42",)),
    ({"family": ""}, ("family must be a non-empty string",)),
    ({"notes": ["a"]}, ("notes must be a string",)),
    ({"goal": [0, 0, 0]}, ("goal must be a mapping with position and finger_direction",)),
    ({"goal": {"position": [0, 0, 0.05]}}, ("goal must have exactly", "missing finger_direction")),
    ({"goal": {"position": [0, 0, 0.05], "finger_direction": [1, 0, 0], "up": [0, 0, 1]}},
     ("unknown up",)),
    ({"goal": {"position": [0, 0], "finger_direction": [1, 0, 0]}},
     ("goal.position must be a list of 3 finite numbers, got [0, 0]",)),
    ({"goal": {"position": [0, "a", 0.05], "finger_direction": [1, 0, 0]}},
     ("goal.position must be a list of 3 finite numbers",)),
    ({"goal": {"position": [0, 0, 0.05], "finger_direction": [True, 0, 0]}},
     ("goal.finger_direction must be a list of 3 finite numbers",)),
    ({"goal": {"position": [0, 0, 0.05], "finger_direction": [0, 0, 0]}},
     ("goal.finger_direction must not be the zero vector",)),
    ({"goal": {"position": [0, 0, float("nan")], "finger_direction": [1, 0, 0]}},
     ("goal.position must be a list of 3 finite numbers",)),
    ({"goal": {"position": [0.2, 0, 0.05], "finger_direction": [1, 0, 0]}},
     ("goal.position [0.2, 0, 0.05] m lies outside the mesh's bounding box", "along x")),
    ({"goal": {"position": [0, 0, -0.01], "finger_direction": [1, 0, 0]}},
     ("lies outside the mesh's bounding box", "along z")),
    ({"extent_m": [0.28, 0.1]}, ("extent_m must be a list of 3 finite numbers",)),
    ({"extent_m": [0.28, -0.1, 0.12]}, ("extent_m must be positive",)),
    ({"params": [1, 2]}, ("params must be a mapping, got list",)),
])
def test_bad_fields(tmp_path, fields, phrases):
    folder = write_folder(tmp_path / "s", **fields)
    message = expect_error(folder, *phrases)
    assert str(folder) in message


@pytest.mark.parametrize("size,z0,phrases", [
    ((0.60, 0.10, 0.12), 0.0, ("not shoe-sized", "x is 0.6 m, expected 0.08–0.45 m")),
    ((0.28, 0.01, 0.12), 0.0, ("y is 0.01 m, expected 0.03–0.25 m",)),
    ((0.28, 0.10, 0.50), 0.0, ("z is 0.5 m, expected 0.02–0.4 m",)),
    ((0.28, 0.10, 0.12), 0.05, ("not on the ground plane", "min z is 0.05 m")),
    ((0.28, 0.10, 0.12), -0.02, ("not on the ground plane", "min z is -0.02 m")),
])
def test_absurd_extent_and_ground_plane(tmp_path, size, z0, phrases):
    folder = write_folder(tmp_path / "s", mesh=box_mesh(size, z0), extent_m=None,
                          goal={"position": [0, 0, z0 + 0.01], "finger_direction": [1, 0, 0]})
    message = expect_error(folder, str(folder / "mesh.ply"), *phrases)
    assert "looks like" not in message
    # Just inside the tolerance the same shoe loads.
    if z0:
        ok = write_folder(tmp_path / "ok", mesh=box_mesh(size, np.sign(z0) * 0.009),
                          extent_m=None)
        load_shoe(ok)


def test_points_in_the_wrong_units(tmp_path):
    folder = write_folder(tmp_path / "s")
    write_points(folder / "points.ply", box_mesh().vertices * 1000)
    expect_error(folder, str(folder / "points.ply"), "outside the mesh's bounding box",
                 "same units and frame")
    (folder / "points.ply").write_bytes(b"ply\nformat ascii 1.0\nend_header\n")
    expect_error(folder, "unreadable point cloud", "no 'vertex' element")


# ---------------------------------------------------------------------------------------------
# Saving refuses what could not be loaded back


def test_save_refuses_invalid_shoes_and_writes_nothing(tmp_path):
    good = random_shoe(1)
    outside = Shoe(name="bad", family="oxford", mesh=good.mesh, points=good.points,
                   goal=ShoeGoal([1.0, 0, 0.05], [1, 0, 0]))
    with pytest.raises(ShoeFormatError, match=r"shoe 'bad': goal\.position .* lies outside"):
        save_shoe(outside, tmp_path / "bad")
    floating = Shoe(name="float", family="oxford", mesh=box_mesh(z0=0.1), points=good.points,
                    goal=ShoeGoal([0, 0, 0.15], [1, 0, 0]))
    with pytest.raises(ShoeFormatError, match="not on the ground plane"):
        save_shoe(floating, tmp_path / "float")
    weird = Shoe(name="weird", family="oxford", mesh=good.mesh, points=good.points,
                 goal=good.goal, params={"when": object()})
    with pytest.raises(ShoeFormatError, match=r"params\.when holds a object"):
        save_shoe(weird, tmp_path / "weird")
    no_points = Shoe(name="np", family="oxford", mesh=good.mesh, points=np.zeros((0, 3)),
                     goal=good.goal)
    with pytest.raises(ShoeFormatError, match=r"points must have shape \(N, 3\)"):
        save_shoe(no_points, tmp_path / "np")
    assert list(tmp_path.iterdir()) == []


def test_save_refuses_a_folder_with_another_mesh(tmp_path):
    (tmp_path / "s").mkdir()
    write_mesh(tmp_path / "s" / "mesh.obj", box_mesh())
    with pytest.raises(ShoeFormatError, match=r"already holds mesh\.obj"):
        save_shoe(random_shoe(0), tmp_path / "s")
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["mesh.obj"]


def test_saved_scan_reloads_identically(tmp_path):
    scan = load_shoe(SHOES / "11pro_SL_TRX_FG")
    back = load_shoe(save_shoe(scan, tmp_path / scan.name))
    np.testing.assert_array_equal(back.mesh.vertices, scan.mesh.vertices)
    np.testing.assert_array_equal(back.points, scan.points)
    np.testing.assert_array_equal(read_mesh(tmp_path / scan.name / "mesh.ply").faces,
                                  scan.mesh.faces)
    assert back.source == scan.source and back.notes == scan.notes
