"""The success judge: did an executed hook path pick the shoe, and if not, how did it fail?

The paper counts a pick as successful when, at the end of the robot's motion, the shoe has been
lifted completely off the table and hangs stably on the hook, and neither shoe nor hook was
damaged on the way (Problem Statement; Experiments). The judge decides this kinematically from
the shoe's mesh, its signed distance field and the hook's collision spheres; the shoe does not
move while the hook approaches it. All tolerances live in ``config/judge.yaml``
(:class:`JudgeConfig`); ``docs/judge.md`` explains the criterion with pictures.

Inputs: ``path_W`` is the executed path of the hook frame E in the world frame W, whose plane
z = 0 is the table top; ``T_W_shoe`` places the shoe frame S in W. The judge works in S (it maps
the path by ``inv(T_W_shoe)``) except for the table and for gravity, which are vertical in W.
Before anything else the path is re-densified with :func:`densify_waypoints` so that no hook
point moves more than ``max_step_m`` between judged poses, whatever the caller's sampling.

The criterion, in order (the first failure names the outcome):

1. **Segmentation.** The *lift* is the longest suffix of the path on which every step rises and
   is within ``lift_max_tilt_deg`` of vertical (pure rotations and stops count as rising); it
   must raise the catch point (E's origin) by at least ``lift_min_fraction · nominal_lift_m``
   (the paper's lift is 0.20 m straight up). The *approach* is everything before it; the
   *end of approach* is the pose where the lift begins (``end_of_approach_index``, an index of
   the caller's ``path_W``). A path without such a lift is judged on its whole length and fails
   with NO_ENGAGEMENT, since nothing lifts the shoe.
2. **Approach.** No collision sphere may penetrate the shoe by more than ``shoe_tolerance_m``
   (2 mm: the upper is soft, and the mesh and grid are samples) → PENETRATES_SHOE, nor reach
   below the table top by more than ``table_tolerance_m`` (1 mm) → HITS_TABLE; whichever happens
   first along the path is reported.
3. **End of approach.** The catch point and the finger tip must lie in air inside the shoe's
   cavity: outside material, and rays from each along −x, +y, −y and −z of S all hit the shoe
   within its bounding-box diagonal (material behind, on the sides and below;
   ``CAVITY_DIRECTIONS``) → else NEAR_MISS, the paper's "near miss".
4. **Lift and engagement.** Along the lift the shoe stays put until the bend or the finger
   first touches shoe material from below: a sphere whose clearance is at most
   ``contact_tolerance_m`` where the field's unit gradient, in W, has z < ``engage_normal_z``
   (the surface faces down). That pose is the engagement; ``engage_height_m`` is how far the
   catch point had risen from the end of approach. No such pose → NO_ENGAGEMENT.
5. **Hang.** At engagement the shoe swings about the contact point until its centre of mass
   (the volume centroid of the closed mesh, uniform density) lies straight below it: the shoe is
   turned by the smallest rotation that takes the contact→centroid direction to −z, followed in
   1° steps, and stops early where it would press onto the hook by more than
   ``shoe_tolerance_m`` (it then rests on the hook at a second point, e.g. a vamp lying along
   the finger); then it rides with the hook to the end of the path. There it must hang at
   least ``table_clearance_m`` above the table; if it does not, the hook caught it too late in
   the lift (within the height the hanging shoe needs to clear the table) → NO_ENGAGEMENT. It
   must also stay captured, judged in the swung shoe's frame at the end pose → else SLIPS_OFF:

   - the finger is under the shoe: at least ``capture_length_m`` of the finger has shoe
     material straight above it (world up) within ``capture_height_m`` (a finger that holds
     the shoe by its last few millimetres loses it as the shoe swings);
   - the finger is between the shoe's sides: rays along ±y of S from the finger tip and the
     finger's middle both hit the shoe;
   - if the finger points down by more than ``slide_angle_deg``, the shoe would slide off its
     tip unless material lies ahead of the tip along the finger within ``capture_height_m``.

   Otherwise the outcome is PICKED.

Bad input (wrong shapes, NaN or inf, non-rigid transforms, fewer than 2 poses) is a BAD_INPUT
verdict with a message; :func:`judge_pick` raises only on programming errors.
"""

from __future__ import annotations

import enum
import itertools
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import yaml

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, GeometryError
from ptpnet_core.mesh import TriangleMesh

