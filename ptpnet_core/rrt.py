"""A bidirectional RRT (RRT-Connect) over SE(3) poses, shortcut smoothing, and edge checking by
a discretisation that bounds how far any point of the moving body travels between checks.

The planner is a function of its primitives (``RrtPrimitives``): ``sample(rng) -> T``,
``distance(T, Ts) -> (N,)``, ``steer(T_from, T_to) -> T``, ``edge_free(T_a, T_b) -> bool`` and
``pose_free(T) -> bool``; it owns no geometry. Poses are 4×4 transforms; which frame they map is
the caller's business (the expert plans poses ``T_S_E`` of the hook in the shoe frame).

Motion along an edge is ``se3.interpolate_poses``: translation linear, rotation by slerp. Two
numbers measure an edge from ``T_a`` to ``T_b``: its translation ``|Δt|`` (metres) and its
rotation angle ``Δθ`` (radians). For a body point ``p`` at most ``r`` from the body frame's
origin, its position ``t(s) + R(s)·p`` moves between fractions ``s₁ < s₂`` by at most
``(s₂ − s₁)·(|Δt| + Δθ·r)``: the translation is linear, and slerp turns about one fixed axis at a
constant rate, so ``|R(s₂)p − R(s₁)p| ≤ (s₂ − s₁)·Δθ·|p|``. This *motion bound*
``|Δt| + r·Δθ`` is also the path-length metric used by shortcut smoothing: it is additive along an
edge and obeys the triangle inequality, so a shortcut can never lengthen a path. (Kuffner's
``‖Δt‖ + w·(1 − |q_a·q_b|)`` is used for nearest neighbours, as in the paper, but it is no
length: ``1 − cos(θ/2)`` is convex in θ, so splitting a turn shortens it.)

Edge checking and the clearance guarantee. ``DiscretisedEdgeChecker`` splits an edge into
``n = ⌈bound/δ⌉`` equal steps, so that no body point moves more than the resolution δ between
consecutive checks, and evaluates all ``n + 1`` poses (both ends included) in one batched call of
the clearance function. Suppose the clearance ``c(T)`` is the minimum over body points of a
function of position that is L-Lipschitz (L = 1 for an exact signed distance and for the height
above a plane; up to √3 for trilinear interpolation of a sampled one, each axis's slope being at
most 1) and every checked pose has ``c ≥ m`` (the margin). Take any intermediate pose and any
body point: that point's path between the two neighbouring checks has length ≤ δ, so it lies
within δ/2 of the point's position at one of them, where the function was ≥ m. Hence
**c ≥ m − L·δ/2 everywhere along a free edge**: a penetration deeper than a tolerance τ cannot
slip between checks when ``δ ≤ 2·(m + τ)/L`` (``resolution_for``). (The guarantee is about the
clearance function; how well it matches the true geometry is the collision model's accuracy.)
"""

from __future__ import annotations

import enum
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import ConfigError, GeometryError

# Slerp falls back to normalised linear interpolation for turns under ~3.6° (se3.slerp), whose
# angular rate is not quite constant: its peak exceeds the mean by under 1 + φ²/2 ≈ 1.0005 for
# half-angles φ ≤ acos(0.9995). Inflating the bound by this factor keeps the δ guarantee exact.
_NLERP_RATE_SLACK = 1.001


class PlanStatus(enum.Enum):
    """Why a plan ended (in the manner of ruckig's ``Result``)."""

    SUCCESS = "success"
    START_IN_COLLISION = "start_in_collision"
    GOAL_IN_COLLISION = "goal_in_collision"
    ITERATION_LIMIT = "iteration_limit"
    TIME_LIMIT = "time_limit"


@dataclass(frozen=True, eq=False)
class PlanResult:
    """What an RRT run produced.

    :param status: why it ended.
    :param path: (K, 4, 4) poses from start to goal (K ≥ 2) on success, else (0, 4, 4).
    :param iterations: samples drawn (one extend + connect round each).
    :param time_s: wall time of the run in seconds.
    :param collision_checks: poses whose collision state was evaluated.
    :param message: one human-readable line saying what happened.
    """

    status: PlanStatus
    path: np.ndarray
    iterations: int
    time_s: float
    collision_checks: int
    message: str

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS


