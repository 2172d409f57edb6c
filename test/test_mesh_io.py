"""Mesh and point-cloud file IO: round trips, format variants checked against files built
independently in the tests, the real scans against a slow reference parser, and every kind of
broken file."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import yaml

from ptpnet_core.errors import GeometryError, MeshFormatError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.mesh_io import read_mesh, read_points, write_mesh, write_points

SHOES = Path(__file__).resolve().parents[2] / "shared" / "shoes"
SCANS = {"11pro_SL_TRX_FG": (12175, 20706), "adizero_F50_TRX_FG_LEA": (13650, 23144)}


def icosahedron() -> TriangleMesh:
    """A closed, outward-oriented unit icosahedron (12 vertices, 20 faces)."""
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                 dtype=float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    return TriangleMesh(v / np.linalg.norm(v[0]), f)


def random_mesh(seed: int) -> TriangleMesh:
    """The icosahedron with a random scale, rotation, offset and vertex order, so that the
    coordinates are arbitrary doubles."""
    rng = np.random.default_rng(seed)
    base = icosahedron()
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation = q * np.sign(np.linalg.det(q))
    vertices = base.vertices * rng.uniform(0.01, 0.3) @ rotation.T + rng.normal(0, 0.2, 3)
    perm = rng.permutation(len(vertices))
    inverse = np.argsort(perm)
    return TriangleMesh(vertices[perm], inverse[base.faces])


# Cube [0,1]^3 as 6 outward quads (for polygon handling).
CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                   [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
CUBE_QUADS = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]


def fan_reference(polygons: list[list[int]]) -> np.ndarray:
    """The obvious fan triangulation, one polygon at a time."""
    return np.array([[p[0], p[i], p[i + 1]] for p in polygons for i in range(1, len(p) - 1)])


def ply_file(vertices: np.ndarray, polygons: list[list[int]], fmt: str, *,
             count_type: str = "uchar", index_type: str = "int",
             vertex_extra: np.ndarray | None = None, edge_element: bool = True) -> bytes:
    """A PLY file built by hand with ``struct`` (independent of the writer under test):
    float x, y, z, optional double s, t extras, a face list of the given types and a trailing
    ``edge`` element that readers must skip."""
    codes = {"uchar": "B", "char": "b", "ushort": "H", "short": "h", "uint": "I", "int": "i",
             "float": "f", "double": "d"}
    head = [f"ply\nformat {fmt} 1.0\ncomment hand-made\nelement vertex {len(vertices)}\n",
            "property float x\nproperty float y\nproperty float z\n"]
    if vertex_extra is not None:
        head.append("property double s\nproperty double t\n")
    head.append(f"element face {len(polygons)}\n"
                f"property list {count_type} {index_type} vertex_indices\n")
    if edge_element:
        head.append("element edge 1\nproperty int vertex1\nproperty int vertex2\n")
    head.append("end_header\n")
    out = "".join(head).encode()
    if fmt == "ascii":
        rows = []
        for i, v in enumerate(np.asarray(vertices, dtype=np.float32).tolist()):
            extra = "" if vertex_extra is None else " " + " ".join(
                map(repr, vertex_extra[i].tolist()))
            rows.append(" ".join(repr(x) for x in v) + extra)
        rows += [" ".join(map(str, [len(p), *p])) for p in polygons]
        if edge_element:
            rows.append("0 1")
        return out + ("\n".join(rows) + "\n").encode()
    order = "<" if fmt == "binary_little_endian" else ">"
    for i, v in enumerate(vertices):
        out += struct.pack(f"{order}3f", *v)
        if vertex_extra is not None:
            out += struct.pack(f"{order}2d", *vertex_extra[i])
    for p in polygons:
        out += struct.pack(f"{order}{codes[count_type]}", len(p))
        out += struct.pack(f"{order}{len(p)}{codes[index_type]}", *p)
    if edge_element:
        out += struct.pack(f"{order}2i", 0, 1)
    return out


def reference_binary_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Slow, obvious reader for the real scans' layout (float x y z, double s t; uchar/int
    triangle list), one record at a time."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().split("\n")
    n_v = int(next(h for h in header if h.startswith("element vertex")).split()[2])
    n_f = int(next(h for h in header if h.startswith("element face")).split()[2])
    assert "property double s" in header and "property double t" in header
    vertices, faces, offset = [], [], end
    for _ in range(n_v):
        vertices.append(struct.unpack_from("<3f", data, offset))
        offset += 12 + 16
    for _ in range(n_f):
        (n,) = struct.unpack_from("<B", data, offset)
        faces.append(struct.unpack_from(f"<{n}i", data, offset + 1))
        offset += 1 + 4 * n
    return np.array(vertices, dtype=np.float64), np.array(faces)


def assert_same_mesh(a: TriangleMesh, b: TriangleMesh) -> None:
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


# ---------------------------------------------------------------------------------------------
# Round trips


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("options", [
    {"suffix": ".ply"}, {"suffix": ".ply", "big_endian": True}, {"suffix": ".ply", "ascii": True},
    {"suffix": ".obj"}])
def test_lossless_round_trip(tmp_path, seed, options):
    mesh = random_mesh(seed)
    options = dict(options)
    path = tmp_path / f"m{options.pop('suffix')}"
    write_mesh(path, mesh, **options)
    back = read_mesh(path)
    assert_same_mesh(back, mesh)
    assert back.is_watertight()
    assert back.vertices.dtype == np.float64 and back.faces.dtype == np.int64


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("ascii_stl", [False, True])
def test_stl_round_trip_keeps_triangles_and_welds_corners(tmp_path, seed, ascii_stl):
    mesh = random_mesh(seed)
    path = write_mesh(tmp_path / "m.stl", mesh, ascii=ascii_stl)
    back = read_mesh(path)
    # STL has no shared vertices: the reader must weld the 60 corners back to 12 vertices.
    assert back.vertices.shape == (12, 3) and back.faces.shape == (20, 3)
    assert back.is_watertight()
    tolerance = 1e-7 * np.abs(mesh.vertices).max()  # binary STL stores float32
    np.testing.assert_allclose(back.triangles, mesh.triangles, rtol=0, atol=tolerance)
    assert back.volume() == pytest.approx(mesh.volume(), rel=1e-5)


def test_stl_merge_keeps_first_appearance_order(tmp_path):
    mesh = random_mesh(3)
    back = read_mesh(write_mesh(tmp_path / "m.stl", mesh, ascii=True))
    first_seen = list(dict.fromkeys(mesh.faces.reshape(-1).tolist()))
    np.testing.assert_array_equal(back.vertices, mesh.vertices[first_seen])


def test_suffix_is_case_insensitive(tmp_path):
    mesh = random_mesh(0)
    assert_same_mesh(read_mesh(write_mesh(tmp_path / "M.PLY", mesh)), mesh)


@pytest.mark.parametrize("seed", range(4))
def test_points_round_trip(tmp_path, seed):
    points = np.random.default_rng(seed).normal(size=(500 + seed, 3))
    path = write_points(tmp_path / "p.ply", points)
    np.testing.assert_array_equal(read_points(path), points)
    np.testing.assert_array_equal(read_points(write_points(tmp_path / "a.ply", points,
                                                           ascii=True)), points)


def test_read_points_of_a_mesh_file_gives_its_vertices(tmp_path):
    mesh = random_mesh(1)
    np.testing.assert_array_equal(read_points(write_mesh(tmp_path / "m.ply", mesh)),
                                  mesh.vertices)


# ---------------------------------------------------------------------------------------------
# PLY variants


@pytest.mark.parametrize("count_type,index_type", [
    ("uchar", "int"), ("uint", "uint"), ("ushort", "short"), ("char", "uint"), ("int", "int")])
@pytest.mark.parametrize("seed", range(3))
def test_ply_ascii_little_and_big_endian_agree(tmp_path, count_type, index_type, seed):
    mesh = random_mesh(seed)
    extra = np.random.default_rng(seed).random((len(mesh.vertices), 2))
    results = {}
    for fmt in ("ascii", "binary_little_endian", "binary_big_endian"):
        path = tmp_path / f"{fmt}.ply"
        path.write_bytes(ply_file(mesh.vertices, mesh.faces.tolist(), fmt,
                                  count_type=count_type, index_type=index_type,
                                  vertex_extra=extra))
        results[fmt] = read_mesh(path)
    expected = mesh.vertices.astype(np.float32).astype(np.float64)
    for back in results.values():
        np.testing.assert_array_equal(back.vertices, expected)
        np.testing.assert_array_equal(back.faces, mesh.faces)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
@pytest.mark.parametrize("seed", range(5))
def test_ply_mixed_polygons_are_fan_triangulated(tmp_path, fmt, seed):
    rng = np.random.default_rng(seed)
    vertices = rng.random((40, 3))
    polygons = [rng.choice(40, size=rng.integers(3, 8), replace=False).tolist()
                for _ in range(30)]
    if seed == 0:  # first face a quad, the rest triangles: the fixed-size guess must not stick
        polygons = [polygons[0][:4]] + [p[:3] for p in polygons[1:]]
    if seed == 1:  # all quads: the fast path with lists of 4
        polygons = [p[:4] if len(p) >= 4 else [*p, (p[0] + 1) % 40] for p in polygons]
    path = tmp_path / "poly.ply"
    path.write_bytes(ply_file(vertices, polygons, fmt, count_type="uchar", index_type="uint"))
    back = read_mesh(path)
    np.testing.assert_array_equal(back.faces, fan_reference(polygons))


def test_ply_quad_cube_is_closed(tmp_path):
    path = tmp_path / "cube.ply"
    path.write_bytes(ply_file(CUBE_V, CUBE_QUADS, "binary_little_endian"))
    cube = read_mesh(path)
    assert cube.faces.shape == (12, 3)
    assert cube.is_watertight()
    assert cube.volume() == pytest.approx(1.0)


@pytest.mark.parametrize("name", sorted(SCANS))
def test_real_scans_match_reference_parser_and_yaml(name):
    path = SHOES / name / "mesh.ply"
    mesh = read_mesh(path)
    assert (len(mesh.vertices), len(mesh.faces)) == SCANS[name]
    vertices, faces = reference_binary_ply(path)
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, faces)
    extent_m = yaml.safe_load((SHOES / name / "shoe.yaml").read_text())["extent_m"]
    np.testing.assert_allclose(mesh.extent(), extent_m, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# OBJ and STL variants


def test_obj_polygons_slash_forms_and_negative_indices(tmp_path):
    vertex_lines = "".join(f"v {x} {y} {z}\n" for x, y, z in CUBE_V)
    forms = ["{i}", "{i}/{i}", "{i}//{i}", "{i}/{i}/{i}", "{i}", "{i}//1"]
    positive = vertex_lines + "vt 0 0\nvn 0 0 1\ng cube\ns off\n" + "".join(
        "f " + " ".join(form.format(i=i + 1) for i in quad) + "\n"
        for form, quad in zip(forms, CUBE_QUADS, strict=True))
    # The same faces relative to the last vertex (-1 is vertex 8 here).
    negative = vertex_lines + "".join(
        "f " + " ".join(str(i - 8) for i in quad) + "\n" for quad in CUBE_QUADS)
    (tmp_path / "pos.obj").write_text(positive)
    (tmp_path / "neg.obj").write_text(negative)
    pos, neg = read_mesh(tmp_path / "pos.obj"), read_mesh(tmp_path / "neg.obj")
    np.testing.assert_array_equal(pos.vertices, CUBE_V)
    np.testing.assert_array_equal(pos.faces, fan_reference(CUBE_QUADS))
    assert_same_mesh(neg, pos)
    assert pos.is_watertight() and pos.volume() == pytest.approx(1.0)


def test_obj_negative_indices_are_relative_to_vertices_so_far(tmp_path):
    # Two triangles, each defined right after its own three vertices with -3 -2 -1.
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf -3 -2 -1\n"
    (tmp_path / "rel.obj").write_text(text)
    np.testing.assert_array_equal(read_mesh(tmp_path / "rel.obj").faces, [[0, 1, 2], [3, 4, 5]])


def stl_binary_file(triangles: np.ndarray, header: bytes = b"made by hand") -> bytes:
    out = header.ljust(80, b"\0") + struct.pack("<I", len(triangles))
    for tri in triangles:
        out += struct.pack("<3f", 0, 0, 0) + struct.pack("<9f", *tri.reshape(-1)) + b"\0\0"
    return out


def stl_ascii_text(triangles: np.ndarray) -> str:
    rows = ["solid hand"]
    for tri in triangles:
        rows += ["facet normal 0 0 0", " outer loop"]
        rows += [f"  vertex {x!r} {y!r} {z!r}" for x, y, z in tri.tolist()]
        rows += [" endloop", "endfacet"]
    return "\n".join([*rows, "endsolid hand"]) + "\n"


@pytest.mark.parametrize("header", [b"made by hand", b"solid but actually binary"])
def test_stl_ascii_and_binary_agree(tmp_path, header):
    mesh = random_mesh(2)
    triangles = mesh.triangles.astype(np.float32).astype(np.float64)
    (tmp_path / "b.stl").write_bytes(stl_binary_file(triangles, header))
    (tmp_path / "a.stl").write_text(stl_ascii_text(triangles))
    binary, text = read_mesh(tmp_path / "b.stl"), read_mesh(tmp_path / "a.stl")
    assert_same_mesh(binary, text)
    np.testing.assert_array_equal(binary.triangles, triangles)
    assert binary.is_watertight()


# ---------------------------------------------------------------------------------------------
# Broken files: every message names the file and what was wrong.


def expect_error(path: Path, *phrases: str, reader=read_mesh) -> None:
    with pytest.raises(MeshFormatError) as info:
        reader(path)
    message = str(info.value)
    assert str(path) in message
    for phrase in phrases:
        assert phrase in message, message


def good_ply(fmt: str = "binary_little_endian") -> bytes:
    mesh = random_mesh(0)
    return ply_file(mesh.vertices, mesh.faces.tolist(), fmt, edge_element=False)


def test_missing_file_and_unknown_extension(tmp_path):
    expect_error(tmp_path / "nope.ply", "no such file")
    (tmp_path / "mesh.off").write_text("OFF\n")
    expect_error(tmp_path / "mesh.off", "unknown extension '.off'", ".ply, .obj, .stl")
    expect_error(tmp_path / "points.obj", "unknown extension '.obj'", reader=read_points)
    with pytest.raises(MeshFormatError, match=r"unknown extension '\.gltf'"):
        write_mesh(tmp_path / "m.gltf", random_mesh(0))


@pytest.mark.parametrize("cut", [1, 13, 100, 400])
def test_truncated_binary_ply(tmp_path, cut):
    path = tmp_path / "cut.ply"
    path.write_bytes(good_ply()[:-cut])
    expect_error(path, "truncated PLY body", "element 'face'" if cut < 200 else "element")


def test_truncated_binary_ply_with_mixed_polygons(tmp_path):
    path = tmp_path / "cut.ply"
    path.write_bytes(ply_file(CUBE_V, [[0, 1, 2], *CUBE_QUADS], "binary_big_endian",
                              edge_element=False)[:-3])
    expect_error(path, "truncated PLY body", "element 'face'", "runs past the end")


def test_truncated_ascii_ply(tmp_path):
    path = tmp_path / "cut.ply"
    path.write_bytes(good_ply("ascii").rsplit(b"\n", 3)[0])
    expect_error(path, "truncated PLY body", "element 'face'")


@pytest.mark.parametrize("header,phrase", [
    (b"plx\nformat ascii 1.0\nend_header\n", "does not start with 'ply'"),
    (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "no 'end_header' line"),
    (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "expected 'format <ascii|"),
    (b"ply\nelement vertex 1\nproperty float x\nend_header\n0\n", "no 'format' line"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n",
     "unknown property type 'float128'"),
    (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "property before any element"),
    (b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n", "element <name> <count>"),
    (b"ply\nformat ascii 1.0\nelement face 1\nproperty list float int v\nend_header\n",
     "list count type must be an integer"),
    (b"ply\nformat ascii 1.0\nbogus line\nend_header\n", "unknown keyword 'bogus'"),
])
def test_bad_ply_header(tmp_path, header, phrase):
    path = tmp_path / "bad.ply"
    path.write_bytes(header)
    expect_error(path, "bad PLY header", phrase)


def test_ply_without_xyz_or_faces(tmp_path):
    path = tmp_path / "noz.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                     b"property float y\nend_header\n0 0\n")
    expect_error(path, "lacks properties z", reader=read_points)
    points = write_points(tmp_path / "points.ply", np.zeros((4, 3)))
    expect_error(points, "empty mesh", "no 'face' element")


@pytest.mark.parametrize("name,text,phrase", [
    ("v.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
     b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
     b"0 0 0\n1 0 zero\n0 1 0\n3 0 1 2\n", "non-numeric value 'zero'"),
    ("i.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
     b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
     b"0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n", "non-integer value 1.5"),
    ("v.obj", b"v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", "line 2: non-numeric vertex"),
    ("f.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 two 3\n", "line 4: non-numeric face index"),
    ("v.stl", b"solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 nan0\n"
     b"vertex 0 1 0\nendloop\nendfacet\nendsolid s\n", "non-numeric value in ascii STL"),
])
def test_non_numeric_values(tmp_path, name, text, phrase):
    path = tmp_path / name
    path.write_bytes(text)
    expect_error(path, phrase)


@pytest.mark.parametrize("name,text,phrase", [
    ("big.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "refers to vertex 3"),
    ("neg.obj", b"v 0 0 0\nv 1 0 0\nf -1 -2 -3\nv 0 1 0\n", "-3 with only 2 vertices"),
    ("big.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
     b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
     b"0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "refers to vertex 7, but the file has 3 vertices"),
    ("neg.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
     b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
     b"0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "refers to vertex -1"),
])
def test_face_indices_out_of_range(tmp_path, name, text, phrase):
    path = tmp_path / name
    path.write_bytes(text)
    expect_error(path, "face index out of range", phrase)


def test_obj_face_index_zero(tmp_path):
    (tmp_path / "zero.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    expect_error(tmp_path / "zero.obj", "line 4: face index 0 (OBJ counts from 1)")


def test_truncated_and_empty_stl(tmp_path):
    full = stl_binary_file(random_mesh(0).triangles)
    (tmp_path / "cut.stl").write_bytes(full[:-10])
    expect_error(tmp_path / "cut.stl", "truncated binary STL", "header says 20 triangles")
    (tmp_path / "short.stl").write_bytes(full[:40])
    expect_error(tmp_path / "short.stl", "shorter than the 84-byte header")
    (tmp_path / "empty.stl").write_bytes(stl_binary_file(np.zeros((0, 3, 3))))
    expect_error(tmp_path / "empty.stl", "empty mesh")
    (tmp_path / "odd.stl").write_text("solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n"
                                      "vertex 1 0 0\nendloop\nendfacet\nendsolid s\n")
    expect_error(tmp_path / "odd.stl", "1 facets but 2 vertex lines")


@pytest.mark.parametrize("name,text", [
    ("empty.obj", b"# nothing here\n"),
    ("verts.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    ("empty.ply", b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
     b"property float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n"),
])
def test_empty_mesh(tmp_path, name, text):
    path = tmp_path / name
    path.write_bytes(text)
    expect_error(path, "empty mesh")


def test_degenerate_polygons_and_non_finite_vertices(tmp_path):
    (tmp_path / "two.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2\n")
    expect_error(tmp_path / "two.obj", "line 3: face needs at least 3 vertices")
    (tmp_path / "inf.obj").write_text("v 0 0 0\nv 1 0 inf\nv 0 1 0\nf 1 2 3\n")
    expect_error(tmp_path / "inf.obj", "vertex 1 is not finite")
    path = tmp_path / "line.ply"
    path.write_bytes(ply_file(CUBE_V, [[0, 1, 2], [3, 4]], "binary_little_endian"))
    expect_error(path, "face 1 has 2 vertices")


def test_writers_reject_bad_input(tmp_path):
    mesh = random_mesh(0)
    with pytest.raises(MeshFormatError, match="big_endian applies to binary PLY only"):
        write_mesh(tmp_path / "m.stl", mesh, big_endian=True)
    with pytest.raises(MeshFormatError, match="refusing to write an empty mesh"):
        write_mesh(tmp_path / "m.ply", TriangleMesh(np.zeros((3, 3)), np.zeros((0, 3))))
    with pytest.raises(GeometryError, match=r"shape \(N, 3\).*got \(4, 2\)"):
        write_points(tmp_path / "p.ply", np.zeros((4, 2)))
    with pytest.raises(GeometryError, match="NaN or inf"):
        write_points(tmp_path / "p.ply", np.full((4, 3), np.nan))
