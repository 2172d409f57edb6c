"""Time a joint path with ruckig (free edition) under velocity, acceleration and jerk limits and
sample it at the control rate: the setpoints the trajectory streamer sends.

Ruckig's free edition plans one state-to-state motion; intermediate waypoints are Ruckig Pro.
So the path is a chain of segments, one per pair of consecutive dense joint points, each from
(position, pass-through velocity, zero acceleration) to the next. Pass-through velocities follow
the path's tangent, at most the velocity limit, and fade to zero at sharp corners, at the start
and at the end. After timing, the sampled setpoints are checked against the limits and their
FK hook path against the planned Cartesian path. Where a segment drifts more than the bound, the
speeds at its ends are halved (set to rest at once where halving did not help) and the speeds
around them are planned anew to match; beside a point stopped so, the velocity follows the
segment from it, which ruckig then phase-synchronises onto its straight joint-space line. At
worst this ends in rest-to-rest phase-synchronised segments, which move on straight joint-space
lines (those the IK densified for the bound).

The setpoints are integrated from each segment's own jerk profiles (ruckig's ``profiles``; the
same states as its ``at_time`` to rounding, tested) and the speed plan's loops are compiled with
numba: per-call overhead, not arithmetic, was the cost of timing a trajectory.

Units: radians, rad/s, rad/s², rad/s³, seconds; positions (K, 6) in the robot's joint order.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from ptpnet_core import chain_kernels
from ptpnet_core.errors import PtpnetError
from ptpnet_core.kinematics import JointLimits, JointPath

#: Pass-through speed falls linearly from full at a straight path to zero at this angle between
#: the joint-space directions (normalised by the velocity limits) before and after a point.
CORNER_ANGLE_DEG = 60.0
#: Share of the acceleration and jerk limits the pass-through speed plan may use (the rest is
#: margin for the tangent not being exactly the segment direction).
SPEED_PLAN_FRACTION = 0.8
#: Travel a joint may make against its segment's direction when its pass-through velocity
#: points the other way (it then stops and turns within the segment), radians.
OVERSHOOT_RAD = 0.002
#: Halvings of a pass-through velocity next to a straying segment before it is set to zero.
MAX_HALVINGS = 3
#: A straying segment whose worst deviation after slowing down is still above this share of
#: what it was gets its ends set to rest at once (see ``time_joint_path``).
STALL_RATIO = 0.7
#: Rounds of slowing down and retiming straying segments. A point is at rest after
#: MAX_HALVINGS + 1 slow-downs, but a round judged fine on the segments' own samples can still
#: stray at the setpoints' phase and take another round; 12 left an expert trajectory placed
#: as in the cell one round short.
MAX_REPAIR_ROUNDS = 20
#: Relative slack on the limit checks (ruckig meets limits to rounding).
LIMIT_TOLERANCE = 1e-6


class TimingError(PtpnetError):
    """A joint path cannot be timed: bad limits or rate, a ruckig failure, or setpoints that
    leave the limits or the planned Cartesian path."""


@dataclass(frozen=True, eq=False)
class TimedTrajectory:
    """Setpoints of a timed joint path at the control rate.

    :param times: (K,) seconds from the start, ``k / control_rate_hz``, strictly increasing;
        the last sample is at or just after ``duration_s`` (the end state, at rest).
    :param positions: (K, 6) joint positions, radians.
    :param velocities: (K, 6) rad/s.
    :param accelerations: (K, 6) rad/s².
    :param duration_s: length of the motion, seconds.
    :param control_rate_hz: sample rate of ``times``.
    :param path_start_s: when the planned hook path starts (after the transfer move from the
        current joint state to the first waypoint; 0 without one).
    :param max_deviation_m: largest distance of E's origin (FK of the setpoints from
        ``path_start_s`` on) from the planned piecewise-linear hook path, metres.
    :param repair_rounds: rounds of slowing down pass-through points next to segments that
        strayed from the planned path (0 when the first timing kept within the bound).
    :param joint_names: the joints of the columns.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    duration_s: float
    control_rate_hz: float
    path_start_s: float
    max_deviation_m: float
    repair_rounds: int
    joint_names: tuple[str, ...]
    _starts: np.ndarray = field(repr=False)
    _segments: tuple = field(repr=False)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact (positions, velocities, accelerations), each (6,), at ``t`` seconds from the
        start; before 0 the start state and after ``duration_s`` the end state (at rest).

        :raises TimingError: if ``t`` is not finite.
        """
        if not math.isfinite(t):
            raise TimingError(f"sample time must be finite, got {t!r}")
        return _evaluate(self._starts, self._segments, t)


def _evaluate(starts: np.ndarray, segments: tuple, t: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = int(np.searchsorted(starts, t, side="right")) - 1
    k = min(max(k, 0), len(segments) - 1)
    trajectory = segments[k]
    local = min(max(t - starts[k], 0.0), trajectory.duration)
    p, v, a = trajectory.at_time(local)
    return np.array(p), np.array(v), np.array(a)


@numba.njit(cache=True, nogil=True)
def _speed_change_distance(v0: float, v1: float, accel: float, jerk: float) -> float:
    """Shortest distance over which a jerk-limited motion changes speed from ``v0`` to ``v1``
    (both >= 0) starting and ending at zero acceleration: the symmetric profile covers the
    mean speed times its duration (trapezoidal acceleration, or triangular below a²/j)."""
    dv = abs(v1 - v0)
    duration = dv / accel + accel / jerk if dv >= accel * accel / jerk else 2.0 * math.sqrt(
        dv / jerk)
    return 0.5 * (v0 + v1) * duration


@numba.njit(cache=True, nogil=True)
def _reachable_speed(v0: float, cap: float, length: float, accel: float, jerk: float) -> float:
    """Largest speed <= ``cap`` reachable from ``v0`` within ``length``, in closed form: with
    dv = v1 - v0, :func:`_speed_change_distance` is (2·v0 + dv)·sqrt(dv/j) below dv = a²/j (a
    cubic in x = sqrt(dv): x³ + 2·v0·x = L·sqrt(j), one positive root) and
    (v0 + dv/2)·(dv/a + a/j) above it (a quadratic in dv); both increase with dv."""
    if cap <= v0 or _speed_change_distance(v0, cap, accel, jerk) <= length:
        return cap
    if length <= 0.0:
        return v0
    if _speed_change_distance(v0, v0 + accel * accel / jerk, accel, jerk) >= length:
        # Cardano for x³ + p·x - q = 0 with p = 2·v0 >= 0, q = L·sqrt(j) > 0.
        # Cardano cancels badly when v0 dominates; two Newton steps polish the root.
        p, q = 2.0 * v0, length * math.sqrt(jerk)
        root = math.sqrt(q * q / 4.0 + p * p * p / 27.0)
        x = (q / 2.0 + root) ** (1.0 / 3.0) - math.copysign(abs(root - q / 2.0) ** (1.0 / 3.0),
                                                            root - q / 2.0)
        for _ in range(2):
            x -= (x * x * x + p * x - q) / (3.0 * x * x + p)
        dv = x * x
    else:
        # dv²/(2a) + dv·(v0/a + a/(2j)) + v0·a/j - L = 0, the positive root in the form that
        # does not cancel.
        qa, qb, qc = 0.5 / accel, v0 / accel + accel / (2.0 * jerk), v0 * accel / jerk - length
        dv = -2.0 * qc / (qb + math.sqrt(qb * qb - 4.0 * qa * qc))
    # Rounding (of v0 + dv above all, when dv is tiny beside v0) must not put the speed past
    # what the length allows: the bisection this replaces never did.
    v1 = min(cap, v0 + dv * (1.0 - 1e-9))
    while v1 > v0 and _speed_change_distance(v0, v1, accel, jerk) > length:
        v1 = v0 + (v1 - v0) * 0.999
    return max(v0, v1)


def pass_through_velocities(points: np.ndarray, limits: JointLimits,
                            corner_angle_deg: float = CORNER_ANGLE_DEG,
                            limit_fraction: float = SPEED_PLAN_FRACTION,
                            max_speed: np.ndarray | None = None) -> np.ndarray:
    """(M, 6) velocities at the joint points (M, 6), rad/s: zero at both ends; inside, along
    the central-difference tangent (beside a point ``max_speed`` stops: along the segment from
    it, so that the segment phase-synchronises onto its straight line) at a path speed that
    (1) keeps every joint within its velocity limit, (2) falls to zero at sharp corners
    (factor 1 on a straight path, 0 at ``corner_angle_deg`` between the joint-space directions
    divided by the velocity limits), and (3) can be reached from, and braked to, the
    neighbouring points' speeds over the segment between them under ``limit_fraction`` of the
    acceleration and jerk limits (a forward and a backward pass, jerk-limited with zero
    acceleration at every point, as the segments are timed).

    :param max_speed: (M,) optional further caps on the path speed (the norm of each
        velocity) at the points: the timing's repair slows points down through it, so that
        the neighbours' speeds are planned to match."""
    M = len(points)
    V = np.zeros_like(points)
    if M < 3:
        return V
    vmax, amax, jmax = limits.velocity, limits.acceleration, limits.jerk
    D = np.diff(points, axis=0)
    length = np.linalg.norm(D, axis=1)
    moving = length > 0
    unit = np.zeros_like(D)
    unit[moving] = D[moving] / length[moving, None]
    # Path-speed limits on each straight segment, set by the joint that binds first.
    with np.errstate(divide="ignore"):
        seg_accel = limit_fraction / np.abs(unit / amax).max(axis=1)
        seg_jerk = limit_fraction / np.abs(unit / jmax).max(axis=1)
    tangent = np.zeros_like(points)
    cap = np.zeros(M)
    corner_cap = np.zeros(M)
    _corner_caps(points, D, moving, vmax, math.cos(math.radians(corner_angle_deg)), tangent,
                 cap, corner_cap)
    if max_speed is not None:
        cap = np.minimum(cap, max_speed)
        # Beside a point the caps stop, the velocity follows the segment from it: a segment
        # from rest to a velocity along its own direction phase-synchronises, i.e. runs on its
        # straight joint-space line. (Beside the ends and sharp corners the tangent stays: on
        # the benchmark trajectories, the segment's direction there gave slower motions.)
        _follow_stopped(unit, vmax, np.asarray(max_speed, dtype=np.float64), corner_cap,
                        tangent, cap)
    speed = cap.copy()
    _plan_speeds(speed, length, moving, seg_accel, seg_jerk)
    V[1:-1] = speed[1:-1, None] * tangent[1:-1]
    # The path-speed plan treats each segment as straight along its own direction, while the
    # velocities follow the tangents at the points; make every joint's own speed change fit in
    # its own travel too, or ruckig detours (overshoots and comes back) to meet it.
    _fit_joint_changes(V, D, limit_fraction * amax, limit_fraction * jmax, 4)
    return V