@dataclass(frozen=True)
class RrtPrimitives:
    """The problem, as the planner sees it.

    :param sample: ``sample(rng) -> (4, 4)`` a random pose.
    :param distance: ``distance(T, Ts (N,4,4)) -> (N,)`` for nearest-neighbour search.
    :param steer: ``steer(T_from, T_to) -> (4, 4)`` the pose one step from ``T_from`` toward
        ``T_to``, or ``T_to`` itself (equal values) when it is within a step.
    :param edge_free: ``edge_free(T_a, T_b) -> bool`` whether the interpolated motion is free.
    :param pose_free: ``pose_free(T) -> bool`` whether a single pose is free.
    :param checks: ``checks() -> int`` cumulative poses evaluated by the two collision
        primitives; when None the planner counts their calls instead.
    """

    sample: Callable[[np.random.Generator], np.ndarray]
    distance: Callable[[np.ndarray, np.ndarray], np.ndarray]
    steer: Callable[[np.ndarray, np.ndarray], np.ndarray]
    edge_free: Callable[[np.ndarray, np.ndarray], bool]
    pose_free: Callable[[np.ndarray], bool]
    checks: Callable[[], int] | None = None


@dataclass(frozen=True)
class RrtParams:
    """Budgets and bias of one RRT-Connect run.

    :param max_iterations: samples to draw before giving up (≥ 1).
    :param time_limit_s: wall-clock budget in seconds (> 0).
    :param goal_bias: probability in [0, 1) that a sample is the other tree's root.
    :param greedy_extend: extend toward the sample until blocked (as motion-planners'
        ``rrt_connect`` does) rather than by one step (Kuffner & LaValle's EXTEND); the connect
        toward the new node is greedy either way.
    :raises ConfigError: on a value out of range, naming the field.
    """

    max_iterations: int = 5000
    time_limit_s: float = 1.0
    goal_bias: float = 0.1
    greedy_extend: bool = True

    def __post_init__(self) -> None:
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 1:
            raise ConfigError(f"max_iterations must be an integer >= 1, got "
                              f"{self.max_iterations!r}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ConfigError(f"time_limit_s must be a positive number of seconds, got "
                              f"{self.time_limit_s!r}")
        if not 0.0 <= self.goal_bias < 1.0:
            raise ConfigError(f"goal_bias must lie in [0, 1), got {self.goal_bias!r}")


def _check_pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise GeometryError(f"{what} must be a finite 4x4 transform, got shape {T.shape}")
    if not se3.is_rotation(T[:3, :3], tol=1e-6):
        raise GeometryError(f"{what} has a rotation block that is not a proper rotation")
    return T


# ---------------------------------------------------------------------------------------------
# Fast paths of se3 for the planner, which handles one pose or one edge at a time thousands of
# times a plan: the general batched numpy versions cost 0.03–0.2 ms a call in overhead alone,
# more than checking the edge. Same formulas (and slerp's lerp threshold) as se3, jitted; tests
# hold them to se3 within rounding.


@numba.njit(cache=True)
def _quaternion(R, q):
    """Unit quaternion [w, x, y, z], w ≥ 0, of one 3×3 rotation into q (4,). Each row of the
    symmetric matrix K = 4·q·qᵀ is a multiple of q; the row with the largest diagonal is the best
    conditioned (as in se3.matrix_to_quaternion)."""
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    d0 = 1 + m00 + m11 + m22
    d1 = 1 + m00 - m11 - m22
    d2 = 1 - m00 + m11 - m22
    d3 = 1 - m00 - m11 + m22
    if d0 >= d1 and d0 >= d2 and d0 >= d3:
        q[0], q[1], q[2], q[3] = d0, m21 - m12, m02 - m20, m10 - m01
    elif d1 >= d2 and d1 >= d3:
        q[0], q[1], q[2], q[3] = m21 - m12, d1, m01 + m10, m02 + m20
    elif d2 >= d3:
        q[0], q[1], q[2], q[3] = m02 - m20, m01 + m10, d2, m12 + m21
    else:
        q[0], q[1], q[2], q[3] = m10 - m01, m02 + m20, m12 + m21, d3
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        n = -n
    for i in range(4):
        q[i] /= n


@numba.njit(cache=True)
def _quaternions(R, out):
    for n in range(R.shape[0]):
        _quaternion(R[n], out[n])


