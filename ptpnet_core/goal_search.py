"""The expert's goal pose: a small deterministic search around the shoe's annotated goal.

Why. The annotation (``shoe.goal``: the catch point at the centre of the opening, 3 cm above the
insole, finger toward the toe) says where the hook should be, not how far its 45 mm finger must
reach under the vamp for the shoe to stay on it. Put exactly there, the finger holds many shoes
by its last 5–15 mm and the judge calls the pick SLIPS_OFF; a high heel's forefoot falls away
under a level finger. The shoe README allows a planner to derive its own goal pose from the
annotation; this module does, using the full 3-D shoe as the paper's expert does.

Candidates. From the annotated pose ``T_S_G`` (``expert.goal_pose``: E's origin at
``goal.position``, x along ``goal.finger_direction``, z up) the catch point moves by ``a`` along
the annotated finger direction and ``h`` up (z of S), and the hook turns by ``yaw`` about z of S
and pitches its finger ``pitch`` down about its own y::

    T_S_E = Trans(p_G + a·f + h·z) · Rz(yaw) · R_G · Ry(pitch)

over the grids ``goal_along_finger_m × goal_height_m × goal_pitch_down_deg × goal_yaw_deg`` of
``ExpertConfig`` (the annotated pose itself is always one of them).

Score. Each candidate is judged statically as "goal pose, then a straight ``lift_height_m`` lift"
by :func:`static_verdicts`, a vectorised (numba) re-implementation of the judge's criteria
(``judge.py``: approach penetration at the goal, cavity, engagement on the lift, swing, table
clearance, captured finger length, side walls, slide) in which rays are traced through the
shoe's signed-distance grid instead of its triangles; ``test_goal_search`` checks it against
``judge_pick``. A candidate must be free with the planner's ``clearance_margin_m`` at the
nominal placement and pick there. It is then judged at ``ROBUST_PLACEMENTS``: the shoe moved
by ±``placement_error_m`` in x and y and turned by ±``placement_yaw_error_deg`` about z through
S's origin (Experiment 1's placement errors), where its goal may penetrate by the judge's
``shoe_tolerance_m``. The candidate's margin at a placement is its captured finger length
minus the judge's ``capture_length_m`` (−∞ if it fails there), capped at
``goal_capture_slack_m``; its score is the worst margin over the placements, in whole
millimetres. Candidates are ranked by score, then by how little they deviate from the
annotation (``deviation``), then by clearance at the goal: the annotated pose wins whenever it
already holds with the full slack everywhere.

The ranking is a function of the shoe, the hook and the configs only (no random numbers), and
is cached per shoe and goal on the expert's ``ShoeChecker``.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numba
import numpy as np

from ptpnet_core import se3
from ptpnet_core.hook import BEND, FINGER
from ptpnet_core.judge import CAVITY_DIRECTIONS, cast_rays
from ptpnet_core.sdf import sample_trilinear

# Codes of static_verdicts, in the judge's order of checks; names for reasons.
PICKED, PENETRATES, NEAR_MISS, NO_ENGAGEMENT, TOO_LATE, SHORT_HOLD, NO_SIDE_WALL, SLIDES = \
    range(8)
CODE_NAMES = ("picks", "penetrates the shoe or table at the goal", "is outside the cavity",
              "never engages on the lift", "is caught too late to clear the table",
              "holds too little finger under the shoe", "has no side wall at the finger",
              "lets the shoe slide off the pitched finger")
#: The placements each candidate must survive, as (x, y, yaw) multiples of the configured
#: errors: the nominal one, each error alone, and the eight corners of the error box.
ROBUST_PLACEMENTS = np.array(
    [(0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1),
     *itertools.product((-1, 1), repeat=3)], dtype=np.float64)
# Sphere tracing: a ray hits where the distance falls below this, and never steps less.
_HIT_M = 2e-4
_MIN_STEP_M = 2e-4
_MAX_TRACE_STEPS = 4000
# The judge's cavity rays (a global array: numba compiles it in as a constant).
_CAVITY_DIRS = np.array(list(CAVITY_DIRECTIONS.values()), dtype=np.float64)
# The judge ignores ray hits closer than this to the origin (judge._RAY_START_M).
_RAY_START_M = 1e-6
# Deviation from the annotation: metres per radian of turn (a 5° turn ~ 4 mm of travel).
_DEVIATION_M_PER_RAD = 0.05


# ---------------------------------------------------------------------------------------------
# Kernels


@numba.njit(cache=True, inline="always")
def _sdf(grid, origin, h, p) -> float:
    return sample_trilinear(grid, origin, h, p[0], p[1], p[2])


@numba.njit(cache=True)
def _trace(grid, origin, h, lipschitz, o, u, t_max) -> float:
    """Distance from ``o`` along unit ``u`` to the first surface of the grid (sphere tracing:
    steps of distance / Lipschitz, so it never jumps a surface), inf beyond ``t_max``."""
    t = _RAY_START_M
    p = np.empty(3)
    for _ in range(_MAX_TRACE_STEPS):
        for i in range(3):
            p[i] = o[i] + t * u[i]
        d = _sdf(grid, origin, h, p)
        if d < _HIT_M:
            return t
        t += max(d / lipschitz, _MIN_STEP_M)
        if t > t_max:
            return np.inf
    return t  # grazing a surface all along: count it as touching


@numba.njit(cache=True, inline="always")
def _rotation(axis, angle):
    """(3, 3) rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = axis[0], axis[1], axis[2]
    C = 1 - c
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    R[1, 0], R[1, 1], R[1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    R[2, 0], R[2, 1], R[2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    return R


@numba.njit(cache=True)
def _judge_static(T, grid, origin, h, lipschitz, centres, radius, catching, finger, tip, middle,
                  spacing, com, hull, params, out):
    """One candidate: ``T`` (4, 4) goal pose of E in S (the table z = 0, gravity −z), lifted
    straight up. Writes (code, held finger length m, engagement height m) into ``out[:3]``, and
    for SLIDES the finger tip and the finger's direction in the hung shoe's frame into
    ``out[3:6]`` and ``out[6:9]``.

    ``params``: lift_m, step_m, shoe_tolerance_m, table_tolerance_m, contact_tolerance_m,
    engage_normal_z, capture_height_m, capture_length_m, table_clearance_m, sin(slide angle),
    ray length (the shoe's bounding-box diagonal), swing step (rad), table height in S."""
    lift, step, shoe_tol, table_tol, contact_tol, engage_z = (params[0], params[1], params[2],
                                                               params[3], params[4], params[5])
    cap_h, cap_len, table_clear, sin_slide, ray_len, swing_step = (params[6], params[7],
                                                                    params[8], params[9],
                                                                    params[10], params[11])
    table_z = params[12]
    out[0], out[1], out[2] = PENETRATES, 0.0, np.nan
    R = T[:3, :3]
    t = T[:3, 3]
    K = centres.shape[0]
    W = np.empty((K, 3))  # sphere centres at the goal, in S
    for k in range(K):
        for i in range(3):
            W[k, i] = R[i, 0] * centres[k, 0] + R[i, 1] * centres[k, 1] + R[i, 2] * centres[k, 2] \
                + t[i]
    # Approach: the goal pose is its last pose.
    for k in range(K):
        if radius - _sdf(grid, origin, h, W[k]) > shoe_tol \
                or radius - (W[k, 2] - table_z) > table_tol:
            return
    # Cavity: catch point and finger tip in air, material along the judge's CAVITY_DIRECTIONS.
    out[0] = NEAR_MISS
    points = np.empty((2, 3))
    points[0] = t
    points[1] = W[tip]
    for j in range(2):
        if _sdf(grid, origin, h, points[j]) < 0:
            return
        for d in range(_CAVITY_DIRS.shape[0]):
            if _trace(grid, origin, h, lipschitz, points[j], _CAVITY_DIRS[d], ray_len) > ray_len:
                return
    # Lift: the first step at which a catching sphere touches material that faces down.
    out[0] = NO_ENGAGEMENT
    n = max(1, math.ceil(lift / step))
    eps = h / 2
    p = np.empty(3)
    engaged_step, best = -1, np.inf
    contact = np.empty(3)
    for s in range(n + 1):
        rise = lift * s / n
        for k in range(K):
            if not catching[k]:
                continue
            p[0], p[1], p[2] = W[k, 0], W[k, 1], W[k, 2] + rise
            d = _sdf(grid, origin, h, p)
            if d - radius > contact_tol or d - radius >= best:
                continue
            g = np.empty(3)
            for i in range(3):
                p[i] += eps
                plus = _sdf(grid, origin, h, p)
                p[i] -= 2 * eps
                minus = _sdf(grid, origin, h, p)
                p[i] += eps
                g[i] = (plus - minus) / (2 * eps)
            norm = math.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
            if norm > 1e-12 and g[2] < engage_z * norm:
                best = d - radius
                engaged_step = s
                for i in range(3):
                    contact[i] = p[i] - g[i] / norm * d
        if engaged_step >= 0:
            break
    if engaged_step < 0:
        return
    rise_engage = lift * engaged_step / n
    out[2] = rise_engage
    # Swing about the contact until the centre of mass hangs below it, or the shoe rests on
    # the hook (it would press into it by more than the tolerance).
    down = com - contact
    norm = math.sqrt(down[0] ** 2 + down[1] ** 2 + down[2] ** 2)
    Rs = np.eye(3)
    if norm > 1e-9:
        a = down / norm
        axis = np.array([-a[1], a[0], 0.0])  # a × (0, 0, −1)
        s_ = math.sqrt(axis[0] ** 2 + axis[1] ** 2)
        full = math.atan2(s_, -a[2])
        if s_ > 1e-12:
            axis /= s_
        elif a[2] < 0:
            full = 0.0
        else:
            fx = R[:, 0] - (R[0, 0] * a[0] + R[1, 0] * a[1] + R[2, 0] * a[2]) * a
            axis = fx / math.sqrt(fx[0] ** 2 + fx[1] ** 2 + fx[2] ** 2)
        m = max(1, math.ceil(full / swing_step))
        if full > 0:
            q = np.empty(3)
            for j in range(1, m + 1):
                Rj = _rotation(axis, full * j / m)
                pressed = False
                for k in range(K):
                    # The hook at engagement, in the swung shoe's frame.
                    for i in range(3):
                        p[i] = W[k, i] - contact[i] + (rise_engage if i == 2 else 0.0)
                    for i in range(3):
                        q[i] = Rj[0, i] * p[0] + Rj[1, i] * p[1] + Rj[2, i] * p[2] + contact[i]
                    if radius - _sdf(grid, origin, h, q) > shoe_tol:
                        pressed = True
                        break
                if pressed:
                    break
                Rs = Rj
    # The hung shoe rides up to the end of the lift: x_W = Rs (x − contact) + contact + b ẑ.
    b = lift - rise_engage
    lowest = np.inf
    for v in range(hull.shape[0]):
        z = (Rs[2, 0] * (hull[v, 0] - contact[0]) + Rs[2, 1] * (hull[v, 1] - contact[1])
             + Rs[2, 2] * (hull[v, 2] - contact[2]) + contact[2] + b)
        lowest = min(lowest, z)
    if lowest - table_z < table_clear:
        out[0] = TOO_LATE
        return
    # Capture, in the hung shoe's frame: x = Rsᵀ (x_W − contact − b ẑ − ...) + contact, where
    # the hook's end pose is the goal raised by the lift.
    up = np.array([Rs[2, 0], Rs[2, 1], Rs[2, 2]])
    q = np.empty(3)
    held = 0.0
    F = np.empty((K, 3))
    for k in range(K):
        for i in range(3):
            p[i] = W[k, i] - contact[i] + (rise_engage if i == 2 else 0.0)
        for i in range(3):
            F[k, i] = Rs[0, i] * p[0] + Rs[1, i] * p[1] + Rs[2, i] * p[2] + contact[i]
    for k in range(K):
        if finger[k] and _trace(grid, origin, h, lipschitz, F[k], up, cap_h) <= cap_h:
            held += spacing
    out[1] = held
    if held < cap_len:
        out[0] = SHORT_HOLD
        return
    side = np.array([0.0, 1.0, 0.0])
    for k in (tip, middle):
        for sign in (1.0, -1.0):
            if _trace(grid, origin, h, lipschitz, F[k], sign * side, ray_len) > ray_len:
                out[0] = NO_SIDE_WALL
                return
    if R[2, 0] < -sin_slide:
        ahead = np.empty(3)
        for i in range(3):
            ahead[i] = Rs[0, i] * R[0, 0] + Rs[1, i] * R[1, 0] + Rs[2, i] * R[2, 0]
        if _trace(grid, origin, h, lipschitz, F[tip], ahead, cap_h) > cap_h:
            # The caller checks this ray on the mesh: the grid misses edges thinner than a voxel.
            out[0] = SLIDES
            for i in range(3):
                out[3 + i] = F[tip, i]
                out[6 + i] = ahead[i]
            return
    out[0] = PICKED


@numba.njit(cache=True, parallel=True)
def _judge_static_many(T, grid, origin, h, lipschitz, centres, radius, catching, finger, tip,
                       middle, spacing, com, hull, params, out):
    for m in numba.prange(T.shape[0]):
        _judge_static(T[m], grid, origin, h, lipschitz, centres, radius, catching, finger, tip,
                      middle, spacing, com, hull, params, out[m])


# ---------------------------------------------------------------------------------------------
# The shoe and hook as the static judge needs them


@dataclass(frozen=True, eq=False)
class StaticJudge:
    """The judge's criteria for "goal pose, then a straight lift" on one shoe, vectorised.

    Build it with :meth:`build`; call :meth:`__call__` on (M, 4, 4) goal poses of E in S.
    """

    grid: object
    lipschitz: float
    centres: np.ndarray  # (K, 3) hook sphere centres in E
    radius: float
    catching: np.ndarray  # (K,) bool: bend or finger
    finger: np.ndarray  # (K,) bool
    tip: int
    middle: int
    spacing: float
    com: np.ndarray  # (3,) the shoe's centre of mass in S
    hull: np.ndarray  # (H, 3) convex-hull vertices of the mesh in S (the lowest points)
    params: np.ndarray
    mesh: object  # the shoe's TriangleMesh in S, for the rays the grid cannot resolve

    @classmethod
    def build(cls, shoe, hook, grid, judge_config, lift_m: float,
              table_z_m: float = 0.0) -> StaticJudge:
        """:param grid: the shoe's ``SignedDistanceGrid`` in S.
        :param judge_config: the judge's ``JudgeConfig`` (tolerances).
        :param lift_m: height of the straight lift, metres.
        :param table_z_m: height of the table in S, metres."""
        from scipy.spatial import ConvexHull

        from ptpnet_core.judge import mass_centre

        centres, radius = hook.collision_spheres()
        centres = np.ascontiguousarray(centres, dtype=np.float64)
        parts = np.asarray(hook.part_of_sphere)
        finger = parts == FINGER
        index = np.flatnonzero(finger)
        fx = centres[index, 0]
        tip = int(index[np.argmax(fx)])
        middle = int(index[np.argmin(np.abs(fx - 0.5 * (fx.min() + fx.max())))])
        spacing = float(np.ptp(fx)) / max(len(index) - 1, 1)
        vertices = shoe.mesh.vertices
        hull = np.ascontiguousarray(vertices[ConvexHull(vertices).vertices])
        lo, hi = shoe.mesh.bounds()
        c = judge_config
        params = np.array([lift_m, c.max_step_m, c.shoe_tolerance_m, c.table_tolerance_m,
                           c.contact_tolerance_m, c.engage_normal_z, c.capture_height_m,
                           c.capture_length_m, c.table_clearance_m,
                           math.sin(math.radians(c.slide_angle_deg)),
                           float(np.linalg.norm(hi - lo)), math.radians(1.0), table_z_m])
        return cls(grid, max(1.0, float(grid.lipschitz())), centres, float(radius),
                   np.isin(parts, (BEND, FINGER)), finger, tip, middle, spacing,
                   np.asarray(mass_centre(shoe.mesh), dtype=np.float64), hull, params,
                   shoe.mesh)

    @property
    def capture_length_m(self) -> float:
        return float(self.params[7])

    def __call__(self, T_S_E: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Judge (M, 4, 4) goal poses, each followed by the straight lift.

        :returns: ``(code (M,) int, held_m (M,), engage_height_m (M,))``: the first criterion
            that fails (``PICKED`` … ``SLIDES``), the finger length with material within
            ``capture_height_m`` above it once the shoe hangs (0 when it does not get that
            far), and how far into the lift the hook engages (nan if it does not).
        """
        T = np.ascontiguousarray(np.asarray(T_S_E, dtype=np.float64).reshape(-1, 4, 4))
        out = np.empty((len(T), 9))
        g = self.grid
        _judge_static_many(T, g.values, g.origin, g.voxel_m, self.lipschitz, self.centres,
                           self.radius, self.catching, self.finger, self.tip, self.middle,
                           self.spacing, self.com, self.hull, self.params, out)
        codes = out[:, 0].astype(np.int64)
        # The slide check's ray grazes the footbed or a tapering edge of the upper, which the
        # grid's voxels can miss; the judge casts it on the mesh, and so does this.
        slides = np.flatnonzero(codes == SLIDES)
        if len(slides):
            ahead = cast_rays(self.mesh, out[slides, 3:6], out[slides, 6:9])
            codes[slides[ahead <= self.params[6]]] = PICKED
        return codes, out[:, 1], out[:, 2]


def trace_rays(grid, origins: np.ndarray, directions: np.ndarray, max_m: float) -> np.ndarray:
    """(R,) distance along each ray to the first surface of ``grid`` (sphere tracing), inf when
    none lies within ``max_m``: the grid counterpart of ``judge.cast_rays``.

    :param origins: (R, 3) ray origins in the grid's frame, metres.
    :param directions: (R, 3) unit directions.
    """
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    lipschitz = max(1.0, float(grid.lipschitz()))
    return np.array([_trace(grid.values, grid.origin, grid.voxel_m, lipschitz, o, u, max_m)
                     for o, u in zip(origins, directions, strict=True)])


# ---------------------------------------------------------------------------------------------
# The search


@dataclass(frozen=True)
class GoalCandidate:
    """One ranked goal pose.

    :param T_S_E: (4, 4) the goal pose of E in S.
    :param along_m: catch point moved along the annotated finger direction, metres.
    :param height_m: catch point moved up, metres.
    :param pitch_down_deg: finger pitched down about E's y, degrees.
    :param yaw_deg: hook turned about z of S, degrees.
    :param score_m: worst margin over the placements (see the module docstring), metres.
    :param held_m: captured finger length at the nominal placement, metres.
    :param clearance_m: the hook's clearance at the goal, metres.
    :param robust: picks at every placement of ``ROBUST_PLACEMENTS``.
    """

    T_S_E: np.ndarray
    along_m: float
    height_m: float
    pitch_down_deg: float
    yaw_deg: float
    score_m: float
    held_m: float
    clearance_m: float
    robust: bool

    @property
    def annotated(self) -> bool:
        return self.along_m == self.height_m == self.pitch_down_deg == self.yaw_deg == 0

    @property
    def deviation(self) -> float:
        """How far the candidate is from the annotation: |a| + |h| + 0.05 m/rad × (|pitch| +
        |yaw|), metres."""
        return (abs(self.along_m) + abs(self.height_m) + _DEVIATION_M_PER_RAD
                * math.radians(abs(self.pitch_down_deg) + abs(self.yaw_deg)))

    def describe(self) -> str:
        if self.annotated:
            where = "the annotated goal"
        else:
            where = (f"the annotated goal moved {self.along_m * 1000:+.0f} mm along the finger, "
                     f"{self.height_m * 1000:+.0f} mm up, finger {self.pitch_down_deg:.0f}° "
                     f"down, yawed {self.yaw_deg:+.0f}°")
        return (f"{where} (holds {self.held_m * 1000:.0f} mm of finger, worst margin "
                f"{self.score_m * 1000:+.0f} mm over {len(ROBUST_PLACEMENTS)} placements"
                f"{'' if self.robust else ', not robust'})")


@dataclass(frozen=True)
class GoalSearch:
    """The ranked goal poses of one shoe.

    :param candidates: nominally picking, collision-free candidates, best first (may be empty).
    :param reason: one line: which candidate leads, or why there is none.
    :param evaluated: candidates looked at.
    :param failures: ``{criterion name: count}`` of why the others were dropped.
    :param time_s: seconds the search took.
    """

    candidates: tuple[GoalCandidate, ...]
    reason: str
    evaluated: int
    failures: dict
    time_s: float


def candidate_poses(T_S_G: np.ndarray, config) -> tuple[np.ndarray, np.ndarray]:
    """The candidate goal poses around the annotated pose ``T_S_G`` (module docstring).

    :param config: the ``ExpertConfig`` (its ``goal_*`` grids).
    :returns: ``(T (C, 4, 4), offsets (C, 4))``, offsets = (along m, height m, pitch down deg,
        yaw deg); the annotated pose first.
    """
    grids = [config.goal_along_finger_m, config.goal_height_m, config.goal_pitch_down_deg,
             config.goal_yaw_deg]
    offsets = [(0.0, 0.0, 0.0, 0.0)]
    offsets += [o for o in itertools.product(*grids) if any(v != 0 for v in o)]
    offsets = np.array(offsets, dtype=np.float64)
    f = T_S_G[:3, 0]
    z = np.array([0.0, 0.0, 1.0])
    T = np.empty((len(offsets), 4, 4))
    for i, (a, hgt, pitch, yaw) in enumerate(offsets):
        R = se3.rot_z(math.radians(yaw)) @ T_S_G[:3, :3] @ se3.rot_y(math.radians(pitch))
        T[i] = se3.make_transform(R, T_S_G[:3, 3] + a * f + hgt * z)
    return T, offsets


def placement_offsets(config) -> np.ndarray:
    """(P, 4, 4) the shoe displacements ``dT`` of ``ROBUST_PLACEMENTS`` (in S at the nominal
    placement: translation in x, y and yaw about z through S's origin)."""
    out = np.empty((len(ROBUST_PLACEMENTS), 4, 4))
    for i, (x, y, yaw) in enumerate(ROBUST_PLACEMENTS):
        out[i] = se3.make_transform(se3.rot_z(math.radians(yaw * config.placement_yaw_error_deg)),
                                    [x * config.placement_error_m,
                                     y * config.placement_error_m, 0.0])
    return out


def search_goals(shoe, T_S_G: np.ndarray, config, collision, judge: StaticJudge) -> GoalSearch:
    """Rank the candidate goal poses of ``shoe`` (module docstring).

    :param T_S_G: (4, 4) the annotated goal pose (``expert.goal_pose``).
    :param config: the ``ExpertConfig``.
    :param collision: the shoe's ``collision.HookCollisionChecker`` (clearance with the table).
    :param judge: the shoe's :class:`StaticJudge`.
    """
    t0 = time.perf_counter()
    T, offsets = candidate_poses(T_S_G, config)
    failures: dict = {}
    clearance = collision.clearance(T)
    free = clearance >= config.clearance_margin_m
    failures[f"closer than {config.clearance_margin_m * 1000:g} mm to the shoe or table"] = \
        int((~free).sum())
    index = np.flatnonzero(free)
    codes, held, _ = judge(T[index])
    for code in range(1, len(CODE_NAMES)):
        count = int((codes == code).sum())
        if count:
            failures[CODE_NAMES[code]] = count
    index, held = index[codes == PICKED], held[codes == PICKED]
    dT_inv = se3.invert(placement_offsets(config))
    # The trajectory is fixed while the shoe moves: in the moved shoe's frame the goal pose is
    # dT⁻¹ · T.
    moved = np.einsum("pij,cjk->cpik", dT_inv, T[index])
    c_codes, c_held, _ = judge(moved.reshape(-1, 4, 4))
    c_codes = c_codes.reshape(len(index), len(dT_inv))
    margin = np.minimum(c_held.reshape(len(index), len(dT_inv)) - judge.capture_length_m,
                        config.goal_capture_slack_m)
    margin[c_codes != PICKED] = -np.inf
    # Whole millimetres, so that near-ties go to the candidate nearer the annotation.
    score = np.floor(margin.min(axis=1) * 1000 + 1e-6) / 1000
    candidates = [GoalCandidate(T[i], *(float(v) for v in offsets[i]), float(s), float(hd),
                                float(clearance[i]), bool(np.isfinite(s)))
                  for i, s, hd in zip(index, score, held, strict=True)]
    # Not robust: ranked after the robust ones by how many placements they pick.
    n_picked = (c_codes == PICKED).sum(axis=1)
    picked_at = dict(zip(index.tolist(), n_picked.tolist(), strict=True))
    order = sorted(range(len(candidates)), key=lambda k: (
        -picked_at[int(index[k])], -candidates[k].score_m, candidates[k].deviation,
        -candidates[k].clearance_m))
    ranked = tuple(candidates[k] for k in order)
    if ranked:
        reason = f"goal: {ranked[0].describe()}"
    else:
        why = ", ".join(f"{n} {name}" for name, n in failures.items() if n)
        reason = (f"no goal pose among the {len(T)} around the annotation picks the shoe with a "
                  f"straight {judge.params[0]:.2f} m lift: {why}")
    return GoalSearch(ranked, reason, len(T), failures, time.perf_counter() - t0)
