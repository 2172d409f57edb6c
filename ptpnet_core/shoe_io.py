"""The shoe-model folder of DESIGN.md: reading, validating and writing it.

A folder ``<name>/`` holds ``shoe.yaml``, exactly one of ``mesh.ply``, ``mesh.obj`` or
``mesh.stl``, and optionally ``points.ply`` (a dense cloud on the surface). Mesh and point files
are in the shoe frame S (origin on the ground plane under the centre of the footprint, x
heel→toe, z up) and in the file's ``units`` (``m``, ``cm`` or ``mm``; converted to metres on
load). Every number inside ``shoe.yaml`` itself (``extent_m``, ``goal``) is in metres.

``shoe.yaml`` keys: ``name``, ``family``, ``units`` and ``goal: {position, finger_direction}``
are required; ``source``, ``licence``, ``notes``, ``extent_m`` and ``params`` (a generated
shoe's parameters) are optional. Every rule broken raises :class:`ShoeFormatError` naming the
file and the field.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import numpy as np
import yaml

from ptpnet_core.errors import MeshFormatError, ShoeFormatError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.mesh_io import read_mesh, read_points, write_mesh, write_points
from ptpnet_core.shoe import Shoe, ShoeGoal

SHOE_YAML = "shoe.yaml"
MESH_FILES = ("mesh.ply", "mesh.obj", "mesh.stl")
POINTS_FILE = "points.ply"
UNITS_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}
EXTENT_TOLERANCE_M = 0.005
GROUND_TOLERANCE_M = 0.01
POINTS_BOX_TOLERANCE_M = 0.01
# Plausible bounding box of any shoe in S (x length, y width, z height), metres.
SHOE_EXTENT_RANGE_M = ((0.08, 0.45), (0.03, 0.25), (0.02, 0.40))
SAMPLED_POINT_COUNT = 20_000

_REQUIRED_KEYS = ("name", "family", "units", "goal")
_OPTIONAL_KEYS = ("source", "licence", "notes", "extent_m", "params")
_GOAL_KEYS = ("position", "finger_direction")


def load_shoe(folder: str | Path) -> Shoe:
    """Read and validate a shoe-model folder.

    When ``points.ply`` is absent, :data:`SAMPLED_POINT_COUNT` points are sampled on the mesh
    with a seed derived from the shoe's name (:func:`point_seed`), so a load is repeatable.

    :param folder: the ``<name>/`` folder.
    :returns: the shoe, mesh and points in metres in S.
    :raises ShoeFormatError: on a missing or unreadable ``shoe.yaml``, a missing, ambiguous or
        malformed mesh file, a bad field (units, extent_m, goal, ...), a mesh whose extent
        disagrees with ``extent_m`` or is not shoe-sized, a mesh off the ground plane, a goal
        outside the mesh's bounding box, or a ``points.ply`` that does not fit the mesh.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ShoeFormatError(f"{folder}: not a shoe-model folder (no such directory)")
    yaml_path = folder / SHOE_YAML
    fields = _read_yaml(yaml_path)
    name = _string(yaml_path, fields, "name", required=True)
    family = _string(yaml_path, fields, "family", required=True)
    units = fields["units"]
    if not isinstance(units, str) or units not in UNITS_TO_M:  # a list or mapping is unhashable
        raise ShoeFormatError(
            f"{yaml_path}: units must be one of {', '.join(UNITS_TO_M)}, got {units!r}")
    scale = UNITS_TO_M[units]
    goal = _goal(yaml_path, fields["goal"])
    extent_m = _extent(yaml_path, fields.get("extent_m"))
    params = fields.get("params")
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise ShoeFormatError(
            f"{yaml_path}: params must be a mapping, got {type(params).__name__}")

    mesh_path = _mesh_file(folder)
    try:
        raw = read_mesh(mesh_path)
    except MeshFormatError as exc:
        raise ShoeFormatError(f"{folder}: unreadable mesh file: {exc}") from exc
    mesh = TriangleMesh(raw.vertices * scale, raw.faces)
    check_shoe_geometry(mesh, goal, str(mesh_path), units=units, file_extent=raw.extent(),
                        extent_m=extent_m, extent_source=str(yaml_path))

    points_path = folder / POINTS_FILE
    if points_path.exists():
        try:
            points = read_points(points_path) * scale
        except MeshFormatError as exc:
            raise ShoeFormatError(f"{folder}: unreadable point cloud: {exc}") from exc
        _check_points_fit(str(points_path), points, mesh)
    else:
        points = mesh.sample_points(SAMPLED_POINT_COUNT,
                                    np.random.default_rng(point_seed(name)))
    return Shoe(name=name, family=family, mesh=mesh, points=points, goal=goal,
                source=_string(yaml_path, fields, "source"),
                licence=_string(yaml_path, fields, "licence"),
                notes=_string(yaml_path, fields, "notes"), params=params)


