"""The hook tool: an L-shaped round rod, its tool frame E, its collision spheres and its mesh.

Geometry in the tool frame E (metres): the rod's centreline lies in the x–z plane of E. A
straight **shaft** runs along z from the flange down to the **bend**, a quarter circle of
centreline radius R about the centre of curvature c = (R − r)/√2 · (1, 0, 1), which turns it
into a straight **finger** along +x ending in a hemispherical tip. E's origin is the **catch
point**: the rod surface point on the inside of the bend at the bend's middle, at distance
R − r from c, which is where a lifted shoe's material comes to rest. z of E points up the shaft
toward the flange, x along the finger toward the tip.

``T_flange_E`` (4×4) maps points in E to the robot's tool-flange frame (z out of the flange).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ptpnet_core.errors import ConfigError
from ptpnet_core.mesh import TriangleMesh
from ptpnet_core.paths import config_dir
from ptpnet_core.se3 import euler_zyx_to_matrix, is_rotation, make_transform

#: Names of the rod's parts, indexed by the values of :attr:`Hook.part_of_sphere`.
PARTS = ("shaft", "bend", "finger")
SHAFT, BEND, FINGER = 0, 1, 2

_FIELDS = ("rod_radius_m", "shaft_length_m", "bend_radius_m", "finger_length_m",
           "sphere_spacing_m", "mount")


@dataclass(frozen=True, eq=False)
class Hook:
    """An L-shaped round-rod hook (see the module docstring for the frame E).

    :param rod_radius_m: radius r of the rod.
    :param shaft_length_m: straight shaft from the flange face to the start of the bend.
    :param bend_radius_m: centreline radius R of the 90° bend, greater than r.
    :param finger_length_m: straight finger from the end of the bend to the centre of the
        hemispherical tip.
    :param sphere_spacing_m: largest spacing of collision-sphere centres along the centreline,
        at most r / 2.
    :param T_flange_E: (4, 4) rigid transform from E to the tool flange.
    :raises ConfigError: naming the field that is out of range.
    """

    rod_radius_m: float
    shaft_length_m: float
    bend_radius_m: float
    finger_length_m: float
    sphere_spacing_m: float
    T_flange_E: np.ndarray

    def __post_init__(self) -> None:
        for name in _FIELDS[:5]:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"hook {name} must be a number, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"hook {name} must be a positive finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        r = self.rod_radius_m
        if r > 0.05:
            raise ConfigError(f"hook rod_radius_m must be at most 0.05 m, got {r}")
        if self.bend_radius_m <= r:
            raise ConfigError(
                f"hook bend_radius_m must exceed rod_radius_m ({r}) so the bend does not fold "
                f"into itself, got {self.bend_radius_m}")
        if self.sphere_spacing_m > r / 2 + 1e-12:
            raise ConfigError(
                f"hook sphere_spacing_m must be at most rod_radius_m / 2 = {r / 2}, got "
                f"{self.sphere_spacing_m}")
        T = np.array(self.T_flange_E, dtype=np.float64)
        if (T.shape != (4, 4) or not np.isfinite(T).all() or not is_rotation(T[:3, :3], 1e-6)
                or not np.allclose(T[3], [0, 0, 0, 1])):
            raise ConfigError(f"hook mount T_flange_E must be a finite rigid 4x4 transform, got "
                              f"{self.T_flange_E!r}")
        T.setflags(write=False)
        object.__setattr__(self, "T_flange_E", T)

    # -- centreline ---------------------------------------------------------------------------

    def bend_centre(self) -> np.ndarray:
        """(3,) centre of curvature c of the bend in E."""
        a = (self.bend_radius_m - self.rod_radius_m) / math.sqrt(2.0)
        return np.array([a, 0.0, a])

    def shaft_top(self) -> np.ndarray:
        """(3,) centreline point where the shaft meets the flange face, in E."""
        c = self.bend_centre()
        return np.array([c[0] - self.bend_radius_m, 0.0, c[2] + self.shaft_length_m])

    def finger_tip(self) -> np.ndarray:
        """(3,) centre of the finger's hemispherical tip, in E (the rod ends r beyond it)."""
        c = self.bend_centre()
        return np.array([c[0] + self.finger_length_m, 0.0, c[2] - self.bend_radius_m])

    def _segment_counts(self, spacing_m: float) -> tuple[int, int, int]:
        bend_length = self.bend_radius_m * math.pi / 2
        return tuple(max(1, math.ceil(length / spacing_m - 1e-9)) for length in
                     (self.shaft_length_m, bend_length, self.finger_length_m))

    def _sample(self, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Centreline points from the shaft top to the finger tip, consecutive points at most
        ``spacing_m`` apart along the curve, with the part index of each."""
        if not (math.isfinite(spacing_m) and spacing_m > 0):
            raise ConfigError(f"centreline spacing must be a positive number, got {spacing_m!r}")
        n_shaft, n_bend, n_finger = self._segment_counts(spacing_m)
        c = self.bend_centre()
        R = self.bend_radius_m
        top, tip = self.shaft_top(), self.finger_tip()
        # Each part owns its end point, so junction points appear once.
        s = np.linspace(0.0, 1.0, n_shaft + 1)
        shaft = top + s[:, None] * np.array([0.0, 0.0, -self.shaft_length_m])
        phi = np.linspace(0.0, math.pi / 2, n_bend + 1)[1:]
        bend = c + R * np.stack([-np.cos(phi), np.zeros_like(phi), -np.sin(phi)], axis=1)
        s = np.linspace(0.0, 1.0, n_finger + 1)[1:]
        finger = (tip - [self.finger_length_m, 0.0, 0.0]) + s[:, None] * np.array(
            [self.finger_length_m, 0.0, 0.0])
        points = np.concatenate([shaft, bend, finger])
        parts = np.repeat(np.array([SHAFT, BEND, FINGER], dtype=np.int64),
                          [len(shaft), len(bend), len(finger)])
        return points, parts

    def centreline(self, spacing_m: float) -> np.ndarray:
        """(K, 3) centreline points in E, from the shaft top to the finger-tip centre,
        consecutive points at most ``spacing_m`` apart along the curve (segment ends included).

        :raises ConfigError: if ``spacing_m`` is not positive.
        """
        return self._sample(spacing_m)[0]

    # -- collision model ----------------------------------------------------------------------

    def collision_spheres(self) -> tuple[np.ndarray, float]:
        """The rod as a union of spheres: (K, 3) centres on the centreline in E, spaced at most
        ``sphere_spacing_m`` apart, and their common radius (the rod radius) in metres.

        The union lies inside the rod (with the flange end rounded instead of flat) and every
        rod point lies within :meth:`coverage_gap_m` of it.
        """
        return self._sample(self.sphere_spacing_m)[0], self.rod_radius_m

    @property
    def part_of_sphere(self) -> np.ndarray:
        """(K,) int64 part index (``PARTS``: 0 shaft, 1 bend, 2 finger) of each collision
        sphere, in the order of :meth:`collision_spheres`."""
        return self._sample(self.sphere_spacing_m)[1]

    def finger_points(self) -> np.ndarray:
        """(K_f, 3) collision-sphere centres on the finger, in E, from the bend to the tip."""
        points, parts = self._sample(self.sphere_spacing_m)
        return points[parts == FINGER]

    def coverage_gap_m(self) -> float:
        """How far a rod point can lie outside the union of collision spheres, in metres.

        Between two centres a distance s apart on a straight part, the surface point halfway
        is sqrt(r² + (s/2)²) from both; on the bend (centres an angle Δ apart on the circle of
        radius R) the worst point is on the outside, sqrt((R+r)² + R² − 2R(R+r)cos(Δ/2)) from
        both. The gap is the largest of these minus r (0.14 mm for the default hook).
        """
        r, R = self.rod_radius_m, self.bend_radius_m
        n_shaft, n_bend, n_finger = self._segment_counts(self.sphere_spacing_m)
        straight = [math.hypot(r, length / n / 2) - r for length, n in
                    ((self.shaft_length_m, n_shaft), (self.finger_length_m, n_finger))]
        half = math.pi / 2 / n_bend / 2
        bend = math.sqrt((R + r) ** 2 + R ** 2 - 2 * R * (R + r) * math.cos(half)) - r
        return max(*straight, bend)

    def max_radius_m(self) -> float:
        """Largest distance from E's origin of any point of the collision-sphere union, in
        metres: an upper bound for the rod itself (whose flat flange end the top sphere overhangs
        by r). A rotation by θ about an axis through E's origin moves no point of the hook's
        collision model by more than θ times this."""
        centres, radius = self.collision_spheres()
        return float(np.linalg.norm(centres, axis=1).max() + radius)

    # -- drawing ------------------------------------------------------------------------------

    def surface_mesh(self, around: int = 24, bend_rings: int = 16, tip_rings: int = 6
                     ) -> TriangleMesh:
        """A closed, outward-oriented triangle mesh of the rod in E: a tube of ``around``-gons
        along the centreline, a flat disc at the flange end and a hemisphere at the tip.

        :raises ConfigError: if a resolution is too small.
        """
        if around < 3 or bend_rings < 1 or tip_rings < 1:
            raise ConfigError(f"surface_mesh needs around >= 3, bend_rings >= 1, tip_rings >= 1, "
                              f"got {around}, {bend_rings}, {tip_rings}")
        r, R = self.rod_radius_m, self.bend_radius_m
        c = self.bend_centre()
        phi = np.linspace(0.0, math.pi / 2, bend_rings + 1)
        # Ring centres, tangents (direction of travel from the flange to the tip) and radii.
        centres = [self.shaft_top()]
        tangents = [np.array([0.0, 0.0, -1.0])]
        for p in phi:
            centres.append(c + R * np.array([-math.cos(p), 0.0, -math.sin(p)]))
            tangents.append(np.array([math.sin(p), 0.0, -math.cos(p)]))
        tip = self.finger_tip()
        x = np.array([1.0, 0.0, 0.0])
        centres.append(tip)
        tangents.append(x)
        radii = [r] * len(centres)
        for alpha in np.linspace(0.0, math.pi / 2, tip_rings + 1)[1:-1]:
            centres.append(tip + r * math.sin(alpha) * x)
            tangents.append(x)
            radii.append(r * math.cos(alpha))
        # n1 is normal to the bend's plane; with n2 = t × n1 each ring runs counter-clockwise
        # about its tangent, so the quads below face outward.
        n1 = np.array([0.0, 1.0, 0.0])
        ang = np.linspace(0.0, 2 * math.pi, around, endpoint=False)
        rings = [ctr + rad * (np.cos(ang)[:, None] * n1 + np.sin(ang)[:, None] * np.cross(t, n1))
                 for ctr, t, rad in zip(centres, tangents, radii, strict=True)]
        vertices = [*rings, self.shaft_top()[None], (tip + r * x)[None]]
        vertices = np.concatenate(vertices)
        n_rings = len(rings)
        top_centre, pole = n_rings * around, n_rings * around + 1
        k = np.arange(around)
        k1 = (k + 1) % around
        faces = [np.stack([np.full(around, top_centre), k1, k], axis=1)]
        for i in range(n_rings - 1):
            a, b = i * around, (i + 1) * around
            faces.append(np.stack([a + k, a + k1, b + k1], axis=1))
            faces.append(np.stack([a + k, b + k1, b + k], axis=1))
        last = (n_rings - 1) * around
        faces.append(np.stack([last + k, last + k1, np.full(around, pole)], axis=1))
        return TriangleMesh(vertices, np.concatenate(faces))


def _number(data: dict, name: str, path: Path) -> float:
    value = data[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path}: hook field '{name}' must be a number, got {value!r}")
    return float(value)


def _triple(mount: dict, name: str, path: Path) -> np.ndarray:
    value = mount.get(name)
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(v) for v in value)):
        raise ConfigError(f"{path}: hook field 'mount.{name}' must be a list of 3 finite numbers, "
                          f"got {value!r}")
    return np.array(value, dtype=np.float64)


def load_hook(path: str | Path | None = None) -> Hook:
    """Read a hook description (default ``config_dir()/hook.yaml``).

    :raises ConfigError: if the file is missing or unreadable, or a field is missing, unknown,
        of the wrong type or out of range (the message names the field).
    """
    path = Path(path) if path is not None else config_dir() / "hook.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read hook file {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"hook file {path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"hook file {path} must hold a mapping, got {type(data).__name__}")
    missing = [f for f in _FIELDS if f not in data]
    if missing:
        raise ConfigError(f"{path}: hook field(s) missing: {', '.join(missing)}")
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"{path}: unknown hook field(s): {', '.join(unknown)}; expected "
                          f"{', '.join(_FIELDS)}")
    mount = data["mount"]
    if not isinstance(mount, dict) or set(mount) != {"xyz", "rpy"}:
        raise ConfigError(f"{path}: hook field 'mount' must be a mapping with keys xyz and rpy, "
                          f"got {mount!r}")
    xyz = _triple(mount, "xyz", path)
    roll, pitch, yaw = _triple(mount, "rpy", path)
    T = make_transform(euler_zyx_to_matrix(yaw, pitch, roll), xyz)
    try:
        return Hook(**{name: _number(data, name, path) for name in _FIELDS[:5]}, T_flange_E=T)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
