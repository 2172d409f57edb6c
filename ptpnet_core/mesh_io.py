"""Reading and writing triangle meshes and point clouds: PLY, OBJ and STL, numpy only.

Readers accept what real tools write: PLY in ``ascii``, ``binary_little_endian`` and
``binary_big_endian`` with any extra vertex properties and any count/index types in the face list;
OBJ with ``v/vt/vn`` face forms and negative (relative) indices; STL in ascii and binary.
Polygons are fan-triangulated. Writers produce binary PLY by default (and OBJ/STL by extension).
Units are not converted here: a file's numbers are returned as they are (metres by convention).

Every malformed input raises :class:`MeshFormatError` with a message that names the file and
what was wrong with it.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptpnet_core.errors import GeometryError, MeshFormatError
from ptpnet_core.mesh import TriangleMesh

MESH_SUFFIXES = (".ply", ".obj", ".stl")

# PLY scalar type names (both spellings of the spec) -> numpy type codes without byte order.
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_END_HEADER = re.compile(rb"^end_header[ \t]*(?:\r?\n|$)", re.MULTILINE)
_FACE_LIST_NAMES = ("vertex_indices", "vertex_index")
_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attr", "<u2")])


@dataclass(frozen=True)
class _PlyProperty:
    name: str
    type: str
    count_type: str | None = None  # set for list properties

    @property
    def is_list(self) -> bool:
        return self.count_type is not None


@dataclass(frozen=True)
class _PlyElement:
    name: str
    count: int
    properties: tuple[_PlyProperty, ...]


@dataclass(frozen=True)
class _ListData:
    """A list property of N records: all values concatenated, and each record's length."""

    values: np.ndarray
    counts: np.ndarray


# ---------------------------------------------------------------------------------------------
# Public API


def read_mesh(path: str | Path) -> TriangleMesh:
    """Read a triangle mesh from a ``.ply``, ``.obj`` or ``.stl`` file.

    Coordinates are returned as stored (no unit conversion); polygons are fan-triangulated;
    exact duplicate STL corners are merged into shared vertices.

    :param path: the file; its suffix (case-insensitive) selects the format.
    :returns: the mesh, vertices (V, 3) float64, faces (F, 3) int64.
    :raises MeshFormatError: if the file is missing, has an unknown suffix, a bad header, a
        truncated body, non-numeric values, face indices out of range, or no faces.
    """
    path = Path(path)
    suffix = _check_readable(path, MESH_SUFFIXES)
    data = path.read_bytes()
    if suffix == ".ply":
        vertices, faces = _ply_mesh(path, data)
    elif suffix == ".obj":
        vertices, faces = _obj_mesh(path, data)
    else:
        vertices, faces = _stl_mesh(path, data)
    return _make_mesh(path, vertices, faces)


def write_mesh(path: str | Path, mesh: TriangleMesh, *, ascii: bool = False,
               big_endian: bool = False) -> Path:
    """Write ``mesh`` to ``path``; the suffix picks PLY, OBJ or STL.

    PLY stores vertices as double (lossless round trip), STL as float32 (its format).

    :param ascii: write ascii PLY/STL instead of binary (OBJ is always text).
    :param big_endian: write ``binary_big_endian`` PLY (PLY only).
    :returns: ``path``.
    :raises MeshFormatError: on an unknown suffix, an option the format does not have, or an
        empty mesh.
    """
    path = Path(path)
    suffix = _check_suffix(path, MESH_SUFFIXES)
    if big_endian and (ascii or suffix != ".ply"):
        raise MeshFormatError(f"{path}: big_endian applies to binary PLY only")
    if ascii and suffix == ".obj":
        raise MeshFormatError(f"{path}: OBJ is always ascii; do not pass ascii=True")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshFormatError(f"{path}: refusing to write an empty mesh "
                              f"({len(mesh.vertices)} vertices, {len(mesh.faces)} faces)")
    if suffix == ".ply":
        data = _ply_bytes(mesh.vertices, mesh.faces, ascii=ascii, big_endian=big_endian)
    elif suffix == ".obj":
        data = _obj_bytes(mesh)
    else:
        data = _stl_ascii_bytes(mesh) if ascii else _stl_binary_bytes(mesh)
    path.write_bytes(data)
    return path