@numba.njit(cache=True)
def _interpolate(T_a, T_b, s, out):
    """se3.interpolate_poses into out (K, 4, 4): translation linear, rotation se3.slerp."""
    qa = np.empty(4)
    qb = np.empty(4)
    _quaternion(T_a[:3, :3], qa)
    _quaternion(T_b[:3, :3], qb)
    dot = qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3]
    if dot < 0:
        for i in range(4):
            qb[i] = -qb[i]
        dot = -dot
    theta = math.acos(min(dot, 1.0))
    q = np.empty(4)
    for k in range(s.shape[0]):
        u = s[k]
        if dot > 0.9995:
            for i in range(4):
                q[i] = qa[i] + u * (qb[i] - qa[i])
        else:
            wa = math.sin((1 - u) * theta) / math.sin(theta)
            wb = math.sin(u * theta) / math.sin(theta)
            for i in range(4):
                q[i] = wa * qa[i] + wb * qb[i]
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
        T = out[k]
        T[0, 0] = 1 - 2 * (y * y + z * z)
        T[0, 1] = 2 * (x * y - w * z)
        T[0, 2] = 2 * (x * z + w * y)
        T[1, 0] = 2 * (x * y + w * z)
        T[1, 1] = 1 - 2 * (x * x + z * z)
        T[1, 2] = 2 * (y * z - w * x)
        T[2, 0] = 2 * (x * z - w * y)
        T[2, 1] = 2 * (y * z + w * x)
        T[2, 2] = 1 - 2 * (x * x + y * y)
        for i in range(3):
            T[i, 3] = T_a[i, 3] + u * (T_b[i, 3] - T_a[i, 3])
            T[3, i] = 0.0
        T[3, 3] = 1.0


@numba.njit(cache=True)
def _motion_bound(T_a, T_b, radius):
    dx = T_b[0, 3] - T_a[0, 3]
    dy = T_b[1, 3] - T_a[1, 3]
    dz = T_b[2, 3] - T_a[2, 3]
    trace = 0.0  # trace of R_aᵀ R_b
    for i in range(3):
        for j in range(3):
            trace += T_a[j, i] * T_b[j, i]
    c = max(-1.0, min(1.0, (trace - 1) / 2))
    return math.sqrt(dx * dx + dy * dy + dz * dz) + radius * math.acos(c)


@numba.njit(cache=True)
def _motion_bounds(T_a, T_b, radius, out):
    for n in range(T_a.shape[0]):
        out[n] = _motion_bound(T_a[n], T_b[n], radius)


def quaternions(R: np.ndarray) -> np.ndarray:
    """(…, 4) unit quaternions [w, x, y, z], w ≥ 0, of (…, 3, 3) rotations; the values of
    ``se3.matrix_to_quaternion``, jitted."""
    R = np.asarray(R, dtype=np.float64)
    flat = np.ascontiguousarray(R.reshape(-1, 3, 3))
    out = np.empty((len(flat), 4))
    _quaternions(flat, out)
    return out.reshape(*R.shape[:-2], 4)