# Rays start this far past their origin so that a point lying on the surface does not hit it.
_RAY_START_M = 1e-6
# Tolerance on "rises" when segmenting: float noise of interpolated poses, not a design choice.
_RISE_EPS_M = 1e-9
# Ray casting works on blocks of rays so that (rays × faces) temporaries stay small.
_RAY_BLOCK_ELEMENTS = 2_000_000
# The hanging shoe's swing is followed in steps this small to find where the hook stops it.
_SWING_STEP_RAD = math.radians(1.0)

#: The cavity test's rays, in S: at the end of the approach the catch point and the finger tip
#: must meet shoe material behind them (toward the heel), on both sides and below. Not ahead
#: (+x, toward the toe): a high heel's footbed falls from the heel seat, 70-95 mm up, to the
#: forefoot, so a level ray from its heel cup runs above the footbed and leaves over the toe
#: box unless it grazes the footbed's crest, which at one heel-cup pose flipped the verdict ten
#: times within +-15 mm of height (2026-12-25, docs/judge.md). Whether the hook then holds the
#: shoe is the lift's, the hang's and the capture's to decide.
CAVITY_DIRECTIONS = {"-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
                     "-z": (0.0, 0.0, -1.0)}


class Outcome(enum.Enum):
    """How a pick attempt ended."""

    PICKED = "picked"
    PENETRATES_SHOE = "penetrates_shoe"
    HITS_TABLE = "hits_table"
    NEAR_MISS = "near_miss"
    NO_ENGAGEMENT = "no_engagement"
    SLIPS_OFF = "slips_off"
    BAD_INPUT = "bad_input"
    #: Not executed: the refined approach would still pass inside the shoe surface the camera
    #: sees (``ptpnet_core.refine.rejection``). The cell and the evaluation give it; the judge
    #: never does.
    UNSAFE_APPROACH = "unsafe_approach"