def read_points(path: str | Path) -> np.ndarray:
    """Read a point cloud: the ``x, y, z`` of the vertex element of a PLY file (any faces or
    extra properties are ignored).

    :returns: (N, 3) float64 points, N >= 1, as stored (no unit conversion).
    :raises MeshFormatError: if the file is missing, not PLY, malformed, or has no points.
    """
    path = Path(path)
    _check_readable(path, (".ply",))
    elements = _read_ply(path, path.read_bytes())
    points = _ply_vertices(path, elements)
    if len(points) == 0:
        raise MeshFormatError(f"{path}: point cloud has no points")
    if not np.isfinite(points).all():
        bad = int(np.nonzero(~np.isfinite(points).all(axis=1))[0][0])
        raise MeshFormatError(f"{path}: point {bad} is not finite: {points[bad].tolist()}")
    return points


def write_points(path: str | Path, points: np.ndarray, *, ascii: bool = False) -> Path:
    """Write (N, 3) points as a vertex-only PLY (binary little endian double by default).

    :returns: ``path``.
    :raises GeometryError: if ``points`` is not (N, 3) finite with N >= 1.
    :raises MeshFormatError: if ``path`` does not end in ``.ply``.
    """
    path = Path(path)
    _check_suffix(path, (".ply",))
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise GeometryError(f"points must have shape (N, 3) with N >= 1, got {points.shape}")
    if not np.isfinite(points).all():
        raise GeometryError("points contain NaN or inf")
    path.write_bytes(_ply_bytes(points, None, ascii=ascii, big_endian=False))
    return path


# ---------------------------------------------------------------------------------------------
# Shared checks


def _check_suffix(path: Path, allowed: tuple[str, ...]) -> str:
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise MeshFormatError(
            f"{path}: unknown extension {path.suffix or '(none)'!r}; expected one of "
            f"{', '.join(allowed)}")
    return suffix


def _check_readable(path: Path, allowed: tuple[str, ...]) -> str:
    suffix = _check_suffix(path, allowed)
    if not path.exists():
        raise MeshFormatError(f"{path}: no such file")
    if not path.is_file():
        raise MeshFormatError(f"{path}: not a regular file")
    return suffix


def _make_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray) -> TriangleMesh:
    if len(vertices) == 0:
        raise MeshFormatError(f"{path}: empty mesh: no vertices")
    if len(faces) == 0:
        raise MeshFormatError(f"{path}: empty mesh: {len(vertices)} vertices but no faces")
    finite = np.isfinite(vertices).all(axis=1)
    if not finite.all():
        bad = int(np.nonzero(~finite)[0][0])
        raise MeshFormatError(f"{path}: vertex {bad} is not finite: {vertices[bad].tolist()}")
    out = (faces < 0) | (faces >= len(vertices))
    if out.any():
        face = int(np.nonzero(out.any(axis=1))[0][0])
        index = int(faces[face][out[face]][0])
        raise MeshFormatError(
            f"{path}: face index out of range: triangle {face} refers to vertex {index}, "
            f"but the file has {len(vertices)} vertices (0..{len(vertices) - 1})")
    return TriangleMesh(vertices, faces)


