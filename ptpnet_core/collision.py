"""Batched collision checking of the hook against a shoe's signed-distance grid and the table.

Everything is in the shoe frame S: the hook at pose ``T_S_E`` (E to S), the shoe's
:class:`~ptpnet_core.sdf.SignedDistanceGrid` in S and the table the plane z = ``table_z`` of S.
The clearance of a pose is the minimum over the hook's collision spheres (centre c, radius r)
of min(sdf(c) − r, c_z − table_z − r), in metres: positive is free space, negative the depth of
penetration. The hot loop (poses × spheres with trilinear look-ups) is one numba kernel, cached
on disk and spread over the CPU cores for large batches.
"""

from __future__ import annotations

import itertools
import math
import time

import numba
import numpy as np

from ptpnet_core import se3
from ptpnet_core.errors import GeometryError
from ptpnet_core.hook import BEND, FINGER, PARTS, SHAFT, Hook
from ptpnet_core.sdf import SignedDistanceGrid, sample_trilinear

#: Below this many poses the kernel runs on one thread (threads cost more than they save).
PARALLEL_MIN_POSES = 512
#: Spheres a group holds: each pose looks up one distance per group to decide whether to skip it.
GROUP_SIZE = 8
#: How far a rotation block may be from orthonormal (max |RᵀR − I|) and still count as rigid.
RIGID_TOLERANCE = 1e-6


@numba.njit(cache=True, inline="always")
def _pose_clearance(T, centres, parts, groups, group_centre, group_radius, lipschitz, radius,
                    table_z, values, origin, h, out_row, stop, prune_above):
    """Per-part minimum clearance of one pose into ``out_row`` (as many entries as parts).

    Spheres come in groups (``groups`` (G+1,) start indices, each group within one part,
    bounded by a ball ``group_centre``, ``group_radius`` in E). A group is skipped when a lower
    bound on its clearance (the distance at the ball's centre minus ``lipschitz`` × radius)
    shows that it cannot lower its part's minimum or reach ``prune_above``. Returns early, with
    a value <= ``stop`` in ``out_row``, once any sphere reaches ``stop``."""
    for p in range(out_row.shape[0]):
        out_row[p] = np.inf
    for g in range(groups.shape[0] - 1):
        part = parts[groups[g]]
        gx, gy, gz = group_centre[g, 0], group_centre[g, 1], group_centre[g, 2]
        x = T[0, 0] * gx + T[0, 1] * gy + T[0, 2] * gz + T[0, 3]
        y = T[1, 0] * gx + T[1, 1] * gy + T[1, 2] * gz + T[1, 3]
        z = T[2, 0] * gx + T[2, 1] * gy + T[2, 2] * gz + T[2, 3]
        rho = group_radius[g]
        bound = min(z - rho - table_z,
                    sample_trilinear(values, origin, h, x, y, z) - lipschitz * rho)
        # The small slack keeps the bound safe against rounding.
        bound -= radius + 1e-9
        if bound >= out_row[part] or bound > prune_above:
            continue
        for s in range(groups[g], groups[g + 1]):
            cx, cy, cz = centres[s, 0], centres[s, 1], centres[s, 2]
            x = T[0, 0] * cx + T[0, 1] * cy + T[0, 2] * cz + T[0, 3]
            y = T[1, 0] * cx + T[1, 1] * cy + T[1, 2] * cz + T[1, 3]
            z = T[2, 0] * cx + T[2, 1] * cy + T[2, 2] * cz + T[2, 3]
            c = z - table_z
            d = sample_trilinear(values, origin, h, x, y, z)
            if d < c:
                c = d
            c -= radius
            if c < out_row[part]:
                out_row[part] = c
                if c <= stop:
                    return


@numba.njit(cache=True)
def _clearance_serial(T, centres, parts, groups, group_centre, group_radius, lipschitz, radius,
                      table_z, values, origin, h, out, stop, prune_above):
    for m in range(T.shape[0]):
        _pose_clearance(T[m], centres, parts, groups, group_centre, group_radius, lipschitz,
                        radius, table_z, values, origin, h, out[m], stop, prune_above)


@numba.njit(cache=True, parallel=True)
def _clearance_parallel(T, centres, parts, groups, group_centre, group_radius, lipschitz,
                        radius, table_z, values, origin, h, out, stop, prune_above):
    for m in numba.prange(T.shape[0]):
        _pose_clearance(T[m], centres, parts, groups, group_centre, group_radius, lipschitz,
                        radius, table_z, values, origin, h, out[m], stop, prune_above)