@numba.njit(cache=True, nogil=True)
def _corner_caps(points: np.ndarray, D: np.ndarray, moving: np.ndarray, vmax: np.ndarray,
                 cos_max: float, tangent: np.ndarray, cap: np.ndarray,
                 corner_cap: np.ndarray) -> None:
    """For each inner point of :func:`pass_through_velocities`: the central-difference unit
    tangent, the corner factor (1 straight, 0 at the corner angle, between the directions
    scaled by the velocity limits) and the path speed that keeps every joint within its
    limit, into ``tangent`` (M, 6), ``corner_cap`` and ``cap`` (M,)."""
    M, dof = points.shape
    norm_n = np.zeros(M - 1)
    for k in range(M - 1):
        v = 0.0
        for j in range(dof):
            v += (D[k, j] / vmax[j]) ** 2
        norm_n[k] = math.sqrt(v)
    for i in range(1, M - 1):
        if not (moving[i - 1] and moving[i]):
            continue
        dot = 0.0
        for j in range(dof):
            dot += (D[i - 1, j] / vmax[j]) * (D[i, j] / vmax[j])
        cos = dot / (norm_n[i - 1] * norm_n[i])
        corner = min(max((cos - cos_max) / (1.0 - cos_max), 0.0), 1.0)
        chord_norm = 0.0
        for j in range(dof):
            chord_norm += (points[i + 1, j] - points[i - 1, j]) ** 2
        chord_norm = math.sqrt(chord_norm)
        if corner == 0.0 or chord_norm == 0.0:
            continue
        worst = 0.0
        for j in range(dof):
            tangent[i, j] = (points[i + 1, j] - points[i - 1, j]) / chord_norm
            worst = max(worst, abs(tangent[i, j] / vmax[j]))
        corner_cap[i] = corner
        cap[i] = corner / worst