def _fan_triangulate(path: Path, values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(F, 3) triangles from polygons given as concatenated vertex indices and per-polygon
    lengths; polygon (v0, v1, ..., vk) becomes (v0, vi, vi+1) for i in 1..k-1."""
    counts = np.asarray(counts, dtype=np.int64)
    if len(counts) and counts.min() < 3:
        bad = int(np.nonzero(counts < 3)[0][0])
        raise MeshFormatError(
            f"{path}: face {bad} has {counts[bad]} vertices; a face needs at least 3")
    values = np.asarray(values, dtype=np.int64)
    if len(counts) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if (counts == 3).all():
        return values.reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    n_tri = counts - 2
    first = np.repeat(starts, n_tri)
    # Position of each triangle within its polygon: 1, 2, ..., k-2.
    group_start = np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    j = np.arange(int(n_tri.sum())) - group_start + 1
    return np.stack([values[first], values[first + j], values[first + j + 1]], axis=1)


# ---------------------------------------------------------------------------------------------
# PLY


def _parse_ply_header(path: Path, data: bytes) -> tuple[str, list[_PlyElement], int]:
    """Format name, elements in file order, and the byte offset where the body starts."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise MeshFormatError(f"{path}: bad PLY header: file does not start with 'ply'")
    match = _END_HEADER.search(data)
    if match is None:
        raise MeshFormatError(f"{path}: bad PLY header: no 'end_header' line")
    try:
        lines = data[:match.start()].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError as exc:
        raise MeshFormatError(f"{path}: bad PLY header: not ascii text ({exc})") from exc
    fmt = None
    elements: list[tuple[str, int, list[_PlyProperty]]] = []
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        where = f"{path}: bad PLY header line {number} {line.strip()!r}"
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _PLY_FORMATS:
                raise MeshFormatError(
                    f"{where}: expected 'format <{'|'.join(_PLY_FORMATS)}> 1.0'")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise MeshFormatError(f"{where}: expected 'element <name> <count>'")
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                raise MeshFormatError(f"{where}: property before any element")
            if len(words) == 5 and words[1] == "list":
                count_type, value_type, name = words[2], words[3], words[4]
                for t in (count_type, value_type):
                    _ply_type(where, t)
                if _PLY_TYPES[count_type][0] == "f":
                    raise MeshFormatError(f"{where}: list count type must be an integer type")
                elements[-1][2].append(_PlyProperty(name, value_type, count_type))
            elif len(words) == 3:
                _ply_type(where, words[1])
                elements[-1][2].append(_PlyProperty(words[2], words[1]))
            else:
                raise MeshFormatError(
                    f"{where}: expected 'property <type> <name>' or "
                    "'property list <count type> <index type> <name>'")
        else:
            raise MeshFormatError(f"{where}: unknown keyword {words[0]!r}")
    if fmt is None:
        raise MeshFormatError(f"{path}: bad PLY header: no 'format' line")
    return fmt, [_PlyElement(n, c, tuple(p)) for n, c, p in elements], match.end()


def _ply_type(where: str, name: str) -> str:
    if name not in _PLY_TYPES:
        raise MeshFormatError(
            f"{where}: unknown property type {name!r}; expected one of "
            f"{', '.join(sorted(_PLY_TYPES))}")
    return _PLY_TYPES[name]


def _read_ply(path: Path, data: bytes) -> dict[str, dict[str, np.ndarray | _ListData]]:
    """Every element's properties: scalar ones as (N,) arrays, list ones as :class:`_ListData`."""
    fmt, elements, offset = _parse_ply_header(path, data)
    result: dict[str, dict[str, np.ndarray | _ListData]] = {}
    if fmt == "ascii":
        try:
            tokens = data[offset:].decode("ascii").split()
        except UnicodeDecodeError as exc:
            raise MeshFormatError(f"{path}: ascii PLY body is not ascii text ({exc})") from exc
        position = 0
        for element in elements:
            result[element.name], position = _ply_ascii_element(path, element, tokens, position)
    else:
        order = _PLY_FORMATS[fmt]
        for element in elements:
            result[element.name], offset = _ply_binary_element(path, element, data, offset,
                                                               order)
    return result


def _ply_binary_element(path: Path, element: _PlyElement, data: bytes, offset: int,
                        order: str) -> tuple[dict, int]:
    """Parse one binary element starting at byte ``offset``; returns its properties and the
    offset just past it."""
    if element.count == 0:
        return _empty_element(element), offset
    counts = _first_record_counts_binary(path, element, data, offset, order)
    if counts is not None:
        fields = []
        for i, prop in enumerate(element.properties):
            if prop.is_list:
                fields.append((f"n{i}", order + _PLY_TYPES[prop.count_type]))
                fields.append((f"p{i}", order + _PLY_TYPES[prop.type], (counts[i],)))
            else:
                fields.append((f"p{i}", order + _PLY_TYPES[prop.type]))
        dtype = np.dtype(fields)
        needed = dtype.itemsize * element.count
        if offset + needed > len(data):
            # Either truncated or the lists vary in length; the slow path tells which.
            return _ply_binary_element_slow(path, element, data, offset, order)
        table = np.frombuffer(data, dtype=dtype, count=element.count, offset=offset)
        # If every record's counts equal the first record's, the fixed-size view is exact: at the
        # first record whose counts differ, all earlier records are aligned, so its count field
        # is read correctly and the comparison below sees the difference.
        uniform = all((table[f"n{i}"] == counts[i]).all()
                      for i, prop in enumerate(element.properties) if prop.is_list)
        if uniform:
            props = {}
            for i, prop in enumerate(element.properties):
                column = table[f"p{i}"]
                if prop.is_list:
                    props[prop.name] = _ListData(
                        column.reshape(-1).astype(_native(prop.type)),
                        np.full(element.count, counts[i], dtype=np.int64))
                else:
                    props[prop.name] = column.astype(_native(prop.type))
            return props, offset + needed
    return _ply_binary_element_slow(path, element, data, offset, order)


def _first_record_counts_binary(path: Path, element: _PlyElement, data: bytes, offset: int,
                                order: str) -> dict[int, int] | None:
    """List lengths of the first record (by property index), or None if a list is empty."""
    counts = {}
    for i, prop in enumerate(element.properties):
        if prop.is_list:
            code = order + _PLY_TYPES[prop.count_type]
            _need_bytes(path, element, data, offset, np.dtype(code).itemsize)
            n = int(np.frombuffer(data, dtype=code, count=1, offset=offset)[0])
            if n <= 0:
                return None
            counts[i] = n
            offset += np.dtype(code).itemsize + n * np.dtype(_PLY_TYPES[prop.type]).itemsize
        else:
            offset += np.dtype(_PLY_TYPES[prop.type]).itemsize
    return counts


def _ply_binary_element_slow(path: Path, element: _PlyElement, data: bytes, offset: int,
                             order: str) -> tuple[dict, int]:
    """Record-by-record parse for elements whose list lengths vary (mixed polygons)."""
    struct_order = "<" if order == "<" else ">"
    codes = {t: struct_order + _struct_code(t) for t in _PLY_TYPES}
    scalars: dict[int, list] = {i: [] for i, p in enumerate(element.properties) if not p.is_list}
    lists: dict[int, tuple[list, list]] = {
        i: ([], []) for i, p in enumerate(element.properties) if p.is_list}
    size = len(data)
    try:
        for _ in range(element.count):
            for i, prop in enumerate(element.properties):
                if prop.is_list:
                    (n,) = struct.unpack_from(codes[prop.count_type], data, offset)
                    offset += struct.calcsize(codes[prop.count_type])
                    item = codes[prop.type]
                    width = struct.calcsize(item)
                    if offset + n * width > size:
                        raise struct.error("list runs past the end")
                    lists[i][0].extend(struct.unpack_from(f"{struct_order}{n}{item[1:]}", data,
                                                          offset))
                    lists[i][1].append(n)
                    offset += n * width
                else:
                    (value,) = struct.unpack_from(codes[prop.type], data, offset)
                    scalars[i].append(value)
                    offset += struct.calcsize(codes[prop.type])
    except struct.error as exc:
        raise MeshFormatError(
            f"{path}: truncated PLY body: element {element.name!r} ({element.count} records) "
            f"runs past the end of the file ({size} bytes)") from exc
    props: dict = {}
    for i, prop in enumerate(element.properties):
        if prop.is_list:
            props[prop.name] = _ListData(np.asarray(lists[i][0], dtype=_native(prop.type)),
                                         np.asarray(lists[i][1], dtype=np.int64))
        else:
            props[prop.name] = np.asarray(scalars[i], dtype=_native(prop.type))
    return props, offset


def _ply_ascii_element(path: Path, element: _PlyElement, tokens: list[str],
                       position: int) -> tuple[dict, int]:
    """Parse one ascii element from the whitespace-split body starting at token ``position``."""
    if element.count == 0:
        return _empty_element(element), position
    record_len = None
    list_columns: dict[int, int] = {}
    column = 0
    start = position
    # Try fixed-length records: take list lengths from the first record (same exactness
    # argument as the binary path).
    for i, prop in enumerate(element.properties):
        if prop.is_list:
            if start + column >= len(tokens):
                break
            n = _ascii_int(path, element, tokens[start + column])
            if n <= 0:
                break
            list_columns[i] = column
            column += 1 + n
        else:
            column += 1
    else:
        record_len = column
    if record_len is not None and position + record_len * element.count <= len(tokens):
        end = position + record_len * element.count
        table = _ascii_floats(path, element, tokens[position:end]).reshape(element.count,
                                                                          record_len)
        counts = {i: int(table[0, c]) for i, c in list_columns.items()}
        if all((table[:, c] == counts[i]).all() for i, c in list_columns.items()):
            props = {}
            column = 0
            for i, prop in enumerate(element.properties):
                if prop.is_list:
                    values = table[:, column + 1:column + 1 + counts[i]]
                    props[prop.name] = _ListData(
                        _ascii_cast(path, element, prop, values.reshape(-1)),
                        np.full(element.count, counts[i], dtype=np.int64))
                    column += 1 + counts[i]
                else:
                    props[prop.name] = _ascii_cast(path, element, prop, table[:, column])
                    column += 1
            return props, end
    return _ply_ascii_element_slow(path, element, tokens, position)


def _ply_ascii_element_slow(path: Path, element: _PlyElement, tokens: list[str],
                            position: int) -> tuple[dict, int]:
    """Record-by-record ascii parse for elements whose list lengths vary."""
    scalars: dict[int, list[str]] = {
        i: [] for i, p in enumerate(element.properties) if not p.is_list}
    lists: dict[int, tuple[list[str], list[int]]] = {
        i: ([], []) for i, p in enumerate(element.properties) if p.is_list}
    for _ in range(element.count):
        for i, prop in enumerate(element.properties):
            if position >= len(tokens):
                raise MeshFormatError(
                    f"{path}: truncated PLY body: element {element.name!r} needs "
                    f"{element.count} records but the file ends early")
            if prop.is_list:
                n = _ascii_int(path, element, tokens[position])
                if n < 0 or position + 1 + n > len(tokens):
                    raise MeshFormatError(
                        f"{path}: truncated PLY body: element {element.name!r} list of {n} "
                        "values runs past the end of the file")
                lists[i][0].extend(tokens[position + 1:position + 1 + n])
                lists[i][1].append(n)
                position += 1 + n
            else:
                scalars[i].append(tokens[position])
                position += 1
    props: dict = {}
    for i, prop in enumerate(element.properties):
        if prop.is_list:
            values = _ascii_floats(path, element, lists[i][0])
            props[prop.name] = _ListData(_ascii_cast(path, element, prop, values),
                                         np.asarray(lists[i][1], dtype=np.int64))
        else:
            props[prop.name] = _ascii_cast(path, element, prop,
                                           _ascii_floats(path, element, scalars[i]))
    return props, position


def _ascii_floats(path: Path, element: _PlyElement, tokens: list[str]) -> np.ndarray:
    try:
        return np.asarray(tokens, dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise MeshFormatError(
            f"{path}: non-numeric value {bad!r} in PLY element {element.name!r}") from None


def _ascii_int(path: Path, element: _PlyElement, token: str) -> int:
    try:
        return int(token)
    except ValueError:
        raise MeshFormatError(
            f"{path}: non-numeric value {token!r} where PLY element {element.name!r} needs an "
            "integer list length") from None


def _ascii_cast(path: Path, element: _PlyElement, prop: _PlyProperty,
                values: np.ndarray) -> np.ndarray:
    dtype = _native(prop.type)
    if dtype.kind in "iu":
        whole = np.isfinite(values) & (values == np.round(values))
        if not whole.all():
            bad = float(values[~whole][0])
            raise MeshFormatError(
                f"{path}: non-integer value {bad!r} for integer property {prop.name!r} of PLY "
                f"element {element.name!r}")
        return values.astype(np.int64)
    return values.astype(dtype)


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _need_bytes(path: Path, element: _PlyElement, data: bytes, offset: int, needed: int) -> None:
    if offset + needed > len(data):
        raise MeshFormatError(
            f"{path}: truncated PLY body: element {element.name!r} ({element.count} records) "
            f"needs at least {needed} bytes from offset {offset}, but the file has "
            f"{len(data)} bytes")


def _empty_element(element: _PlyElement) -> dict:
    return {p.name: (_ListData(np.zeros(0, _native(p.type)), np.zeros(0, np.int64))
                     if p.is_list else np.zeros(0, _native(p.type)))
            for p in element.properties}


def _native(ply_type: str) -> np.dtype:
    return np.dtype(_PLY_TYPES[ply_type])


def _struct_code(ply_type: str) -> str:
    return {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I",
            "f4": "f", "f8": "d"}[_PLY_TYPES[ply_type]]


def _ply_vertices(path: Path, elements: dict) -> np.ndarray:
    vertex = elements.get("vertex")
    if vertex is None:
        raise MeshFormatError(f"{path}: PLY has no 'vertex' element")
    missing = [axis for axis in "xyz" if axis not in vertex]
    if missing:
        raise MeshFormatError(
            f"{path}: PLY vertex element lacks properties {', '.join(missing)}; "
            f"it has {', '.join(vertex) or 'none'}")
    if any(isinstance(vertex[axis], _ListData) for axis in "xyz"):
        raise MeshFormatError(f"{path}: PLY vertex x, y, z must be scalar properties")
    return np.stack([vertex[axis].astype(np.float64) for axis in "xyz"], axis=1)


def _ply_mesh(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    elements = _read_ply(path, data)
    vertices = _ply_vertices(path, elements)
    face = elements.get("face")
    if face is None:
        raise MeshFormatError(f"{path}: empty mesh: PLY has no 'face' element")
    lists = {name: value for name, value in face.items() if isinstance(value, _ListData)}
    name = next((n for n in _FACE_LIST_NAMES if n in lists), None)
    if name is None and len(lists) == 1:
        name = next(iter(lists))
    if name is None:
        raise MeshFormatError(
            f"{path}: PLY face element has no vertex_indices list; it has "
            f"{', '.join(face) or 'no properties'}")
    return vertices, _fan_triangulate(path, lists[name].values, lists[name].counts)


def _ply_bytes(vertices: np.ndarray, faces: np.ndarray | None, *, ascii: bool,
               big_endian: bool) -> bytes:
    fmt = "ascii" if ascii else ("binary_big_endian" if big_endian else "binary_little_endian")
    order = ">" if big_endian else "<"
    header = [f"ply\nformat {fmt} 1.0\ncomment written by ptpnet_core.mesh_io\n",
              f"element vertex {len(vertices)}\n",
              "property double x\nproperty double y\nproperty double z\n"]
    if faces is not None:
        header.append(f"element face {len(faces)}\nproperty list uchar int vertex_indices\n")
    header.append("end_header\n")
    head = "".join(header).encode("ascii")
    if ascii:
        body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in vertices.tolist())
        if faces is not None:
            body += "".join(f"3 {a} {b} {c}\n" for a, b, c in faces.tolist())
        return head + body.encode("ascii")
    body = np.ascontiguousarray(vertices, dtype=order + "f8").tobytes()
    if faces is not None:
        table = np.empty(len(faces), dtype=[("n", "u1"), ("v", order + "i4", (3,))])
        table["n"] = 3
        table["v"] = faces
        body += table.tobytes()
    return head + body


# ---------------------------------------------------------------------------------------------
# OBJ


def _obj_mesh(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MeshFormatError(f"{path}: OBJ is not utf-8 text ({exc})") from exc
    coords: list[list[str]] = []
    coord_lines: list[int] = []
    face_values: list[int] = []
    face_counts: list[int] = []
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            if len(words) < 4:
                raise MeshFormatError(
                    f"{path}: OBJ line {number}: vertex needs 3 coordinates, got "
                    f"{len(words) - 1}: {line.strip()!r}")
            coords.append(words[1:4])
            coord_lines.append(number)
        elif words[0] == "f":
            if len(words) < 4:
                raise MeshFormatError(
                    f"{path}: OBJ line {number}: face needs at least 3 vertices, got "
                    f"{len(words) - 1}: {line.strip()!r}")
            for word in words[1:]:
                face_values.append(_obj_index(path, number, word, len(coords)))
            face_counts.append(len(words) - 1)
    try:
        vertices = np.asarray(coords, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        bad = next(i for i, c in enumerate(coords) if not all(_is_number(t) for t in c))
        raise MeshFormatError(
            f"{path}: OBJ line {coord_lines[bad]}: non-numeric vertex coordinate in "
            f"{' '.join(coords[bad])!r}") from None
    faces = _fan_triangulate(path, np.asarray(face_values, dtype=np.int64),
                             np.asarray(face_counts, dtype=np.int64))
    return vertices, faces.reshape(-1, 3)


def _obj_index(path: Path, number: int, word: str, n_vertices: int) -> int:
    """0-based vertex index of an OBJ face corner ``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn``;
    negative indices count back from the last vertex defined so far."""
    head = word.split("/", 1)[0]
    try:
        index = int(head)
    except ValueError:
        raise MeshFormatError(
            f"{path}: OBJ line {number}: non-numeric face index {word!r}") from None
    if index == 0:
        raise MeshFormatError(f"{path}: OBJ line {number}: face index 0 (OBJ counts from 1)")
    resolved = index - 1 if index > 0 else n_vertices + index
    if resolved < 0:
        raise MeshFormatError(
            f"{path}: OBJ line {number}: face index out of range: {index} with only "
            f"{n_vertices} vertices defined so far")
    return resolved


def _obj_bytes(mesh: TriangleMesh) -> bytes:
    lines = ["# written by ptpnet_core.mesh_io\n"]
    lines += [f"v {x!r} {y!r} {z!r}\n" for x, y, z in mesh.vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in mesh.faces.tolist()]
    return "".join(lines).encode("ascii")


# ---------------------------------------------------------------------------------------------
# STL


def _stl_mesh(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    n = struct.unpack_from("<I", data, 80)[0] if len(data) >= 84 else 0
    if len(data) >= 84 and len(data) == 84 + 50 * n:
        return _stl_binary(path, data, n)
    # A binary header may also start with "solid", so only a text body makes the file ascii.
    if data.lstrip()[:5].lower() == b"solid" and data.isascii():
        return _stl_ascii(path, data)
    if len(data) < 84:
        raise MeshFormatError(
            f"{path}: truncated binary STL: {len(data)} bytes, shorter than the 84-byte header")
    if len(data) < 84 + 50 * n:
        raise MeshFormatError(
            f"{path}: truncated binary STL: header says {n} triangles ({84 + 50 * n} bytes) "
            f"but the file has {len(data)} bytes")
    # Some writers pad the end; the triangles themselves are complete.
    return _stl_binary(path, data, n)


def _stl_binary(path: Path, data: bytes, n: int) -> tuple[np.ndarray, np.ndarray]:
    records = np.frombuffer(data, dtype=_STL_RECORD, count=n, offset=84)
    return _merge_corners(records["corners"].reshape(-1, 3).astype(np.float64))


def _stl_ascii(path: Path, data: bytes) -> tuple[np.ndarray, np.ndarray]:
    tokens = np.asarray(data.decode("ascii").split())
    lowered = np.char.lower(tokens) if len(tokens) else tokens
    at = np.nonzero(lowered == "vertex")[0]
    n_facets = int((lowered == "facet").sum())
    if len(at) != 3 * n_facets:
        raise MeshFormatError(
            f"{path}: bad ascii STL: {n_facets} facets but {len(at)} vertex lines "
            "(each facet needs exactly 3)")
    if len(at) and at[-1] + 3 >= len(tokens):
        raise MeshFormatError(f"{path}: truncated ascii STL: last vertex line is incomplete")
    words = tokens[at[:, None] + np.arange(1, 4)] if len(at) else np.zeros((0, 3), str)
    try:
        corners = words.astype(np.float64)
    except ValueError:
        bad = next(" ".join(w) for w in words if not all(_is_number(t) for t in w))
        raise MeshFormatError(
            f"{path}: non-numeric value in ascii STL vertex {bad!r}") from None
    return _merge_corners(corners.reshape(-1, 3))


def _merge_corners(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices from STL's (3F, 3) corner list: exact duplicates merge, vertices keep the
    order of their first appearance."""
    if len(corners) == 0:
        return corners, np.zeros((0, 3), dtype=np.int64)
    unique, first, inverse = np.unique(corners, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)].reshape(-1, 3)


def _stl_binary_bytes(mesh: TriangleMesh) -> bytes:
    records = np.zeros(len(mesh.faces), dtype=_STL_RECORD)
    records["normal"] = mesh.face_normals()
    records["corners"] = mesh.triangles
    header = b"binary STL written by ptpnet_core.mesh_io".ljust(80, b" ")
    return header + struct.pack("<I", len(mesh.faces)) + records.tobytes()


def _stl_ascii_bytes(mesh: TriangleMesh) -> bytes:
    lines = ["solid ptpnet\n"]
    for normal, tri in zip(mesh.face_normals().tolist(), mesh.triangles.tolist(), strict=True):
        lines.append(f"  facet normal {normal[0]!r} {normal[1]!r} {normal[2]!r}\n    outer loop\n")
        lines += [f"      vertex {x!r} {y!r} {z!r}\n" for x, y, z in tri]
        lines.append("    endloop\n  endfacet\n")
    lines.append("endsolid ptpnet\n")
    return "".join(lines).encode("ascii")