def save_shoe(shoe: Shoe, folder: str | Path) -> Path:
    """Write ``shoe`` as a shoe-model folder: ``mesh.ply`` (binary, metres), ``points.ply`` and
    ``shoe.yaml`` (``units: m``, ``extent_m`` from the mesh, and ``params`` when not empty).

    The shoe is validated first (as :func:`load_shoe` would), so nothing is written for a shoe
    that could not be loaded back. ``shoe.yaml`` is written last, so a folder that has one is
    complete. Each file is replaced atomically.

    :param folder: the ``<name>/`` folder to create or overwrite (parents are created).
    :returns: ``folder`` as a Path.
    :raises ShoeFormatError: if the shoe breaks a rule of the format, its params hold values
        YAML cannot store, or the folder already holds a ``mesh.obj``/``mesh.stl`` that would
        make the mesh ambiguous.
    """
    folder = Path(folder)
    where = f"shoe {shoe.name!r}"
    if not isinstance(shoe.name, str) or not shoe.name:
        raise ShoeFormatError(f"shoe name must be a non-empty string, got {shoe.name!r}")
    check_shoe_geometry(shoe.mesh, shoe.goal, where)
    points = np.asarray(shoe.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ShoeFormatError(f"{where}: points must have shape (N, 3), N >= 1, got "
                              f"{points.shape}")
    if not np.isfinite(points).all():
        raise ShoeFormatError(f"{where}: points contain NaN or inf")
    _check_points_fit(where, points, shoe.mesh)
    params = _plain(where, "params", dict(shoe.params))
    document = {
        "name": shoe.name,
        "family": shoe.family,
        "source": shoe.source,
        "licence": shoe.licence,
        "units": "m",
        "extent_m": [float(v) for v in shoe.mesh.extent()],
        "goal": {"position": [float(v) for v in shoe.goal.position],
                 "finger_direction": [float(v) for v in shoe.goal.finger_direction]},
        "notes": shoe.notes,
    }
    if params:
        document["params"] = params

    if folder.exists() and not folder.is_dir():
        raise ShoeFormatError(f"{folder}: exists and is not a directory")
    others = [folder / n for n in MESH_FILES[1:] if (folder / n).exists()]
    if others:
        raise ShoeFormatError(
            f"{folder}: already holds {', '.join(p.name for p in others)}; remove it first, "
            "a shoe folder must have exactly one mesh file")
    folder.mkdir(parents=True, exist_ok=True)
    _replace(folder / MESH_FILES[0], lambda p: write_mesh(p, shoe.mesh))
    _replace(folder / POINTS_FILE, lambda p: write_points(p, points))
    text = yaml.safe_dump(document, sort_keys=False, allow_unicode=True)
    _replace(folder / SHOE_YAML, lambda p: p.write_text(text, encoding="utf-8"))
    return folder


def list_shoe_folders(root: str | Path) -> list[Path]:
    """The shoe-model folders directly under ``root`` (those holding a ``shoe.yaml``), sorted
    by name.

    :raises ShoeFormatError: if ``root`` is not a directory.
    """
    root = Path(root)
    if not root.is_dir():
        raise ShoeFormatError(f"{root}: not a directory of shoe-model folders")
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / SHOE_YAML).is_file())


def point_seed(name: str) -> int:
    """The seed for sampling a shoe's point cloud: a stable 64-bit hash of its name (Python's
    ``hash`` changes between runs, so it is not used)."""
    return int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")