@numba.njit(cache=True, nogil=True)
def _follow_stopped(unit: np.ndarray, vmax: np.ndarray, max_speed: np.ndarray,
                    corner_cap: np.ndarray, tangent: np.ndarray, cap: np.ndarray) -> None:
    """Beside a point ``max_speed`` stops (and not between two such), the tangent becomes the
    direction of the segment from the stopped point, its speed capped as the corner's and
    ``max_speed``'s; in place."""
    M, dof = tangent.shape
    for i in range(1, M - 1):
        before, after = max_speed[i - 1] == 0.0, max_speed[i + 1] == 0.0
        if cap[i] == 0.0 or before == after:
            continue
        k = i - 1 if before else i
        worst = 0.0
        for j in range(dof):
            tangent[i, j] = unit[k, j]
            worst = max(worst, abs(unit[k, j] / vmax[j]))
        cap[i] = min(corner_cap[i] / worst, max_speed[i])


@numba.njit(cache=True, nogil=True)
def _largest_scale(speed_sum: float, speed_change: float, length: float, accel: float,
                   jerk: float) -> float:
    """The largest s >= 0 with :func:`_speed_change_distance` of a speed change scaled by s
    within ``length``: for boundary speeds s·v0, s·v1 the distance is ``0.5·s·S·T(s·dv)``,
    S = v0 + v1 and dv = |v1 - v0|, where T(x) = 2·sqrt(x/j) below x = a²/j and x/a + a/j
    above it. The first branch gives s = (L / (S·sqrt(dv/j)))^(2/3); where that lands above
    a²/j, the second gives the positive root of the quadratic (S·dv/2a)·s² + (S·a/2j)·s = L.
    Both are increasing in s and meet at a²/j, so this is the exact bound that bisection
    approaches from below; inf where there is no speed change."""
    S, dv, L, a, j = speed_sum, speed_change, length, accel, jerk
    if S <= 0.0 or dv <= 0.0:
        return math.inf
    s_triangular = (L / (S * math.sqrt(dv / j))) ** (2.0 / 3.0)
    if s_triangular * dv < a * a / j:
        return s_triangular
    qa, qb = S * dv / (2.0 * a), S * a / (2.0 * j)
    return 2.0 * L / (qb + math.sqrt(qb * qb + 4.0 * qa * L))


@numba.njit(cache=True, nogil=True)
def _feasible_scale(v0: np.ndarray, v1: np.ndarray, d: np.ndarray, accel: np.ndarray,
                    jerk: np.ndarray) -> float:
    """Largest s in [0, 1] such that with boundary velocities s·v0, s·v1 every joint can make
    its speed change within its travel ``d`` without reversing, and a joint whose boundary
    velocity points against its travel stops within ``OVERSHOOT_RAD``. In closed form
    (:func:`_largest_scale`), less a relative 1e-9 so that the bound holds after rounding;
    compiled, as it runs for every segment of every timing."""
    scale = 1.0
    for k in range(len(d)):
        u0, u1, dk, a, j = v0[k], v1[k], d[k], accel[k], jerk[k]
        # Each boundary speed either goes along the travel or against it (and must stop).
        if u0 * dk >= 0.0:
            along_start, against_start = abs(u0), 0.0
        else:
            along_start, against_start = 0.0, abs(u0)
        if u1 * dk >= 0.0:
            along_end, against_end = abs(u1), 0.0
        else:
            along_end, against_end = 0.0, abs(u1)
        scale = min(scale,
                    _largest_scale(along_start + along_end, abs(along_end - along_start),
                                   abs(dk) + 1e-12, a, j),
                    _largest_scale(against_start, against_start, OVERSHOOT_RAD, a, j),
                    _largest_scale(against_end, against_end, OVERSHOOT_RAD, a, j))
    return 1.0 if scale >= 1.0 else scale * (1.0 - 1e-9)