def interpolate(T_a: np.ndarray, T_b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(K, 4, 4) poses at fractions ``s`` ∈ [0, 1] from ``T_a`` to ``T_b``: the values of
    ``se3.interpolate_poses`` (translation linear, rotation by ``se3.slerp``), jitted."""
    s = np.ascontiguousarray(np.atleast_1d(np.asarray(s, dtype=np.float64)))
    out = np.empty((len(s), 4, 4))
    _interpolate(np.ascontiguousarray(T_a, dtype=np.float64),
                 np.ascontiguousarray(T_b, dtype=np.float64), s, out)
    return out


def warm_up() -> float:
    """Compile (or load from numba's cache) this module's kernels on one pose, so that a
    planner's first iterations do not pay for it: the first compilation takes seconds, which a
    cold cache would otherwise charge to the plan's time budget. Returns the seconds it took."""
    t0 = time.perf_counter()
    T_a = np.eye(4)
    T_b = np.eye(4)
    T_b[:3, :3] = se3.rot_z(0.5)
    T_b[0, 3] = 0.01
    interpolate(T_a, T_b, np.array([0.0, 0.5, 1.0]))
    motion_bound(T_a[None], T_b[None], 0.1)
    edge_step_count(T_a, T_b, 0.1, 0.01)
    quaternions(T_b[None, :3, :3])
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------------------------
# Edge geometry


def motion_bound(T_a: np.ndarray, T_b: np.ndarray, radius_m: float) -> np.ndarray:
    """Upper bound in metres on how far any point within ``radius_m`` of the body origin moves
    along the interpolated edge(s) from ``T_a`` to ``T_b``: ``|Δt| + radius_m·Δθ``.

    :param T_a, T_b: (…, 4, 4) poses, broadcast against each other.
    :returns: (…) bounds in metres.
    """
    T_a, T_b = np.broadcast_arrays(np.asarray(T_a, dtype=np.float64),
                                   np.asarray(T_b, dtype=np.float64))
    batch = T_a.shape[:-2]
    a = np.ascontiguousarray(T_a.reshape(-1, 4, 4))
    b = np.ascontiguousarray(T_b.reshape(-1, 4, 4))
    out = np.empty(len(a))
    _motion_bounds(a, b, float(radius_m), out)
    return out.reshape(batch)


def edge_step_count(T_a: np.ndarray, T_b: np.ndarray, radius_m: float,
                    resolution_m: float) -> int:
    """Number of equal steps ``n ≥ 1`` that keeps every body point's motion per step ≤
    ``resolution_m`` along the edge ``T_a → T_b``."""
    bound = _motion_bound(np.ascontiguousarray(T_a, dtype=np.float64),
                          np.ascontiguousarray(T_b, dtype=np.float64),
                          float(radius_m)) * _NLERP_RATE_SLACK
    return max(1, math.ceil(bound / resolution_m))


def discretise_edge(T_a: np.ndarray, T_b: np.ndarray, radius_m: float,
                    resolution_m: float) -> np.ndarray:
    """(n + 1, 4, 4) poses at fractions ``0, 1/n, …, 1`` along the edge, with ``n`` from
    ``edge_step_count`` so no point within ``radius_m`` of the origin moves more than
    ``resolution_m`` between consecutive poses."""
    n = edge_step_count(T_a, T_b, radius_m, resolution_m)
    return interpolate(np.asarray(T_a, dtype=np.float64), np.asarray(T_b, dtype=np.float64),
                       np.linspace(0.0, 1.0, n + 1))


def resolution_for(margin_m: float, tolerance_m: float, lipschitz: float = 1.0) -> float:
    """The coarsest edge resolution δ = 2·(m + τ)/L at which checks with clearance ≥ ``margin_m``
    guarantee clearance ≥ −``tolerance_m`` along the edge (metres).

    :raises ConfigError: unless m + τ > 0 and L ≥ 1.
    """
    if not margin_m + tolerance_m > 0:
        raise ConfigError(f"margin + tolerance must be > 0 metres, got {margin_m} + "
                          f"{tolerance_m}")
    if not lipschitz >= 1:
        raise ConfigError(f"lipschitz must be >= 1 (a distance's is 1), got {lipschitz!r}")
    return 2 * (margin_m + tolerance_m) / lipschitz


class DiscretisedEdgeChecker:
    """``edge_free``/``pose_free`` primitives over a batched clearance function.

    :param clearance: ``clearance(T (M,4,4)) -> (M,)`` metres, negative = penetration; assumed
        1-Lipschitz in the body points' positions (see the module docstring).
    :param radius_m: largest distance of any body point from the body frame origin (metres).
    :param resolution_m: δ, the most any body point moves between two checks (metres).
    :param margin_m: m, the clearance a checked pose needs to count as free (metres); along a
        free edge the clearance is then at least ``margin_m − lipschitz·resolution_m / 2``.
    :param lipschitz: L, a Lipschitz constant of the clearance in the body points' positions.
    :raises ConfigError: on a non-positive radius or resolution or a negative margin.
    """

    def __init__(self, clearance: Callable[[np.ndarray], np.ndarray], radius_m: float,
                 resolution_m: float, margin_m: float, lipschitz: float = 1.0) -> None:
        if not radius_m > 0:
            raise ConfigError(f"radius_m must be > 0 metres, got {radius_m!r}")
        if not resolution_m > 0:
            raise ConfigError(f"resolution_m must be > 0 metres, got {resolution_m!r}")
        if not margin_m >= 0:
            raise ConfigError(f"margin_m must be >= 0 metres, got {margin_m!r}")
        if not lipschitz >= 1:
            raise ConfigError(f"lipschitz must be >= 1 (a distance's is 1), got {lipschitz!r}")
        self._clearance = clearance
        self.radius_m = float(radius_m)
        self.resolution_m = float(resolution_m)
        self.margin_m = float(margin_m)
        self.lipschitz = float(lipschitz)
        self.checks = 0

    def guaranteed_clearance_m(self) -> float:
        """The clearance every point of a free edge is guaranteed to have: ``m − L·δ/2``."""
        return self.margin_m - self.lipschitz * self.resolution_m / 2

    def count(self) -> int:
        """Cumulative number of poses evaluated (for ``RrtPrimitives.checks``)."""
        return self.checks

    def clearances(self, T: np.ndarray) -> np.ndarray:
        """(M,) clearances of (M, 4, 4) poses, counted as M checks."""
        T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
        self.checks += len(T)
        return np.asarray(self._clearance(T), dtype=np.float64)

    def margins(self, T: np.ndarray) -> np.ndarray | float:
        """The clearance each of the (M, 4, 4) poses needs to be free: ``margin_m`` here."""
        return self.margin_m

    def _free(self, T: np.ndarray) -> bool:
        T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
        return bool((self.clearances(T) >= self.margins(T)).all())

    def pose_free(self, T: np.ndarray) -> bool:
        return self._free(T)

    def edge_free(self, T_a: np.ndarray, T_b: np.ndarray) -> bool:
        """True when every pose of the discretised edge (ends included) is free.
        The far end is checked alone first: most edges that fail, fail there, for one check."""
        if not self.pose_free(T_b):
            return False
        return self._free(discretise_edge(T_a, T_b, self.radius_m, self.resolution_m)[:-1])

    def path_free(self, path: np.ndarray) -> bool:
        """True when every edge of the piecewise-interpolated (K, 4, 4) path is free, checked in
        one batched call."""
        path = np.asarray(path, dtype=np.float64)
        if len(path) == 1:
            return self.pose_free(path[0])
        return self._free(np.concatenate([discretise_edge(a, b, self.radius_m,
                                                          self.resolution_m)
                                          for a, b in itertools.pairwise(path)]))


class ZonedEdgeChecker(DiscretisedEdgeChecker):
    """A ``DiscretisedEdgeChecker`` that asks for more clearance away from one point: a pose
    whose origin is more than ``zone_radius_m`` from ``zone_centre`` is free at ``far_margin_m``,
    one inside that ball at ``margin_m``.

    The expert uses it to keep its approach well clear of the shoe until the hook is close to
    the goal, where the opening leaves room only for the small margin. The resolution is still
    the one for ``margin_m``, so every free edge keeps ``margin_m − L·δ/2`` all along, and the
    checked poses in the far zone keep ``far_margin_m``.

    :param zone_centre: (3,) the point (normally the goal's position); ``set_zone_centre``
        moves it, e.g. for the next goal.
    :param zone_radius_m: radius of the small-margin ball (metres, > 0).
    :param far_margin_m: the clearance needed outside it (metres, ≥ ``margin_m``).
    :raises ConfigError: on a bad radius or margin.
    """

    def __init__(self, clearance: Callable[[np.ndarray], np.ndarray], radius_m: float,
                 resolution_m: float, margin_m: float, far_margin_m: float,
                 zone_centre: np.ndarray, zone_radius_m: float, lipschitz: float = 1.0) -> None:
        super().__init__(clearance, radius_m, resolution_m, margin_m, lipschitz)
        if not far_margin_m >= margin_m:
            raise ConfigError(f"far_margin_m must be >= margin_m ({margin_m}), got "
                              f"{far_margin_m!r}")
        if not zone_radius_m > 0:
            raise ConfigError(f"zone_radius_m must be > 0 metres, got {zone_radius_m!r}")
        self.far_margin_m = float(far_margin_m)
        self.zone_radius_m = float(zone_radius_m)
        self.set_zone_centre(zone_centre)

    def set_zone_centre(self, centre: np.ndarray) -> None:
        centre = np.asarray(centre, dtype=np.float64).reshape(-1)
        if centre.shape != (3,) or not np.isfinite(centre).all():
            raise ConfigError(f"zone_centre must be 3 finite numbers, got {centre.tolist()}")
        self.zone_centre = centre

    def margins(self, T: np.ndarray) -> np.ndarray:
        T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
        far = np.linalg.norm(T[:, :3, 3] - self.zone_centre, axis=1) > self.zone_radius_m
        return np.where(far, self.far_margin_m, self.margin_m)


# ---------------------------------------------------------------------------------------------
# Default primitives


class KuffnerDistance:
    """Kuffner's metric ``‖Δt‖ + w·(1 − |q·q'|)`` (``se3.se3_distance``) from one pose (4,4) to
    many (N,4,4). The planner's trees keep each node's features ``[t, q]`` (``features``) so a
    nearest-neighbour query (``from_features``) converts no rotations but the query's."""

    def __init__(self, rotation_weight: float) -> None:
        if not rotation_weight >= 0:
            raise ConfigError(f"rotation_weight must be >= 0 metres, got {rotation_weight!r}")
        self.rotation_weight = float(rotation_weight)

    @staticmethod
    def features(Ts: np.ndarray) -> np.ndarray:
        """(…, 7) translation and unit quaternion of (…, 4, 4) poses."""
        Ts = np.asarray(Ts, dtype=np.float64)
        return np.concatenate([Ts[..., :3, 3], quaternions(Ts[..., :3, :3])], axis=-1)

    def from_features(self, T: np.ndarray, F: np.ndarray) -> np.ndarray:
        """(N,) distances from the pose ``T`` to the poses whose features are ``F`` (N, 7)."""
        dt = np.linalg.norm(F[:, :3] - T[:3, 3], axis=1)
        dot = np.abs(F[:, 3:] @ quaternions(T[:3, :3]))
        return dt + self.rotation_weight * (1 - np.clip(dot, 0.0, 1.0))

    def __call__(self, T: np.ndarray, Ts: np.ndarray) -> np.ndarray:
        return self.from_features(np.asarray(T, dtype=np.float64),
                                  self.features(Ts).reshape(-1, 7))


def kuffner_distance(rotation_weight: float) -> KuffnerDistance:
    """Kuffner's metric with rotation weight ``w`` metres (see ``KuffnerDistance``)."""
    return KuffnerDistance(rotation_weight)


def make_steer(step_m: float, radius_m: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A steer that moves at most ``step_m`` of motion bound (``|Δt| + radius_m·Δθ``, metres)
    from ``T_from`` toward ``T_to`` along the interpolated edge, or returns ``T_to`` when it is
    closer."""
    if not step_m > 0:
        raise ConfigError(f"step_m must be > 0 metres, got {step_m!r}")

    def steer(T_from: np.ndarray, T_to: np.ndarray) -> np.ndarray:
        bound = _motion_bound(T_from, T_to, radius_m)
        if bound <= step_m:
            return np.array(T_to, dtype=np.float64)
        return interpolate(T_from, T_to, step_m / bound)[0]

    return steer


def box_pose_sampler(low: np.ndarray, high: np.ndarray,
                     rotations: Callable[[np.random.Generator], np.ndarray] | None = None
                     ) -> Callable[[np.random.Generator], np.ndarray]:
    """A sampler of poses with translation uniform in the box ``[low, high]`` (metres) and
    rotation from ``rotations(rng) -> (3, 3)`` (default: uniform over SO(3), Kuffner)."""
    low = np.asarray(low, dtype=np.float64)
    high = np.asarray(high, dtype=np.float64)
    if low.shape != (3,) or high.shape != (3,) or not (high > low).all():
        raise ConfigError(f"sampling box needs low < high, each 3 numbers, got {low} and {high}")

    def sample(rng: np.random.Generator) -> np.ndarray:
        t = low + (high - low) * rng.random(3)
        R = (se3.sample_uniform_rotations(rng, 1)[0] if rotations is None else rotations(rng))
        return se3.make_transform(R, t)

    return sample


# ---------------------------------------------------------------------------------------------
# RRT-Connect


class _Tree:
    """Poses grown from one root, with parent links; storage doubles as it fills. With a
    distance that offers ``features``/``from_features`` (``KuffnerDistance``) the nodes'
    features are kept too, so nearest-neighbour queries do not recompute them."""

    def __init__(self, root: np.ndarray, distance) -> None:
        self.distance = distance
        self.cached = hasattr(distance, "features") and hasattr(distance, "from_features")
        self.poses = np.empty((256, 4, 4))
        self.parents = np.empty(256, dtype=np.int64)
        self.feats = np.empty((256, 7)) if self.cached else None
        self.size = 0
        self.add(root, -1)

    @property
    def root(self) -> np.ndarray:
        return self.poses[0]

    def add(self, T: np.ndarray, parent: int) -> int:
        if self.size == len(self.poses):
            self.poses = np.concatenate([self.poses, np.empty_like(self.poses)])
            self.parents = np.concatenate([self.parents, np.empty_like(self.parents)])
            if self.cached:
                self.feats = np.concatenate([self.feats, np.empty_like(self.feats)])
        self.poses[self.size] = T
        self.parents[self.size] = parent
        if self.cached:
            self.feats[self.size] = self.distance.features(T)
        self.size += 1
        return self.size - 1

    def nearest(self, T: np.ndarray) -> int:
        if self.cached:
            return int(np.argmin(self.distance.from_features(T, self.feats[:self.size])))
        return int(np.argmin(self.distance(T, self.poses[:self.size])))

    def branch(self, index: int) -> np.ndarray:
        """(k, 4, 4) poses from the root to node ``index``."""
        chain = []
        while index >= 0:
            chain.append(index)
            index = int(self.parents[index])
        return self.poses[chain[::-1]].copy()


def rrt_connect(start: np.ndarray, goal: np.ndarray, primitives: RrtPrimitives,
                params: RrtParams, rng: np.random.Generator,
                clock: Callable[[], float] = time.perf_counter) -> PlanResult:
    """Plan a free path from ``start`` to ``goal`` with a bidirectional RRT (Kuffner & LaValle's
    RRT-Connect): each iteration extends one tree toward a sample (the other tree's root with
    probability ``goal_bias``) by one step or, with ``greedy_extend``, until blocked; greedily
    connects the other tree toward the node it reached; and swaps the trees.

    :param start, goal: (4, 4) poses.
    :param rng: the only source of randomness: the same seed gives the same path.
    :param clock: seconds, monotonic; the time budget is measured on it (injectable for tests).
    :returns: a ``PlanResult``; a colliding start or goal is rejected before any sampling.
    :raises GeometryError: if start or goal is not a finite rigid transform.
    """
    t0 = clock()
    start = _check_pose(start, "start pose")
    goal = _check_pose(goal, "goal pose")
    calls = [0]

    def checks() -> int:
        return primitives.checks() if primitives.checks is not None else calls[0]

    def edge_free(T_a, T_b) -> bool:
        calls[0] += 1
        return primitives.edge_free(T_a, T_b)

    checks_at_start = checks()

    def result(status: PlanStatus, path: np.ndarray | None, iterations: int,
               message: str) -> PlanResult:
        path = np.empty((0, 4, 4)) if path is None else path
        return PlanResult(status, path, iterations, clock() - t0,
                          checks() - checks_at_start, message)

    for T, status, what in ((start, PlanStatus.START_IN_COLLISION, "start"),
                            (goal, PlanStatus.GOAL_IN_COLLISION, "goal")):
        calls[0] += 1
        if not primitives.pose_free(T):
            return result(status, None, 0, f"the {what} pose is in collision")

    if edge_free(start, goal):
        return result(PlanStatus.SUCCESS, np.stack([start, goal]), 0,
                      "the straight edge from start to goal is free")

    def out_of_time() -> bool:
        return clock() - t0 > params.time_limit_s

    def extend(tree: _Tree, target: np.ndarray, max_steps: int) -> tuple[int, bool]:
        """Step from the node nearest ``target`` toward it until blocked, reached or
        ``max_steps`` taken; returns the last node and whether it is the target."""
        i = tree.nearest(target)
        for _ in range(max_steps):
            if np.array_equal(tree.poses[i], target):
                return i, True
            T_new = primitives.steer(tree.poses[i], target)
            if not edge_free(tree.poses[i], T_new) or out_of_time():
                return i, False
            i = tree.add(T_new, i)
        return i, bool(np.array_equal(tree.poses[i], target))

    tree_a, tree_b = _Tree(start, primitives.distance), _Tree(goal, primitives.distance)
    a_is_start = True
    extend_steps = 2**31 if params.greedy_extend else 1
    for iteration in range(1, params.max_iterations + 1):
        if out_of_time():
            return result(PlanStatus.TIME_LIMIT, None, iteration - 1,
                          f"no path within {params.time_limit_s:g} s "
                          f"({iteration - 1} iterations)")
        target = tree_b.root if rng.random() < params.goal_bias else primitives.sample(rng)
        i, _ = extend(tree_a, target, extend_steps)
        # Connect the other tree toward where this one got to (its nearest node to the sample
        # when the first step was blocked, as in motion-planners' rrt_connect).
        j, reached = extend(tree_b, tree_a.poses[i], 2**31)
        if reached:
            path = drop_repeated_poses(np.concatenate([tree_a.branch(i),
                                                       tree_b.branch(j)[::-1]]))
            if not a_is_start:
                path = path[::-1]
            return result(PlanStatus.SUCCESS, path, iteration,
                          f"connected after {iteration} iterations with "
                          f"{tree_a.size + tree_b.size} nodes")
        tree_a, tree_b = tree_b, tree_a
        a_is_start = not a_is_start
    return result(PlanStatus.ITERATION_LIMIT, None, params.max_iterations,
                  f"no path within {params.max_iterations} iterations")


# ---------------------------------------------------------------------------------------------
# Smoothing


def segment_lengths(path: np.ndarray, radius_m: float) -> np.ndarray:
    """(K − 1,) motion-bound lengths ``|Δt| + radius_m·Δθ`` of a (K, 4, 4) path's edges."""
    path = np.asarray(path, dtype=np.float64)
    return motion_bound(path[:-1], path[1:], radius_m)


def path_length(path: np.ndarray, radius_m: float) -> float:
    """Total motion-bound length of a (K, 4, 4) path in metres."""
    return float(segment_lengths(path, radius_m).sum())


def pose_at_length(path: np.ndarray, radius_m: float, length_m: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Poses at arc lengths ``length_m`` (metres of motion bound from the start) along the path.

    :returns: ``(poses (L, 4, 4), segment (L,))`` where ``segment`` is the edge each pose is on.
    """
    path = np.asarray(path, dtype=np.float64)
    seg = segment_lengths(path, radius_m)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    length_m = np.clip(np.atleast_1d(np.asarray(length_m, dtype=np.float64)), 0.0, cum[-1])
    index = np.clip(np.searchsorted(cum, length_m, side="right") - 1, 0, len(seg) - 1)
    poses = np.empty((len(length_m), 4, 4))
    for k, (i, a) in enumerate(zip(index, length_m, strict=True)):
        u = (a - cum[i]) / seg[i] if seg[i] > 0 else 0.0
        poses[k] = interpolate(path[i], path[i + 1], min(max(u, 0.0), 1.0))[0]
    return poses, index


def shortcut_path(path: np.ndarray, edge_free: Callable[[np.ndarray, np.ndarray], bool],
                  rng: np.random.Generator, iterations: int = 100,
                  radius_m: float = 0.2) -> np.ndarray:
    """Shortcut smoothing: ``iterations`` times, pick two points uniformly by arc length
    (motion-bound metric) and, if the straight interpolated edge between them is free, replace
    the stretch between them with it. The path never gets longer (triangle inequality) and stays
    free if ``edge_free`` is sound; the endpoints are kept.

    :param path: (K, 4, 4) free path, K ≥ 2.
    :returns: (K', 4, 4) the smoothed path.
    """
    path = np.asarray(path, dtype=np.float64).copy()
    for _ in range(iterations):
        total = path_length(path, radius_m)
        if len(path) < 3 or total <= 0:
            break
        (P_a, P_b), (i, j) = pose_at_length(path, radius_m, np.sort(rng.random(2) * total))
        if i == j:
            continue
        if edge_free(P_a, P_b):
            path = np.concatenate([path[:i + 1], P_a[None], P_b[None], path[j + 1:]])
            path = drop_repeated_poses(path)
    return path


def drop_repeated_poses(path: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """The (K, 4, 4) path without consecutive poses that coincide within ``tol`` (zero-length
    edges); the first and last poses are kept exactly."""
    path = np.asarray(path, dtype=np.float64)
    kept = [path[0]]
    for T in path[1:]:
        if np.abs(T - kept[-1]).max() > tol:
            kept.append(T)
    if len(path) > 1:
        if len(kept) == 1:
            kept.append(path[-1])
        kept[-1] = path[-1]
    return np.stack(kept)


def prune_vertices(path: np.ndarray,
                   edge_free: Callable[[np.ndarray, np.ndarray], bool]) -> np.ndarray:
    """Greedy vertex pruning: from each kept vertex, jump to the farthest later vertex reachable
    by one free edge. Never adds vertices, keeps both ends, and every new edge was checked.

    :returns: (K', 4, 4) with K' ≤ K.
    """
    path = np.asarray(path, dtype=np.float64)
    kept = [0]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not edge_free(path[i], path[j]):
            j -= 1
        kept.append(j)
        i = j
    return path[kept]