def check_shoe_geometry(mesh: TriangleMesh, goal: ShoeGoal, where: str, *, units: str = "m",
                        file_extent: np.ndarray | None = None,
                        extent_m: np.ndarray | None = None, extent_source: str = "") -> None:
    """Check that a mesh in metres, in S, is shoe-sized, stands on the ground plane, agrees with
    a declared extent, and holds the goal inside its bounding box.

    :param where: what to name in messages (a file or a shoe).
    :param units: the units the mesh was stored in, for the hint when sizes are off.
    :param file_extent: (3,) extent in the file's own units (defaults to the mesh's).
    :param extent_m: (3,) declared extent in metres, checked within
        :data:`EXTENT_TOLERANCE_M` when given.
    :param extent_source: what declared ``extent_m`` (for messages).
    :raises ShoeFormatError: naming ``where`` and what was wrong.
    """
    extent = mesh.extent()
    if file_extent is None:
        file_extent = extent
    if extent_m is not None and (np.abs(extent - extent_m) > EXTENT_TOLERANCE_M).any():
        hint = _unit_hint(file_extent, units, lambda e: bool(
            (np.abs(e - extent_m) <= np.maximum(EXTENT_TOLERANCE_M, 0.1 * extent_m)).all()))
        raise ShoeFormatError(
            f"{where}: mesh extent {_fmt(extent)} m (units: {units}) does not match extent_m "
            f"{_fmt(extent_m)} m in {extent_source} (tolerance {EXTENT_TOLERANCE_M} m){hint}")
    for axis, (lo, hi) in zip("xyz", SHOE_EXTENT_RANGE_M, strict=True):
        value = extent["xyz".index(axis)]
        if not lo <= value <= hi:
            hint = _unit_hint(file_extent, units, _shoe_sized)
            raise ShoeFormatError(
                f"{where}: mesh extent {_fmt(extent)} m (units: {units}) is not shoe-sized: "
                f"{axis} is {value:.4g} m, expected {lo}–{hi} m "
                f"(x length {SHOE_EXTENT_RANGE_M[0]}, y width {SHOE_EXTENT_RANGE_M[1]}, "
                f"z height {SHOE_EXTENT_RANGE_M[2]}){hint}")
    lo, hi = mesh.bounds()
    if abs(lo[2]) > GROUND_TOLERANCE_M:
        raise ShoeFormatError(
            f"{where}: mesh is not on the ground plane: min z is {lo[2]:.4g} m, expected "
            f"within {GROUND_TOLERANCE_M} m of 0 (the shoe frame S has its origin on the "
            "ground)")
    outside = (goal.position < lo - 1e-9) | (goal.position > hi + 1e-9)
    if outside.any():
        axis = "xyz"[int(np.nonzero(outside)[0][0])]
        raise ShoeFormatError(
            f"{where}: goal.position {_fmt(goal.position)} m lies outside the mesh's bounding "
            f"box [{_fmt(lo)}, {_fmt(hi)}] m (along {axis})")


def _shoe_sized(extent: np.ndarray) -> bool:
    return all(lo <= v <= hi for v, (lo, hi) in zip(extent, SHOE_EXTENT_RANGE_M, strict=True))


def _unit_hint(file_extent: np.ndarray, units: str, fits) -> str:
    """``"; looks like millimetres: set units: mm"`` when reading the file in another unit would
    satisfy ``fits``, else empty."""
    for other, scale in UNITS_TO_M.items():
        if other != units and fits(np.asarray(file_extent) * scale):
            return f"; looks like {UNIT_NAMES[other]}: set units: {other}"
    return ""


def _check_points_fit(where: str, points: np.ndarray, mesh: TriangleMesh) -> None:
    lo, hi = mesh.bounds()
    overshoot = max(float((lo - points.min(axis=0)).max()), float((points.max(axis=0) - hi).max()))
    if overshoot > POINTS_BOX_TOLERANCE_M:
        raise ShoeFormatError(
            f"{where}: points reach {overshoot:.4g} m outside the mesh's bounding box "
            f"(tolerance {POINTS_BOX_TOLERANCE_M} m); are they in the same units and frame?")