@numba.njit(cache=True)
def _first_bad_pose(T, tol):
    """Index of the first (4, 4) matrix that is not finite, lacks the bottom row [0, 0, 0, 1] or
    has a rotation block off SO(3) by more than ``tol`` (max |RᵀR − I|, det > 0); -1 if none.
    Returns the code of the failure too: 1 non-finite, 2 bottom row, 3 rotation."""
    for m in range(T.shape[0]):
        for i in range(4):
            for j in range(4):
                if not math.isfinite(T[m, i, j]):
                    return m, 1
        if T[m, 3, 0] != 0.0 or T[m, 3, 1] != 0.0 or T[m, 3, 2] != 0.0 or T[m, 3, 3] != 1.0:
            return m, 2
        for i in range(3):
            for j in range(3):
                dot = T[m, 0, i] * T[m, 0, j] + T[m, 1, i] * T[m, 1, j] + T[m, 2, i] * T[m, 2, j]
                if abs(dot - (1.0 if i == j else 0.0)) > tol:
                    return m, 3
        det = (T[m, 0, 0] * (T[m, 1, 1] * T[m, 2, 2] - T[m, 1, 2] * T[m, 2, 1])
               - T[m, 0, 1] * (T[m, 1, 0] * T[m, 2, 2] - T[m, 1, 2] * T[m, 2, 0])
               + T[m, 0, 2] * (T[m, 1, 0] * T[m, 2, 1] - T[m, 1, 1] * T[m, 2, 0]))
        if det <= 0.0:
            return m, 3
    return -1, 0


def _as_poses(T: np.ndarray, what: str = "hook poses T_S_E") -> np.ndarray:
    """Validated (..., 4, 4) float64 rigid transforms, C-contiguous.

    :raises GeometryError: on a wrong shape, NaN/inf, a bottom row other than [0, 0, 0, 1] or a
        rotation block that is not a proper rotation.
    """
    T = np.ascontiguousarray(T, dtype=np.float64)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise GeometryError(f"{what} must have shape (..., 4, 4), got {T.shape}")
    flat = T.reshape(-1, 4, 4)
    bad, code = _first_bad_pose(flat, RIGID_TOLERANCE)
    if bad >= 0:
        where = f"pose {bad} of {len(flat)}"
        if code == 1:
            raise GeometryError(f"{what} contain NaN or inf ({where})")
        if code == 2:
            raise GeometryError(f"{what} must have the bottom row [0, 0, 0, 1], {where} has "
                                f"{flat[bad, 3].tolist()}")
        R = flat[bad, :3, :3]
        raise GeometryError(
            f"{what} must have proper rotation blocks (|RᵀR − I| <= {RIGID_TOLERANCE}, det +1); "
            f"{where} has |RᵀR − I| = {np.abs(R.T @ R - np.eye(3)).max():.2e}, det = "
            f"{np.linalg.det(R):.4f}")
    return T