@numba.njit(cache=True, nogil=True)
def _plan_speeds(speed: np.ndarray, length: np.ndarray, moving: np.ndarray,
                 seg_accel: np.ndarray, seg_jerk: np.ndarray) -> None:
    """The forward and backward passes of :func:`pass_through_velocities` on the path speeds
    (M,) in place: each speed reachable from, and brakeable to, its neighbours'."""
    M = len(speed)
    for i in range(M - 1):
        if moving[i]:
            speed[i + 1] = _reachable_speed(speed[i], speed[i + 1], length[i], seg_accel[i],
                                            seg_jerk[i])
    for i in range(M - 2, -1, -1):
        if moving[i]:
            speed[i] = _reachable_speed(speed[i + 1], speed[i], length[i], seg_accel[i],
                                        seg_jerk[i])


@numba.njit(cache=True, nogil=True)
def _fit_joint_changes(V: np.ndarray, D: np.ndarray, accel: np.ndarray, jerk: np.ndarray,
                       rounds: int) -> None:
    """Scale the velocities V (M, 6) of each segment's two ends in place by
    :func:`_feasible_scale` of the segment's travel D (M-1, 6), for up to ``rounds`` passes
    (a scaled point changes its other segment too)."""
    for _ in range(rounds):
        changed = False
        for k in range(len(D)):
            scale = _feasible_scale(V[k], V[k + 1], D[k], accel, jerk)
            if scale < 1.0:
                V[k] *= scale
                V[k + 1] *= scale
                changed = True
        if not changed:
            break


class _SegmentPlanner:
    """Plans one ruckig state-to-state segment at a time, reusing one ruckig instance."""

    def __init__(self, limits: JointLimits) -> None:
        import ruckig

        self._ruckig = ruckig
        dof = limits.dof
        self._dof = dof
        self._otg = ruckig.Ruckig(dof)
        inp = ruckig.InputParameter(dof)
        inp.max_velocity = limits.velocity.tolist()
        inp.max_acceleration = limits.acceleration.tolist()
        inp.max_jerk = limits.jerk.tolist()
        # Phase synchronisation keeps a rest-to-rest segment on the straight joint-space line
        # (all joints' profiles are scaled copies); ruckig falls back to time synchronisation
        # where the boundary velocities do not allow it.
        inp.synchronization = ruckig.Synchronization.Phase
        inp.current_acceleration = [0.0] * dof
        inp.target_acceleration = [0.0] * dof
        self._inp = inp

    def __call__(self, p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray):
        inp = self._inp
        inp.current_position = p0.tolist()
        inp.current_velocity = v0.tolist()
        inp.target_position = p1.tolist()
        inp.target_velocity = v1.tolist()
        trajectory = self._ruckig.Trajectory(self._dof)
        result = self._otg.calculate(inp, trajectory)
        if result not in (self._ruckig.Result.Working, self._ruckig.Result.Finished):
            raise TimingError(f"ruckig failed on the segment from {p0.round(4).tolist()} to "
                              f"{p1.round(4).tolist()} rad: {result}")
        return trajectory


def _phases(trajectory, dof: int) -> np.ndarray | None:
    """A ruckig segment's per-joint jerk profiles as (dof, 10, 5) rows of (duration, jerk, and
    the acceleration, velocity and position at the phase's start): the two brake phases, the
    seven of the profile, and the state after its end (held at zero jerk, as ruckig does).
    None for a profile with a post-profile acceleration phase (``accel``, which these
    boundary states never need), which is then sampled by ruckig itself."""
    rows = np.zeros((dof, 10, 5))
    for d, profile in enumerate(trajectory.profiles[0]):
        if profile.accel.duration > 0.0:
            return None
        brake = profile.brake
        if brake.duration > 0.0:
            rows[d, :2] = np.array([brake.t, brake.j, brake.a, brake.v, brake.p]).T
        rows[d, 2:9, 0], rows[d, 2:9, 1] = profile.t, profile.j
        rows[d, 2:, 2], rows[d, 2:, 3], rows[d, 2:, 4] = profile.a, profile.v, profile.p
    rows[:, 9, 0] = np.inf
    return rows


@numba.njit(cache=True, nogil=True)
def _integrate_phases(phases: np.ndarray, seg_of: np.ndarray, local: np.ndarray,
                      P: np.ndarray, V: np.ndarray, A: np.ndarray) -> None:
    """States at the local times ``local`` (K,) of the segments ``seg_of`` (K,), from their
    :func:`_phases` rows (S, dof, 10, 5), into P, V, A (K, dof): ruckig's ``at_time`` (the
    phase by the cumulative durations, then the cubic from its start state)."""
    for k in range(len(seg_of)):
        s, t = seg_of[k], local[k]
        for d in range(phases.shape[1]):
            ph = phases[s, d]
            brake = ph[0, 0] + ph[1, 0]
            if t < brake:
                i = 0 if t < ph[0, 0] else 1
                dt = t if i == 0 else t - ph[0, 0]
            else:
                dt = t - brake if brake > 0.0 else t
                i, start = 2, 0.0
                while i < 9:
                    end = start + ph[i, 0]
                    if dt < end:
                        break
                    start = end
                    i += 1
                dt -= start
            j, a0, v0, p0 = ph[i, 1], ph[i, 2], ph[i, 3], ph[i, 4]
            P[k, d] = p0 + dt * (v0 + dt * (a0 / 2.0 + dt * j / 6.0))
            V[k, d] = v0 + dt * (a0 + dt * j / 2.0)
            A[k, d] = a0 + dt * j