def _read_yaml(yaml_path: Path) -> dict:
    if not yaml_path.is_file():
        raise ShoeFormatError(f"{yaml_path.parent}: missing {SHOE_YAML}")
    try:
        fields = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ShoeFormatError(f"{yaml_path}: unreadable YAML: {exc}") from exc
    if not isinstance(fields, dict):
        raise ShoeFormatError(
            f"{yaml_path}: expected a mapping of fields, got {type(fields).__name__}")
    unknown = sorted(str(k) for k in fields if k not in _REQUIRED_KEYS + _OPTIONAL_KEYS)
    if unknown:
        raise ShoeFormatError(
            f"{yaml_path}: unknown field(s) {', '.join(unknown)}; allowed: "
            f"{', '.join(_REQUIRED_KEYS + _OPTIONAL_KEYS)}")
    missing = [k for k in _REQUIRED_KEYS if k not in fields]
    if missing:
        raise ShoeFormatError(f"{yaml_path}: missing field(s) {', '.join(missing)}")
    return fields


def _string(yaml_path: Path, fields: dict, key: str, *, required: bool = False) -> str:
    value = fields.get(key)
    if value is None and not required:
        return ""
    if not isinstance(value, str) or (required and not value.strip()):
        raise ShoeFormatError(f"{yaml_path}: {key} must be a non-empty string, got {value!r}"
                              if required else
                              f"{yaml_path}: {key} must be a string, got {value!r}")
    return value


def _vector3(yaml_path: Path, field: str, value) -> np.ndarray:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(v) for v in value)):
        raise ShoeFormatError(f"{yaml_path}: {field} must be a list of 3 finite numbers, "
                              f"got {value!r}")
    return np.asarray(value, dtype=np.float64)


def _goal(yaml_path: Path, value) -> ShoeGoal:
    if not isinstance(value, dict):
        raise ShoeFormatError(
            f"{yaml_path}: goal must be a mapping with position and finger_direction, "
            f"got {value!r}")
    keys = set(value)
    if keys != set(_GOAL_KEYS):
        problems = [f"missing {k}" for k in _GOAL_KEYS if k not in keys]
        problems += [f"unknown {k}" for k in sorted(map(str, keys - set(_GOAL_KEYS)))]
        raise ShoeFormatError(
            f"{yaml_path}: goal must have exactly position and finger_direction "
            f"({', '.join(problems)})")
    position = _vector3(yaml_path, "goal.position", value["position"])
    direction = _vector3(yaml_path, "goal.finger_direction", value["finger_direction"])
    try:
        return ShoeGoal(position, direction)
    except ShoeFormatError as exc:
        raise ShoeFormatError(f"{yaml_path}: {exc}") from exc


def _extent(yaml_path: Path, value) -> np.ndarray | None:
    if value is None:
        return None
    extent = _vector3(yaml_path, "extent_m", value)
    if (extent <= 0).any():
        raise ShoeFormatError(f"{yaml_path}: extent_m must be positive, got {value!r}")
    return extent


def _mesh_file(folder: Path) -> Path:
    present = [folder / n for n in MESH_FILES if (folder / n).exists()]
    if not present:
        raise ShoeFormatError(
            f"{folder}: missing mesh file (expected one of {', '.join(MESH_FILES)})")
    if len(present) > 1:
        raise ShoeFormatError(
            f"{folder}: ambiguous mesh: found {', '.join(p.name for p in present)}; keep one")
    return present[0]


def _plain(where: str, field: str, value):
    """``value`` as plain YAML data (numpy scalars and arrays become Python numbers and lists).

    :raises ShoeFormatError: on anything YAML cannot store safely.
    """
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(where, f"{field}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, dict):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ShoeFormatError(f"{where}: {field} keys must be strings, got {key!r}")
            out[key] = _plain(where, f"{field}.{key}", item)
        return out
    raise ShoeFormatError(
        f"{where}: {field} holds a {type(value).__name__}, which shoe.yaml cannot store "
        "(use numbers, strings, lists and mappings)")


def _replace(path: Path, write) -> None:
    """Write through a temporary sibling and rename, so a crash never leaves a half file."""
    temporary = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def _fmt(vector: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in np.asarray(vector, dtype=float)) + "]"