class HookCollisionChecker:
    """Clearance of the hook at poses ``T_S_E`` against one shoe and the table, in S.

    :param hook: the hook (its collision spheres are used).
    :param sdf: the shoe's signed-distance grid in S.
    :param table_z: height of the table plane in S, metres (0 for a shoe standing on it).
    :raises GeometryError: if ``table_z`` is not finite.
    """

    def __init__(self, hook: Hook, sdf: SignedDistanceGrid, table_z: float = 0.0) -> None:
        if not math.isfinite(table_z):
            raise GeometryError(f"table_z must be a finite height in metres, got {table_z}")
        self.hook = hook
        self.sdf = sdf
        self.table_z = float(table_z)
        centres, radius = hook.collision_spheres()
        parts = np.asarray(hook.part_of_sphere, dtype=np.int64)
        # Finger first, then bend, then shaft (each from the tip end): the finger leads every
        # approach, so an early exit in is_free usually comes after a few spheres.
        order = np.concatenate([np.flatnonzero(parts == FINGER)[::-1],
                                np.flatnonzero(parts == BEND)[::-1],
                                np.flatnonzero(parts == SHAFT)[::-1]])
        self._centres = np.ascontiguousarray(centres[order], dtype=np.float64)
        self._parts = np.ascontiguousarray(parts[order])
        self._no_parts = np.zeros(len(order), dtype=np.int64)
        self.radius = float(radius)
        # Groups of up to GROUP_SIZE consecutive spheres of one part, each bounded by a ball.
        starts = [0]
        for i in range(1, len(order) + 1):
            if (i == len(order) or self._parts[i] != self._parts[starts[-1]]
                    or i - starts[-1] == GROUP_SIZE):
                starts.append(i)
        self._groups = np.array(starts, dtype=np.int64)
        chunks = [self._centres[a:b] for a, b in itertools.pairwise(starts)]
        self._group_centre = np.array([(c.min(axis=0) + c.max(axis=0)) / 2 for c in chunks])
        self._group_radius = np.array([np.linalg.norm(c - m, axis=1).max()
                                       for c, m in zip(chunks, self._group_centre, strict=True)])
        self._lipschitz = sdf.lipschitz()

    def _run(self, T: np.ndarray, parts: np.ndarray, n_parts: int, stop: float,
             prune_above: float) -> np.ndarray:
        T = _as_poses(T)
        batch = T.shape[:-2]
        flat = T.reshape(-1, 4, 4)
        out = np.empty((len(flat), n_parts))
        kernel = _clearance_parallel if len(flat) >= PARALLEL_MIN_POSES else _clearance_serial
        kernel(flat, self._centres, parts, self._groups, self._group_centre, self._group_radius,
               self._lipschitz, self.radius, self.table_z, self.sdf.values, self.sdf.origin,
               self.sdf.voxel_m, out, stop, prune_above)
        return out.reshape(*batch, n_parts)

    def clearance(self, T_S_E: np.ndarray) -> np.ndarray:
        """Clearance in metres of the hook at (..., 4, 4) poses, shape (...): the minimum over
        collision spheres of min(sdf(centre) − r, centre_z − table_z − r); negative values are
        penetration depths.

        :raises GeometryError: on a wrong shape, NaN/inf or a non-rigid transform.
        """
        return self._run(T_S_E, self._no_parts, 1, -np.inf, np.inf)[..., 0]

    def clearance_per_part(self, T_S_E: np.ndarray) -> dict[str, np.ndarray]:
        """Clearance of each part of the hook: ``{"shaft": (...), "bend": (...), "finger":
        (...)}`` in metres for (..., 4, 4) poses; their minimum is :meth:`clearance`.

        :raises GeometryError: on a wrong shape, NaN/inf or a non-rigid transform.
        """
        out = self._run(T_S_E, self._parts, len(PARTS), -np.inf, np.inf)
        return {name: out[..., i] for i, name in enumerate(PARTS)}

    def is_free(self, T_S_E: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """Boolean (...): clearance > ``margin_m`` at (..., 4, 4) poses, stopping at the first
        sphere of a pose that is closer than that.

        :raises GeometryError: on bad poses or a non-finite margin.
        """
        if not math.isfinite(margin_m):
            raise GeometryError(f"margin_m must be a finite number of metres, got {margin_m}")
        margin = float(margin_m)
        return self._run(T_S_E, self._no_parts, 1, margin, margin)[..., 0] > margin

    def path_poses(self, T_path: np.ndarray, step_m: float = 0.002) -> np.ndarray:
        """(P, 4, 4) poses along a path of (K, 4, 4) waypoints, each segment interpolated
        (``se3.interpolate_poses``: linear translation, slerp rotation) finely enough that no
        point of the hook moves more than ``step_m`` between consecutive poses; the waypoints
        themselves are included.

        :raises GeometryError: on bad waypoints, an empty path or a non-positive step.
        """
        T_path = _as_poses(T_path, "path waypoints T_S_E")
        if T_path.ndim != 3 or len(T_path) == 0:
            raise GeometryError(f"a path must have shape (K, 4, 4) with K >= 1, got "
                                f"{T_path.shape}")
        if not (math.isfinite(step_m) and step_m > 0):
            raise GeometryError(f"step_m must be a positive number of metres, got {step_m}")
        reach = self.hook.max_radius_m()
        poses = [T_path[:1]]
        for T_a, T_b in itertools.pairwise(T_path):
            moved = (np.linalg.norm(T_b[:3, 3] - T_a[:3, 3])
                     + reach * float(se3.rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])))
            # 1.001: slerp's linear fallback for tiny turns moves slightly unevenly.
            n = max(1, math.ceil(1.001 * moved / step_m))
            segment = se3.interpolate_poses(T_a, T_b, np.arange(1, n + 1) / n)
            segment[-1] = T_b  # the waypoint itself, not its round trip through a quaternion
            poses.append(segment)
        return np.concatenate(poses)

    def path_clearance(self, T_path: np.ndarray, step_m: float = 0.002) -> float:
        """Smallest clearance in metres over :meth:`path_poses`. Because no hook point moves
        more than ``step_m`` between samples, the clearance anywhere along the continuous path
        is at least this minus ``lipschitz·step_m/2`` (the grid's Lipschitz constant, about
        √3).

        :raises GeometryError: on bad waypoints, an empty path or a non-positive step.
        """
        return float(self.clearance(self.path_poses(T_path, step_m)).min())


def measure_checks_per_s(checker: HookCollisionChecker, n: int,
                         rng: np.random.Generator) -> float:
    """Hook-pose clearance checks per second on this machine: ``n`` poses with positions
    uniform over the checker's grid box and uniform rotations, checked in one batch, best of
    three runs after a warm-up (which also compiles the kernels if they are not cached).

    :raises GeometryError: if ``n`` < 1.
    """
    if n < 1:
        raise GeometryError(f"need at least one pose to time, got n = {n}")
    lo, hi = checker.sdf.bounds()
    poses = se3.sample_uniform_poses(rng, n, lo, hi)
    checker.clearance(poses[:PARALLEL_MIN_POSES])
    checker.clearance(poses[:1])
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        checker.clearance(poses)
        best = min(best, time.perf_counter() - start)
    return n / best