def _states(segments: list, phases: list, seg_of: np.ndarray, local: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, V, A), each (K, dof), of the segments ``seg_of`` at their local times ``local``:
    from the extracted :func:`_phases` (compiled), or by ruckig where a segment has none."""
    dof = segments[0].degrees_of_freedom
    K = len(seg_of)
    P, V, A = np.empty((K, dof)), np.empty((K, dof)), np.empty((K, dof))
    missing = [k for k, rows in enumerate(phases) if rows is None]
    stacked = np.stack([np.zeros((dof, 10, 5)) if rows is None else rows for rows in phases])
    _integrate_phases(stacked, seg_of, local, P, V, A)
    if missing:
        for row in np.flatnonzero(np.isin(seg_of, missing)).tolist():
            p, v, a = segments[seg_of[row]].at_time(float(local[row]))
            P[row], V[row], A[row] = p, v, a
    return P, V, A


def _sample(segments: list, rate_hz: float, phases: list):
    durations = np.array([s.duration for s in segments])
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    total = float(durations.sum())
    count = math.floor(total * rate_hz + 1e-9) + 1
    if (count - 1) / rate_hz < total - 1e-12:
        count += 1
    times = np.arange(count) / rate_hz
    seg_of = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(segments) - 1)
    local = np.minimum(times - starts[seg_of], durations[seg_of])
    P, V, A = _states(segments, phases, seg_of, local)
    return times, P, V, A, starts, total, seg_of


#: Largest distance between a tool point's planned path and the polyline that stands for it
#: in the deviation check, metres.
REFERENCE_SAG_M = 5e-5


@dataclass(frozen=True, eq=False)
class _Reference:
    """The planned paths of the tool points as polylines, for :func:`_path_deviation`.

    ``coarse`` (N, P, 3): the tool points at the IK's dense path poses (``poses_base``, which
    lie on the planned path), ``coarse_label`` (N,) their planned segments, ``sag`` (N-1,) how
    far each coarse chord may lie from the planned path of any tool point; ``fine`` (M, P, 3)
    and ``fine_label`` (M,): the same with turning steps cut so that no chord lies farther
    than ``REFERENCE_SAG_M`` from it."""

    coarse: np.ndarray
    coarse_label: np.ndarray
    sag: np.ndarray
    fine: np.ndarray
    fine_label: np.ndarray


def _reference_paths(joint_path: JointPath) -> _Reference:
    """The planned paths of the tool points (``robot.tool_points_E``: E's origin and, with a
    hook, its finger tip and shaft top), see :class:`_Reference`. Between two dense poses the
    plan moves as it does between its waypoints (translation linear, rotation at a constant
    rate about one axis, which is slerp): a point at radius r from E's origin turning by θ
    leaves the chord by at most r·θ²/8, and the fine polyline cuts such a step into n pieces,
    at poses of the planned motion itself, so that this stays within ``REFERENCE_SAG_M``. For
    E's origin the chords are the waypoints' straight segments themselves."""
    poses = joint_path.poses_base
    labels = np.asarray(joint_path.segment)
    points = joint_path.robot.tool_points_E
    radius = float(np.linalg.norm(points, axis=1).max())
    v = np.einsum("nij,pj->npi", poses[:, :3, :3], points) + poses[:, None, :3, 3]  # (N, P, 3)
    if len(poses) == 1:
        return _Reference(v, labels, np.zeros(0), v, labels)
    R_a, t_a = poses[:-1, :3, :3], poses[:-1, :3, 3]
    R_rel = np.einsum("nji,njk->nik", R_a, poses[1:, :3, :3])              # (N-1, 3, 3)
    cos = np.clip((np.trace(R_rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    sag = radius * angle * angle / 8.0
    pieces = np.maximum(1, np.ceil(np.sqrt(sag / REFERENCE_SAG_M))).astype(np.int64)
    # Every fine vertex after the first: chord i's j-th of n_i pieces, j = 1..n_i.
    pair = np.repeat(np.arange(len(pieces)), pieces)
    j = np.arange(len(pair)) - np.repeat(np.cumsum(pieces) - pieces, pieces) + 1
    frac = j / pieces[pair]
    # Rodrigues about each chord's relative rotation axis (in E), angle frac·θ.
    skew = R_rel - R_rel.transpose(0, 2, 1)
    sin = np.sin(angle)
    axis = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1) / np.where(
        sin > 1e-12, 2.0 * sin, 1.0)[:, None]                              # (N-1, 3)
    u, turn = axis[pair][:, None, :], (frac * angle[pair])[:, None, None]  # (F, 1, 3), (F, 1, 1)
    c, sn = np.cos(turn), np.sin(turn)
    turned = (points[None] * c + np.cross(u, points[None]) * sn
              + (points[None] * u).sum(axis=2, keepdims=True) * u * (1.0 - c))  # (F, P, 3)
    t = t_a[pair] + frac[:, None] * (poses[1:, :3, 3] - t_a)[pair]
    fine = np.einsum("fij,fpj->fpi", R_a[pair], turned) + t[:, None, :]
    ends = j == pieces[pair]
    fine[ends] = v[1:]  # the dense poses themselves, exactly
    return _Reference(v, labels, sag, np.concatenate([v[:1], fine]),
                      np.concatenate([labels[:1], labels[1:][pair]]))


def _polyline_distances(p: np.ndarray, path_segment: np.ndarray, vertices: np.ndarray,
                        vertex_label: np.ndarray) -> np.ndarray:
    """(K,) the largest over tool points of the distance of each point p (K, P, 3) to the
    chords of its polyline (``vertices`` (M, P, 3)) near its row's planned segment (that one
    and its two neighbours; a chord belongs to its end vertex's segment)."""
    return chain_kernels.polyline_distances(
        np.ascontiguousarray(p, dtype=np.float64),
        np.ascontiguousarray(path_segment, dtype=np.int64),
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(vertex_label, dtype=np.int64))