@dataclass(frozen=True)
class JudgeConfig:
    """Tolerances of the success criterion (see the module docstring); metres and degrees.

    :raises ConfigError: on a value out of range, naming the field.
    """

    max_step_m: float = 0.002
    shoe_tolerance_m: float = 0.002
    table_tolerance_m: float = 0.001
    nominal_lift_m: float = 0.20
    lift_min_fraction: float = 0.5
    lift_max_tilt_deg: float = 30.0
    contact_tolerance_m: float = 0.001
    engage_normal_z: float = -0.3
    capture_height_m: float = 0.04
    capture_length_m: float = 0.015
    table_clearance_m: float = 0.005
    slide_angle_deg: float = 25.0
    sdf_voxel_m: float = 0.002

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ConfigError(f"judge.{f.name} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        positive = ("max_step_m", "nominal_lift_m", "capture_height_m", "capture_length_m",
                    "sdf_voxel_m")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"judge.{name} must be > 0, got {getattr(self, name)}")
        for name in ("shoe_tolerance_m", "table_tolerance_m", "contact_tolerance_m",
                     "table_clearance_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"judge.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.lift_min_fraction <= 1:
            raise ConfigError(
                f"judge.lift_min_fraction must lie in (0, 1], got {self.lift_min_fraction}")
        if not -1 < self.engage_normal_z < 0:
            raise ConfigError(
                f"judge.engage_normal_z must lie in (-1, 0), got {self.engage_normal_z}")
        for name in ("lift_max_tilt_deg", "slide_angle_deg"):
            if not 0 <= getattr(self, name) < 90:
                raise ConfigError(f"judge.{name} must lie in [0, 90), got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, data: dict) -> JudgeConfig:
        """Build from a mapping; unknown keys are an error so that typos do not pass silently.

        :raises ConfigError: on unknown keys or bad values.
        """
        if not isinstance(data, dict):
            raise ConfigError(f"judge config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown judge config keys {unknown}; known: {sorted(known)}")
        return cls(**data)


def load_judge_config(path: str | Path | None = None) -> JudgeConfig:
    """The ``judge:`` section of ``config/judge.yaml`` (or of the YAML file at ``path``).

    :raises ConfigError: if the file is missing, malformed or holds bad values.
    """
    return JudgeConfig.from_dict(load_judge_yaml(path).get("judge", {}))


def load_judge_yaml(path: str | Path | None = None) -> dict:
    """The whole of ``config/judge.yaml`` (or ``path``) as a mapping.

    :raises ConfigError: if the file is missing or not a YAML mapping.
    """
    if path is None:
        from ptpnet_core.paths import config_dir

        path = config_dir() / "judge.yaml"
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read judge config {path}: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"judge config {path} is not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"judge config {path} must hold a mapping, got {type(data).__name__}")
    return data


@dataclass(frozen=True)
class Verdict:
    """The judge's answer for one executed path.

    :param success: True exactly when ``outcome`` is PICKED.
    :param outcome: how the attempt ended.
    :param message: one human-readable line with the deciding numbers.
    :param max_penetration_m: deepest penetration of the shoe on the judged approach (≥ 0).
    :param max_table_penetration_m: deepest reach below the table top on the approach (≥ 0).
    :param end_of_approach_index: index in ``path_W`` where the lift begins (None if no lift).
    :param engage_height_m: rise of the catch point from the end of approach to engagement.
    :param contact_point_m: (3,) where the hook touches the shoe at engagement, in S, metres.
    :param hang_angle_rad: how far the shoe swings about the contact when it hangs.
    :param shoe_clearance_m: lowest point of the hanging shoe above the table at the end.
    """

    success: bool
    outcome: Outcome
    message: str
    max_penetration_m: float | None = None
    max_table_penetration_m: float | None = None
    end_of_approach_index: int | None = None
    engage_height_m: float | None = None
    contact_point_m: tuple[float, float, float] | None = None
    hang_angle_rad: float | None = None
    shoe_clearance_m: float | None = None

    def to_dict(self) -> dict:
        """Plain JSON-ready data (the outcome as its lower-case name)."""
        data = asdict(self)
        data["outcome"] = self.outcome.value
        return data


def _fail(outcome: Outcome, message: str, **figures) -> Verdict:
    return Verdict(success=False, outcome=outcome, message=message, **figures)


# ---------------------------------------------------------------------------------------------
# Hook geometry


@dataclass(frozen=True, eq=False)
class _HookModel:
    """The hook as the judge needs it, all in E: collision spheres with part labels, and the
    largest distance of any hook point from E's origin."""

    centres: np.ndarray  # (K, 3)
    radius: float
    catching: np.ndarray  # (K,) bool: bend or finger
    finger: np.ndarray  # (K,) bool
    reach_m: float

    @property
    def finger_spacing_m(self) -> float:
        """Length of finger each finger sphere stands for (the finger's span over its count)."""
        finger = self.centres[self.finger]
        return float(np.ptp(finger[:, 0])) / max(len(finger) - 1, 1)

    @property
    def finger_tip(self) -> np.ndarray:
        """(3,) the finger sphere farthest along the finger (E's x)."""
        finger = self.centres[self.finger]
        return finger[np.argmax(finger[:, 0])]

    @property
    def finger_middle(self) -> np.ndarray:
        """(3,) the finger sphere nearest the middle of the finger's span along x."""
        finger = self.centres[self.finger]
        middle = 0.5 * (finger[:, 0].min() + finger[:, 0].max())
        return finger[np.argmin(np.abs(finger[:, 0] - middle))]


def _hook_model(hook) -> _HookModel:
    from ptpnet_core.hook import BEND, FINGER

    centres, radius = hook.collision_spheres()
    parts = np.asarray(hook.part_of_sphere)
    finger = parts == FINGER
    if not finger.any():
        raise GeometryError("the hook has no collision spheres on its finger")
    return _HookModel(np.asarray(centres, dtype=np.float64), float(radius),
                      np.isin(parts, (BEND, FINGER)), finger, hook.max_radius_m())


def _motion_bound(T_a: np.ndarray, T_b: np.ndarray, reach_m: float) -> float:
    """Upper bound on how far any point within ``reach_m`` of E's origin moves from ``T_a`` to
    ``T_b`` along ``se3.interpolate_poses``: |Δt| + reach·Δθ (see ``ptpnet_core.rrt``)."""
    dt = float(np.linalg.norm(T_b[:3, 3] - T_a[:3, 3]))
    dtheta = float(se3.rotation_angle(T_a[:3, :3].T @ T_b[:3, :3]))
    # 1.001: slerp's linear fallback for tiny turns has a slightly uneven rate (see rrt.py).
    return dt + 1.001 * reach_m * dtheta


def _densify(poses: np.ndarray, reach_m: float, max_step_m: float) -> tuple[np.ndarray,
                                                                           np.ndarray]:
    """Dense poses and, for each input pose, its index in the dense array."""
    out = [poses[:1]]
    index = [0]
    for T_a, T_b in itertools.pairwise(poses):
        n = max(1, math.ceil(_motion_bound(T_a, T_b, reach_m) / max_step_m))
        s = np.arange(1, n + 1) / n
        out.append(se3.interpolate_poses(T_a, T_b, s))
        index.append(index[-1] + n)
    return np.concatenate(out), np.asarray(index)


def densify_waypoints(waypoints: np.ndarray, hook, max_step_m: float) -> np.ndarray:
    """The executed dense path through the waypoints, by ``se3.interpolate_poses`` between each
    pair, with enough poses that no point of the hook moves more than ``max_step_m`` between
    consecutive poses. Every waypoint is kept (the first and last exactly).

    :param waypoints: (N, 4, 4) poses of E in any frame, N ≥ 1.
    :param hook: the hook (its surface and collision spheres bound how far its points move).
    :param max_step_m: largest step of any hook point, metres, > 0.
    :returns: (K, 4, 4) poses, K ≥ N.
    :raises GeometryError: on wrong shapes, NaN/inf or non-rigid poses, or a step ≤ 0.
    """
    waypoints = _check_poses(waypoints, "waypoints")
    if not max_step_m > 0:
        raise GeometryError(f"max_step_m must be > 0, got {max_step_m}")
    dense, _ = _densify(waypoints, hook.max_radius_m(), max_step_m)
    return dense


def _check_poses(poses, what: str, min_count: int = 1) -> np.ndarray:
    """(N, 4, 4) float64 rigid transforms, or a GeometryError naming what is wrong."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise GeometryError(f"{what} must have shape (N, 4, 4), got {poses.shape}")
    if len(poses) < min_count:
        raise GeometryError(f"{what} needs at least {min_count} poses, got {len(poses)}")
    _check_rigid(poses, what)
    return poses


def _check_rigid(T: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(T).all(axis=(-1, -2))
    if bad.any():
        raise GeometryError(f"{what} holds NaN or inf (pose {int(np.flatnonzero(bad)[0])})")
    bottom = np.abs(T[..., 3, :] - [0, 0, 0, 1]).max(axis=-1) > 1e-9
    not_rot = ~se3.is_rotation(T[..., :3, :3], tol=1e-5)
    bad = bottom | not_rot
    if bad.any():
        k = int(np.flatnonzero(bad.reshape(-1))[0])
        R = T.reshape(-1, 4, 4)[k, :3, :3]
        raise GeometryError(
            f"{what} is not a rigid transform (pose {k}: det R = {np.linalg.det(R):.4g}, "
            f"|RᵀR − I| = {np.abs(R.T @ R - np.eye(3)).max():.2g}, bottom row "
            f"{T.reshape(-1, 4, 4)[k, 3].tolist()}; expected a rotation and [0, 0, 0, 1])")


# ---------------------------------------------------------------------------------------------
# Shoe geometry


def cast_rays(mesh: TriangleMesh, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distance along each ray to its first hit on the mesh (Möller–Trumbore), inf for a miss.

    :param origins: (R, 3) ray origins, metres, in the mesh's frame.
    :param directions: (R, 3) unit directions in the same frame.
    :returns: (R,) distances in metres (hits closer than 1 µm are ignored).
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    tri = mesh.triangles
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    out = np.full(len(origins), np.inf)
    block = max(1, _RAY_BLOCK_ELEMENTS // max(1, len(tri)))
    for start in range(0, len(origins), block):
        o = origins[start:start + block, None, :]
        d = directions[start:start + block, None, :]
        p = np.cross(d, e2)
        det = np.einsum("fk,rfk->rf", e1, p)
        ok = np.abs(det) > 1e-15
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - v0
        u = np.einsum("rfk,rfk->rf", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("rfk,rfk->rf", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("fk,rfk->rf", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > _RAY_START_M)
        out[start:start + block] = np.where(hit, t, np.inf).min(axis=1)
    return out


def mass_centre(mesh: TriangleMesh) -> np.ndarray:
    """(3,) centre of mass of the solid bounded by the mesh, uniform density, metres.

    For a closed mesh this is the volume centroid (signed tetrahedra from the origin); for an
    open one (some scans) the area-weighted surface centroid, the best a shell allows.
    """
    tri = mesh.triangles
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6
    total = vol.sum()
    if mesh.is_watertight() and abs(total) > 1e-12:
        return (vol[:, None] * tri.sum(axis=1) / 4).sum(axis=0) / total
    areas = mesh.face_areas()
    return (areas[:, None] * tri.mean(axis=1)).sum(axis=0) / areas.sum()


def _axis_angle_between(a: np.ndarray, b: np.ndarray, fallback_axis: np.ndarray
                        ) -> tuple[np.ndarray, float]:
    """Unit axis and angle (radians) of the smallest rotation taking unit vector a to unit
    vector b (about ``fallback_axis`` made orthogonal to a when they are opposite)."""
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    c = float(np.clip(np.dot(a, b), -1.0, 1.0))
    if s > 1e-12:
        return axis / s, math.atan2(s, c)
    if c > 0:
        return np.array([1.0, 0.0, 0.0]), 0.0
    axis = fallback_axis - np.dot(fallback_axis, a) * a
    return axis / np.linalg.norm(axis), math.pi


# ---------------------------------------------------------------------------------------------
# The judge


def _chord_indices(points: np.ndarray, min_step_m: float) -> np.ndarray:
    """Indices of the (K, 3) ``points`` kept so that consecutive kept points are at least
    ``min_step_m`` apart; the first and the last are always kept, a shorter remainder at the end
    joining the chord before it."""
    keep = [0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - points[keep[-1]]) >= min_step_m:
            keep.append(i)
    if keep[-1] != len(points) - 1:
        if len(keep) > 1:
            keep[-1] = len(points) - 1
        else:
            keep.append(len(points) - 1)
    return np.array(keep, dtype=np.int64)


def segment_lift(z: np.ndarray, horizontal: np.ndarray, config: JudgeConfig) -> int | None:
    """Index where the final lift begins, or None if the path has no lift.

    :param z: (K,) height of the catch point at each pose, metres.
    :param horizontal: (K,) horizontal distance the catch point moved from the previous pose
        (entry 0 unused), metres.
    :returns: the smallest index s such that every step after s rises and is within
        ``lift_max_tilt_deg`` of vertical, provided z[-1] − z[s] ≥ lift_min_fraction ·
        nominal_lift_m.
    """
    dz = np.diff(z)
    tan_tilt = math.tan(math.radians(config.lift_max_tilt_deg))
    rising = (dz >= -_RISE_EPS_M) & (horizontal[1:] <= tan_tilt * np.maximum(dz, 0)
                                      + _RISE_EPS_M)
    start = len(z) - 1
    while start > 0 and rising[start - 1]:
        start -= 1
    if z[-1] - z[start] < config.lift_min_fraction * config.nominal_lift_m:
        return None
    return start


def judge_pick(shoe, T_W_shoe, path_W, hook, config: JudgeConfig, sdf=None) -> Verdict:
    """Judge one executed pick attempt (criterion in the module docstring).

    :param shoe: the ``Shoe`` (mesh in S).
    :param T_W_shoe: (4, 4) pose of S in the world frame W (table top at z = 0).
    :param path_W: (K, 4, 4) dense executed path of E in W, K ≥ 2.
    :param hook: the ``Hook`` (collision spheres with part labels, surface mesh).
    :param config: the tolerances.
    :param sdf: the shoe's ``SignedDistanceGrid``; when None, ``sdf.cached_grid`` builds it (or
        loads it from the on-disk cache). Pass it when judging many paths on one shoe.
    :returns: the verdict; bad input gives a BAD_INPUT verdict rather than an exception.
    """
    try:
        path_W = _check_poses(path_W, "path_W", min_count=2)
        T_W_shoe = _check_poses(np.asarray(T_W_shoe, dtype=np.float64)[None], "T_W_shoe")[0]
    except (GeometryError, ValueError, TypeError) as exc:
        return _fail(Outcome.BAD_INPUT, f"bad input: {exc}")
    if sdf is None:
        from ptpnet_core.sdf import cached_grid

        sdf = cached_grid(shoe.mesh, config.sdf_voxel_m)
    return _Judgement(shoe, T_W_shoe, path_W, _hook_model(hook), config, sdf).run()


class _Judgement:
    """One run of the criterion; holds the per-call geometry so the steps stay short."""

    def __init__(self, shoe, T_W_shoe, path_W, hook: _HookModel, config: JudgeConfig, sdf):
        self.shoe = shoe
        self.T_W_S = T_W_shoe
        self.T_S_W = se3.invert(T_W_shoe)
        self.path_W = path_W
        self.hook = hook
        self.cfg = config
        self.sdf = sdf
        lo, hi = shoe.mesh.bounds()
        self.ray_length_m = float(np.linalg.norm(hi - lo))

    # Geometry of poses ------------------------------------------------------------------------

    def _centres(self, T: np.ndarray) -> np.ndarray:
        """(M, K, 3) sphere centres for (M, 4, 4) poses of E (frame of the poses)."""
        return np.einsum("mij,kj->mki", T[:, :3, :3], self.hook.centres) + T[:, None, :3, 3]

    def _shoe_penetration(self, T_S_E: np.ndarray) -> np.ndarray:
        """(M,) deepest penetration of any sphere into the shoe (≤ 0 when clear)."""
        c = self._centres(T_S_E)
        d = np.asarray(self.sdf.query(c.reshape(-1, 3))).reshape(c.shape[:2])
        return (self.hook.radius - d).max(axis=1)

    def _table_penetration(self, T_W_E: np.ndarray) -> np.ndarray:
        """(M,) deepest reach of any sphere below the table top (≤ 0 when clear)."""
        return (self.hook.radius - self._centres(T_W_E)[..., 2]).max(axis=1)

    # Steps ------------------------------------------------------------------------------------

    def run(self) -> Verdict:
        z = self.path_W[:, 2, 3]
        # The lift's direction is judged on chords of at least max_step_m, the judge's own
        # resolution: an executed (timed) path decelerates into its last poses in steps of
        # tens of micrometres whose direction wanders (a joint-space curl of a few hundredths
        # of a millimetre), and judged step by step such a tail "tilted" every lift in the cell.
        keep = _chord_indices(self.path_W[:, :3, 3], self.cfg.max_step_m)
        kept = self.path_W[keep]
        horizontal = np.zeros(len(keep))
        horizontal[1:] = np.linalg.norm(np.diff(kept[:, :2, 3], axis=0), axis=1)
        start = segment_lift(kept[:, 2, 3], horizontal, self.cfg)
        start = None if start is None else int(keep[start])
        approach = self.path_W if start is None else self.path_W[:start + 1]
        figures = {"end_of_approach_index": start}
        failure = self._check_approach(approach, figures)
        if failure is not None:
            return failure
        failure = self._check_cavity(approach[-1], figures)
        if failure is not None:
            return failure
        if start is None:
            rise = float(z[-1] - z[self._lift_start_any(z)])
            return _fail(Outcome.NO_ENGAGEMENT,
                         f"no final lift: the path ends rising only {rise:.3f} m, a lift of at "
                         f"least {self.cfg.lift_min_fraction * self.cfg.nominal_lift_m:.3f} m "
                         "is needed to pick the shoe up", **figures)
        return self._check_lift(self.path_W[start:], figures)

    @staticmethod
    def _lift_start_any(z: np.ndarray) -> int:
        start = len(z) - 1
        while start > 0 and z[start] - z[start - 1] >= -_RISE_EPS_M:
            start -= 1
        return start

    def _check_approach(self, approach_W: np.ndarray, figures: dict) -> Verdict | None:
        dense_W, _ = _densify(approach_W, self.hook.reach_m, self.cfg.max_step_m)
        shoe_pen = self._shoe_penetration(self.T_S_W @ dense_W)
        table_pen = self._table_penetration(dense_W)
        figures["max_penetration_m"] = max(0.0, float(shoe_pen.max()))
        figures["max_table_penetration_m"] = max(0.0, float(table_pen.max()))
        shoe_bad = np.flatnonzero(shoe_pen > self.cfg.shoe_tolerance_m)
        table_bad = np.flatnonzero(table_pen > self.cfg.table_tolerance_m)
        first_shoe = shoe_bad[0] if len(shoe_bad) else len(dense_W)
        first_table = table_bad[0] if len(table_bad) else len(dense_W)
        if first_shoe == first_table == len(dense_W):
            return None
        n = len(dense_W) - 1
        if first_shoe <= first_table:
            where = self.T_S_W @ dense_W[first_shoe]
            return _fail(
                Outcome.PENETRATES_SHOE,
                "penetrates the shoe: the hook goes "
                f"{figures['max_penetration_m'] * 1000:.1f} mm into it "
                f"on the approach (tolerance {self.cfg.shoe_tolerance_m * 1000:.1f} mm), first "
                f"at {first_shoe / max(n, 1):.0%} of it with E at "
                f"{_fmt_point(where[:3, 3])} in S", **figures)
        where = dense_W[first_table]
        return _fail(
            Outcome.HITS_TABLE,
            f"hits the table: the hook reaches {figures['max_table_penetration_m'] * 1000:.1f} "
            "mm below the "
            f"table top on the approach (tolerance {self.cfg.table_tolerance_m * 1000:.1f} mm), "
            f"first at {first_table / max(n, 1):.0%} of it with E at "
            f"{_fmt_point(where[:3, 3])} in W", **figures)

    def _check_cavity(self, T_W_E: np.ndarray, figures: dict) -> Verdict | None:
        T_S_E = self.T_S_W @ T_W_E
        points = {"catch point": T_S_E[:3, 3],
                  "finger tip": se3.transform_points(T_S_E, self.hook.finger_tip[None])[0]}
        problems = []
        for name, p in points.items():
            inside = float(np.asarray(self.sdf.query(p[None])).reshape(-1)[0])
            if inside < 0:
                problems.append(f"the {name} is {-inside * 1000:.1f} mm inside material")
                continue
            dist = cast_rays(self.shoe.mesh, np.repeat(p[None], len(CAVITY_DIRECTIONS), axis=0),
                             np.asarray(list(CAVITY_DIRECTIONS.values()), dtype=np.float64))
            open_sides = [d for d, t in zip(CAVITY_DIRECTIONS, dist, strict=True)
                          if t > self.ray_length_m]
            if open_sides:
                problems.append(f"the {name} at {_fmt_point(p)} in S has no shoe material "
                                f"along {', '.join(open_sides)}")
        if not problems:
            return None
        return _fail(Outcome.NEAR_MISS,
                     "near miss: at the end of the approach the hook is not inside the shoe's "
                     f"cavity: {'; '.join(problems)}", **figures)

    def _check_lift(self, lift_W: np.ndarray, figures: dict) -> Verdict:
        dense_W, _ = _densify(lift_W, self.hook.reach_m, self.cfg.max_step_m)
        T_S_E = self.T_S_W @ dense_W
        centres = self._centres(T_S_E)[:, self.hook.catching]  # (M, C, 3) in S
        flat = centres.reshape(-1, 3)
        dist = np.asarray(self.sdf.query(flat)).reshape(centres.shape[:2])
        clearance = dist - self.hook.radius
        near = clearance <= self.cfg.contact_tolerance_m
        engaged = np.zeros_like(near)
        if near.any():
            grad_S = np.asarray(self.sdf.gradient(flat[near.reshape(-1)])).reshape(-1, 3)
            grad_W = grad_S @ self.T_W_S[:3, :3].T
            norm = np.linalg.norm(grad_W, axis=1)
            facing_down = grad_W[:, 2] < self.cfg.engage_normal_z * np.maximum(norm, 1e-12)
            engaged[near] = facing_down & (norm > 1e-12)
        rise_total = float(dense_W[-1, 2, 3] - dense_W[0, 2, 3])
        if not engaged.any():
            closest = float(clearance.min()) if clearance.size else math.inf
            return _fail(Outcome.NO_ENGAGEMENT,
                         f"no engagement: over the {rise_total:.3f} m lift neither bend nor "
                         "finger touches shoe material from below (closest catching sphere "
                         f"clearance {closest * 1000:.1f} mm)", **figures)
        m = int(np.flatnonzero(engaged.any(axis=1))[0])
        k = int(np.argmin(np.where(engaged[m], clearance[m], np.inf)))
        centre = centres[m, k]
        grad = np.asarray(self.sdf.gradient(centre[None])).reshape(3)
        grad /= max(np.linalg.norm(grad), 1e-12)
        contact_S = centre - grad * dist[m, k]
        figures["engage_height_m"] = float(dense_W[m, 2, 3] - dense_W[0, 2, 3])
        figures["contact_point_m"] = tuple(float(v) for v in contact_S)
        return self._check_hang(dense_W[m], dense_W[-1], contact_S, rise_total, figures)

    def _swing(self, T_W_engage: np.ndarray, contact_S: np.ndarray) -> tuple[np.ndarray, float,
                                                                                bool]:
        """Where the lifted shoe comes to rest: ``(T_W_hung (4, 4) at engagement, swing angle,
        whether the hook stopped the swing)``.

        The shoe turns about the contact, by the smallest rotation that brings its centre of
        mass under the contact, in steps of at most ``_SWING_STEP_RAD``; it stops early at the
        last step before it would press onto the hook by more than ``shoe_tolerance_m`` (it
        then rests on the hook at a second point)."""
        com_S = mass_centre(self.shoe.mesh)
        contact_W = se3.transform_points(self.T_W_S, contact_S[None])[0]
        down_W = self.T_W_S[:3, :3] @ (com_S - contact_S)
        norm = float(np.linalg.norm(down_W))
        if norm < 1e-9:
            return self.T_W_S, 0.0, False
        axis, full = _axis_angle_between(down_W / norm, np.array([0.0, 0.0, -1.0]),
                                         T_W_engage[:3, 0])
        n = max(1, math.ceil(full / _SWING_STEP_RAD))
        angles = full * np.arange(1, n + 1) / n
        swings = se3.axis_angle_to_matrix(axis, angles)
        T_W_hung = np.repeat(self.T_W_S[None], n, axis=0)
        T_W_hung[:, :3, :3] = swings @ self.T_W_S[:3, :3]
        T_W_hung[:, :3, 3] = (np.einsum("nij,j->ni", swings, self.T_W_S[:3, 3] - contact_W)
                              + contact_W)
        pressed = self._shoe_penetration(se3.invert(T_W_hung) @ T_W_engage)
        blocked = np.flatnonzero(pressed > self.cfg.shoe_tolerance_m)
        if len(blocked) == 0:
            return T_W_hung[-1], full, False
        k = int(blocked[0])
        return (T_W_hung[k - 1], float(angles[k - 1]), True) if k else (self.T_W_S, 0.0, True)

    def _check_hang(self, T_W_engage, T_W_end, contact_S, rise_total, figures) -> Verdict:
        T_W_rest, angle, blocked = self._swing(T_W_engage, contact_S)
        figures["hang_angle_rad"] = angle
        # The hanging shoe rides with the hook from engagement to the end of the path.
        T_W_hung = T_W_end @ se3.invert(T_W_engage) @ T_W_rest
        lowest = float(se3.transform_points(T_W_hung, self.shoe.mesh.vertices)[:, 2].min())
        figures["shoe_clearance_m"] = lowest
        engage_height = figures["engage_height_m"]
        if lowest < self.cfg.table_clearance_m:
            return _fail(
                Outcome.NO_ENGAGEMENT,
                f"caught too late: the hook engages the shoe {engage_height:.3f} m into the "
                f"{rise_total:.3f} m lift, and the hanging shoe ends {lowest * 1000:.1f} mm "
                f"above the table (needs {self.cfg.table_clearance_m * 1000:.1f} mm)",
                **figures)
        swing = (f"swings {math.degrees(angle):.0f}°"
                 + (" until it rests on the hook" if blocked else " to hang"))
        problems = self._capture_problems(se3.invert(T_W_hung), T_W_end)
        if problems:
            return _fail(Outcome.SLIPS_OFF,
                         f"slips off: caught {engage_height:.3f} m into the lift, the shoe "
                         f"{swing} and is not held: {'; '.join(problems)}", **figures)
        return Verdict(success=True, outcome=Outcome.PICKED,
                       message=f"picked: caught {engage_height:.3f} m into the lift at "
                               f"{_fmt_point(contact_S)} in S, the shoe {swing} and ends "
                               f"{lowest * 1000:.0f} mm above the table", **figures)

    def _capture_problems(self, T_hung_W: np.ndarray, T_W_E: np.ndarray) -> list[str]:
        """Why the hook at ``T_W_E`` does not hold the hung shoe (empty if it does); rays are
        cast in the hung shoe's frame."""
        T_hung_E = T_hung_W @ T_W_E
        finger = se3.transform_points(T_hung_E, self.hook.centres[self.hook.finger])
        up = T_hung_W[:3, :3] @ np.array([0.0, 0.0, 1.0])
        problems = []
        above = cast_rays(self.shoe.mesh, finger, np.repeat(up[None], len(finger), axis=0))
        held_m = float((above <= self.cfg.capture_height_m).sum()) * self.hook.finger_spacing_m
        if held_m < self.cfg.capture_length_m:
            problems.append(f"only {held_m * 1000:.0f} mm of the finger has shoe material within "
                            f"{self.cfg.capture_height_m * 1000:.0f} mm above it (needs "
                            f"{self.cfg.capture_length_m * 1000:.0f} mm)")
        tip, middle = se3.transform_points(
            T_hung_E, np.stack([self.hook.finger_tip, self.hook.finger_middle]))
        side = np.array([0.0, 1.0, 0.0])
        origins = np.stack([tip, tip, middle, middle])
        dirs = np.stack([side, -side, side, -side])
        open_sides = cast_rays(self.shoe.mesh, origins, dirs) > self.ray_length_m
        names = ["finger tip +y", "finger tip -y", "finger middle +y", "finger middle -y"]
        if open_sides.any():
            problems.append("no side wall at the "
                            + ", ".join(n for n, o in zip(names, open_sides, strict=True) if o))
        finger_W = T_W_E[:3, 0]
        if finger_W[2] < -math.sin(math.radians(self.cfg.slide_angle_deg)):
            ahead = cast_rays(self.shoe.mesh, tip[None], (T_hung_E[:3, 0])[None])[0]
            if ahead > self.cfg.capture_height_m:
                problems.append(
                    f"the finger points {math.degrees(math.asin(-finger_W[2])):.0f}° down with "
                    "nothing ahead of its tip to stop the shoe sliding off")
        return problems


def _fmt_point(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ") m"