def _path_deviation(joint_path: JointPath, positions: np.ndarray, path_segment: np.ndarray,
                    reference: _Reference | None = None, bound_m: float | None = None
                    ) -> np.ndarray:
    """(K,) largest distance of a tool point at joint rows (K, 6) from that point's planned
    path (:func:`_reference_paths`), near the planned segment each row is timed on (that
    segment and its two neighbours, so a corner rounded across a waypoint counts against the
    segment it cuts into, while a far-off part of the path that happens to pass close does
    not).

    Measured on the fine polyline (within ``REFERENCE_SAG_M`` of the plan) wherever it can
    matter: the coarse chords give each row's distance to within their sag, and a row whose
    upper bound (coarse distance plus sag) stays below both ``bound_m`` and the largest lower
    bound of any row can neither be the largest nor break the bound; it gets that upper
    bound. This keeps the figure exact at a fraction of the cost of the fine polyline for
    every row."""
    ref = _reference_paths(joint_path) if reference is None else reference
    p = joint_path.robot.fk_tool_points(positions)                         # (K, P, 3)
    path_segment = np.asarray(path_segment)
    coarse = _polyline_distances(p, path_segment, ref.coarse, ref.coarse_label)
    if len(ref.fine) == len(ref.coarse):
        return coarse
    sag_of_segment = {segment: float(ref.sag[np.abs(ref.coarse_label[1:] - segment) <= 1]
                                      .max(initial=0.0))
                      for segment in np.unique(path_segment).tolist()}
    sag = np.array([sag_of_segment[k] for k in path_segment.tolist()])
    floor = float((coarse - sag).max())
    if bound_m is not None:
        floor = min(floor, bound_m)
    out = coarse + sag
    rows = np.flatnonzero(out > floor)
    if len(rows):
        out[rows] = _polyline_distances(p[rows], path_segment[rows], ref.fine, ref.fine_label)
    return out


def time_joint_path(joint_path: JointPath, limits: JointLimits, control_rate_hz: float = 125.0,
                    *, from_q_start: bool = True) -> TimedTrajectory:
    """Time ``joint_path`` under ``limits`` with chained ruckig segments and sample it every
    1 / ``control_rate_hz`` seconds.

    :param from_q_start: begin with a rest-to-rest joint move from ``joint_path.q_start`` (the
        state the path was solved from) to the path's first point, when they differ; the hook
        path itself always starts and ends at rest.
    :returns: the setpoints, with ``max_deviation_m`` (FK of the path's setpoints against the
        planned Cartesian path) within ``joint_path.max_dev_m`` less ``REFERENCE_SAG_M``, so
        that the true deviation is within ``joint_path.max_dev_m``.
    :raises TimingError: on a bad rate or limits of the wrong size, a ruckig failure, setpoints
        outside the limits, or a deviation above the bound even rest-to-rest (the message gives
        the figure).
    """
    if (isinstance(control_rate_hz, bool) or not isinstance(control_rate_hz, (int, float))
            or not math.isfinite(control_rate_hz) or not 1.0 <= control_rate_hz <= 10000.0):
        raise TimingError(f"control_rate_hz must be a number in [1, 10000] Hz, got "
                          f"{control_rate_hz!r}")
    rate = float(control_rate_hz)
    path = np.asarray(joint_path.positions, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != limits.dof or len(path) < 1:
        raise TimingError(f"joint path positions must be (M, {limits.dof}) with M >= 1, got "
                          f"{path.shape}")
    slack = 1e-9 + LIMIT_TOLERANCE * (limits.upper - limits.lower)
    if (path < limits.lower - slack).any() or (path > limits.upper + slack).any():
        raise TimingError("joint path leaves the position limits "
                          f"[{limits.lower.tolist()}, {limits.upper.tolist()}]")
    # Drop repeated points: they carry no motion and make tangents undefined.
    keep = np.concatenate([[True], np.abs(np.diff(path, axis=0)).max(axis=1) > 1e-12])
    points, path_segment = path[keep], np.asarray(joint_path.segment)[keep]
    if len(points) == 1:
        points = np.vstack([points, points])
        path_segment = np.concatenate([path_segment, path_segment])
    q_start = np.asarray(joint_path.q_start, dtype=np.float64)
    transfer = from_q_start and np.abs(points[0] - q_start).max() > 1e-9
    tangent = pass_through_velocities(points, limits)

    all_points = np.vstack([q_start, points]) if transfer else points
    V = np.vstack([np.zeros_like(q_start), tangent]) if transfer else tangent
    first = 1 if transfer else 0
    # Planned segment of each timed segment: that of its end point (its start point is on the
    # same planned segment, or is the waypoint where it begins).
    timed_on = np.concatenate([[0] * first, path_segment[1:]])
    plan = _SegmentPlanner(limits)
    segments = [plan(all_points[k], V[k], all_points[k + 1], V[k + 1])
                for k in range(len(all_points) - 1)]
    phases = [_phases(segment, limits.dof) for segment in segments]
    halvings = np.zeros(len(all_points), dtype=np.int64)
    # Each segment's worst deviation when its ends were last slowed down (inf: never).
    slowed_from = np.full(len(all_points) - 1, np.inf)
    # Path-speed caps the repairs set on the points (inf: none).
    max_speed = np.full(len(points), np.inf)
    reference = _reference_paths(joint_path)
    # The figure is measured on polylines within REFERENCE_SAG_M of the plan, so it may fall
    # short of the true distance by that much: the setpoints are held that much inside the
    # bound, which the true deviation then keeps (the cell once measured 5.002 mm against a
    # 5 mm bound).
    bound = max(joint_path.max_dev_m - REFERENCE_SAG_M, 0.5 * joint_path.max_dev_m)

    def worst_of(P: np.ndarray, seg_of: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample deviations on the path and the worst of each timed segment (inf where a
        sample leaves the position limits); samples of the transfer move do not count."""
        on_path = seg_of >= first
        deviation = _path_deviation(joint_path, P[on_path], timed_on[seg_of[on_path]],
                                    reference, bound)
        outside = ((P[on_path] < limits.lower - slack) | (P[on_path] > limits.upper + slack)
                   ).any(axis=1)
        worst = np.zeros(len(segments))
        np.maximum.at(worst, seg_of[on_path], np.where(outside, np.inf, deviation))
        return deviation, worst

    times, P, Vs, As, starts, total, seg_of = _sample(segments, rate, phases)
    deviation, worst = worst_of(P, seg_of)
    for repair in range(MAX_REPAIR_ROUNDS + 1):
        bad = np.flatnonzero(worst > bound)
        if not len(bad):
            if repair:
                # The repairs were judged on each segment's own samples; judge the setpoints.
                times, P, Vs, As, starts, total, seg_of = _sample(segments, rate, phases)
                deviation, worst = worst_of(P, seg_of)
                bad = np.flatnonzero(worst > bound)
            if not len(bad):
                _check_limits(Vs, As, limits)
                for array in (times, P, Vs, As):
                    array.setflags(write=False)
                return TimedTrajectory(times, P, Vs, As, total, rate,
                                       float(starts[1]) if transfer else 0.0,
                                       float(deviation.max()), repair,
                                       tuple(joint_path.joint_names), starts, tuple(segments))
        if repair == MAX_REPAIR_ROUNDS:
            break
        # Slow down the pass-through points at both ends of every segment that strays: halve
        # their velocities a few times, then stop there. A rest-to-rest segment runs on the
        # straight joint-space line, which the IK kept within the bound.
        slowed = False
        for k in bad.tolist():
            # A segment that strays about as far after a slow-down as before does not stray
            # for its speed: it cannot phase-synchronise (ruckig times each joint apart), which
            # only the rest-to-rest segment fixes, so its ends stop at once.
            stalled = worst[k] > STALL_RATIO * slowed_from[k]
            for i in (k, k + 1):
                if i >= first and V[i].any():
                    halvings[i] += 1
                    speed = 0.0 if stalled or halvings[i] > MAX_HALVINGS else 0.5
                    max_speed[i - first] = speed * float(np.linalg.norm(V[i]))
                    slowed = True
            slowed_from[k] = worst[k]
        if not slowed:
            break
        # The neighbours' speeds are planned anew to match (a point slowed beside one at full
        # speed makes its other segment detour).
        V_new = pass_through_velocities(points, limits, max_speed=max_speed)
        if transfer:
            V_new = np.vstack([np.zeros_like(q_start), V_new])
        touched = set(np.flatnonzero((V_new != V).any(axis=1)).tolist())
        V = V_new
        # The loop's next round checks these repairs (the last round only checks), on each
        # replanned segment's own samples, all in one deviation check. Checked together, a
        # sample may get an upper bound of its deviation where alone it got the exact figure,
        # but only where that upper bound is within `bound`: which segments stray is the same.
        replanned = sorted({k for i in touched for k in (i - 1, i) if 0 <= k < len(segments)})
        owners, local_times = [], []
        for k in replanned:
            segments[k] = plan(all_points[k], V[k], all_points[k + 1], V[k + 1])
            phases[k] = _phases(segments[k], limits.dof)
            if k >= first:
                local = np.append(np.arange(0.0, segments[k].duration, 1.0 / rate),
                                  segments[k].duration)
                local_times.append(local)
                owners.append(np.full(len(local), k))
        if owners:
            seg_k = np.concatenate(owners)
            checked = worst_of(_states(segments, phases, seg_k, np.concatenate(local_times))[0],
                               seg_k)[1]
            for k in np.unique(seg_k).tolist():
                worst[k] = checked[k]
    at_rest = all(not V[i].any() for k in bad.tolist() for i in (k, k + 1))
    raise TimingError(f"the timed hook path leaves the planned Cartesian path by "
                      f"{float(worst[bad].max()) * 1000:.2f} mm (bound "
                      f"{joint_path.max_dev_m * 1000:.2f} mm, held to {bound * 1000:.2f} mm "
                      f"for the figure's error) on segment(s) "
                      f"{bad.tolist()} "
                      + ("even at rest there; densify the joint path" if at_rest else
                         f"after {MAX_REPAIR_ROUNDS} rounds of slowing down"))


def warm_up(robot) -> float:
    """Plan and time one short hook motion from ``robot.home`` (a
    :class:`ptpnet_core.kinematics.RobotModel`), so that numba compiles the IK and timing
    kernels, or loads them from its cache, now rather than on the first real trajectory (the
    first compilation takes seconds). Returns the seconds it took."""
    t0 = time.perf_counter()
    T = robot.fk(robot.home)
    W = np.stack([T, T, T])
    W[1, 2, 3] -= 0.02
    W[2, 0, 3] += 0.02
    time_joint_path(robot.solve_trajectory_ik(W, robot.home), robot.limits)
    # The repairs' speed caps take a path of their own.
    points = np.linspace(robot.home, robot.home + 0.05, 5)
    pass_through_velocities(points, robot.limits, max_speed=np.array([np.inf, 0.0, np.inf,
                                                                      np.inf, np.inf]))
    return time.perf_counter() - t0


def _check_limits(V: np.ndarray, A: np.ndarray, limits: JointLimits) -> None:
    for name, values, bound in (("velocity", V, limits.velocity),
                                ("acceleration", A, limits.acceleration)):
        excess = np.abs(values) - bound * (1 + LIMIT_TOLERANCE) - 1e-9
        if (excess > 0).any():
            k, j = np.unravel_index(int(excess.argmax()), excess.shape)
            raise TimingError(f"timed {name} of joint {j} at sample {k} is "
                              f"{values[k, j]:.4f}, beyond its limit {bound[j]:.4f}")


@dataclass(frozen=True, eq=False)
class StopMotion:
    """Setpoints that bring a moving arm to rest: :func:`stop_motion`.

    :param times: (K,) seconds from the state it starts from, ``k / control_rate_hz`` for
        k = 1…K: the first setpoint is one control period after that state, the last one at or
        just after ``duration_s``, at rest. K is 0 for an arm already at rest.
    :param positions: (K, dof) joint positions, radians.
    :param velocities: (K, dof) rad/s, zero in the last row.
    :param accelerations: (K, dof) rad/s², zero in the last row.
    :param duration_s: time to rest, seconds.
    :param travel_rad: (dof,) how far each joint moves on the way, radians.
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    duration_s: float
    travel_rad: np.ndarray


def stop_motion(position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                limits: JointLimits, control_rate_hz: float = 125.0) -> StopMotion:
    """The quickest stop from a moving state under ``limits``' acceleration and jerk (ruckig's
    velocity interface to zero velocity and acceleration, phase-synchronised so that the joints
    keep moving in the direction they had while they slow down), sampled every control period.
    What a JointTrajectoryController does when its goal is cancelled, within the jerk limit:
    holding the last position outright would ask an infinite deceleration of a moving arm.

    Position limits are not enforced: from the velocity limits the joints travel at most
    ``v² / 2a + v a / 2j`` (0.3 rad from 1.2 rad/s in the shipped limits), which
    ``travel_rad`` reports.

    :raises TimingError: on a state of the wrong shape or with NaN or inf, a bad rate, or a
        ruckig failure.
    """
    import ruckig

    if not (math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise TimingError(f"control rate must be positive and finite, got {control_rate_hz!r}")
    dof = limits.dof
    state = []
    for name, value in (("position", position), ("velocity", velocity),
                        ("acceleration", acceleration)):
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (dof,) or not np.isfinite(value).all():
            raise TimingError(f"stop state's {name} must be {dof} finite numbers, got "
                              f"{np.asarray(value).tolist()}")
        state.append(value)
    p0, v0, a0 = state
    if not v0.any() and not a0.any():
        empty = np.zeros((0, dof))
        return StopMotion(np.zeros(0), empty, empty.copy(), empty.copy(), 0.0, np.zeros(dof))
    inp = ruckig.InputParameter(dof)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.Phase
    inp.current_position = p0.tolist()
    inp.current_velocity = v0.tolist()
    # A state a hair beyond the acceleration limit (the timing meets limits to rounding) is
    # brought inside it; ruckig refuses a current acceleration beyond its maximum.
    inp.current_acceleration = np.clip(a0, -limits.acceleration, limits.acceleration).tolist()
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    inp.max_velocity = np.maximum(limits.velocity, np.abs(v0)).tolist()
    inp.max_acceleration = limits.acceleration.tolist()
    inp.max_jerk = limits.jerk.tolist()
    trajectory = ruckig.Trajectory(dof)
    result = ruckig.Ruckig(dof).calculate(inp, trajectory)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise TimingError(f"ruckig found no stop from velocity {v0.round(4).tolist()} rad/s: "
                          f"{result}")
    duration = float(trajectory.duration)
    count = max(1, math.ceil(duration * control_rate_hz - 1e-9))
    times = np.arange(1, count + 1) / control_rate_hz
    P, V, A = (np.empty((count, dof)) for _ in range(3))
    for k, t in enumerate(times.tolist()):
        p, v, a = trajectory.at_time(min(t, duration))
        P[k], V[k], A[k] = p, v, a
    # At and after the end ruckig holds the final state; make rest exact.
    V[-1], A[-1] = 0.0, 0.0
    return StopMotion(times, P, V, A, duration, np.abs(P[-1] - p0))
