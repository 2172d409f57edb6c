"""SE(3) and SO(3): homogeneous transforms, the 12-number waypoint, projection onto SO(3),
Kuffner's uniform sampling and distance metric, and geodesic interpolation.

Conventions: a transform ``T_a_b`` (4×4) maps points in frame b to frame a. A waypoint is
``[x, y, z, r11, r12, r13, r21, r22, r23, r31, r32, r33]`` (rotation row-major, metres).
Every function accepts a single item or a batch along the leading axes.
"""

from __future__ import annotations

import numpy as np

from ptpnet_core.errors import GeometryError

WAYPOINT_SIZE = 12


def _finite(a: np.ndarray, what: str) -> np.ndarray:
    if not np.isfinite(a).all():
        raise GeometryError(f"{what} contains NaN or inf")
    return a


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(…, 4, 4) transforms from (…, 3, 3) rotations and (…, 3) translations."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape[-2:] != (3, 3) or t.shape[-1] != 3:
        raise GeometryError(f"expected rotations (…,3,3) and translations (…,3), got {R.shape}, "
                            f"{t.shape}")
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (…, 4, 4), using Rᵀ rather than a general inverse."""
    T = np.asarray(T, dtype=np.float64)
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(R, -np.einsum("...ij,...j->...i", R, T[..., :3, 3]))


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4×4 transform to (N, 3) points."""
    T = np.asarray(T, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def euler_zyx_to_matrix(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotations R = Rz(yaw)·Ry(pitch)·Rx(roll) for arrays of angles in radians."""
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                             for a in (yaw, pitch, roll)))
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cx, sx = np.cos(roll), np.sin(roll)
    R = np.empty((*yaw.shape, 3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to each (…, 3, 3) matrix, by SVD with the determinant
    corrected so the result is proper (det = +1).

    :raises GeometryError: on NaN/inf input.
    """
    M = _finite(np.asarray(M, dtype=np.float64), "matrix to project onto SO(3)")
    if M.shape[-2:] != (3, 3):
        raise GeometryError(f"expected (…, 3, 3) matrices, got {M.shape}")
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def is_rotation(R: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Boolean (…) array: orthonormal with determinant +1 within ``tol``."""
    R = np.asarray(R, dtype=np.float64)
    eye = np.eye(3)
    ortho = np.abs(np.swapaxes(R, -1, -2) @ R - eye).max(axis=(-1, -2)) <= tol
    return ortho & (np.abs(np.linalg.det(R) - 1.0) <= tol)


def waypoints_to_matrices(waypoints: np.ndarray, project: bool = True) -> np.ndarray:
    """(…, 4, 4) transforms from waypoints (…, 12) or a flat trajectory vector (12·N,).

    :param project: project each rotation onto SO(3) (needed for network outputs).
    :raises GeometryError: on a size that is not a multiple of 12 or non-finite values.
    """
    w = _finite(np.asarray(waypoints, dtype=np.float64), "waypoints")
    if w.ndim == 1:
        if w.size % WAYPOINT_SIZE:
            raise GeometryError(f"a trajectory vector needs 12 numbers a waypoint, got {w.size}")
        w = w.reshape(-1, WAYPOINT_SIZE)
    if w.shape[-1] != WAYPOINT_SIZE:
        raise GeometryError(f"a waypoint has 12 numbers, got last axis {w.shape[-1]}")
    R = w[..., 3:].reshape(*w.shape[:-1], 3, 3)
    if project:
        R = project_to_so3(R)
    return make_transform(R, w[..., :3])


def matrices_to_waypoints(T: np.ndarray) -> np.ndarray:
    """(…, 12) waypoints from (…, 4, 4) transforms."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise GeometryError(f"expected (…, 4, 4) transforms, got {T.shape}")
    return np.concatenate([T[..., :3, 3], T[..., :3, :3].reshape(*T.shape[:-2], 9)], axis=-1)


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(…, 4) unit quaternions [w, x, y, z] with w >= 0 from (…, 3, 3) rotations."""
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    # Four candidate forms; use the numerically best (largest diagonal term) for each matrix.
    cand = np.stack([
        1 + tr,
        1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
        1 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
        1 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
    ], axis=1)
    k = cand.argmax(axis=1)
    s = np.sqrt(np.maximum(cand[np.arange(len(m)), k], 1e-300)) * 2
    q = np.empty((len(m), 4))
    a = k == 0
    q[a] = np.stack([s[a] / 4, (m[a, 2, 1] - m[a, 1, 2]) / s[a], (m[a, 0, 2] - m[a, 2, 0]) / s[a],
                     (m[a, 1, 0] - m[a, 0, 1]) / s[a]], axis=1)
    a = k == 1
    q[a] = np.stack([(m[a, 2, 1] - m[a, 1, 2]) / s[a], s[a] / 4, (m[a, 0, 1] + m[a, 1, 0]) / s[a],
                     (m[a, 0, 2] + m[a, 2, 0]) / s[a]], axis=1)
    a = k == 2
    q[a] = np.stack([(m[a, 0, 2] - m[a, 2, 0]) / s[a], (m[a, 0, 1] + m[a, 1, 0]) / s[a], s[a] / 4,
                     (m[a, 1, 2] + m[a, 2, 1]) / s[a]], axis=1)
    a = k == 3
    q[a] = np.stack([(m[a, 1, 0] - m[a, 0, 1]) / s[a], (m[a, 0, 2] + m[a, 2, 0]) / s[a],
                     (m[a, 1, 2] + m[a, 2, 1]) / s[a], s[a] / 4], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q.reshape(*R.shape[:-2], 4)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotations from (…, 4) quaternions [w, x, y, z] (normalised here)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def axis_angle_to_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotations by ``angle`` (…) radians about the unit ``axis`` (…, 3) (Rodrigues;
    the two broadcast)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)[..., None, None]
    K = np.zeros((*axis.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """(…) geodesic angle in radians of (…, 3, 3) rotations."""
    c = (np.trace(np.asarray(R, dtype=np.float64), axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1.0, 1.0))


def sample_uniform_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) rotations uniform over SO(3) by Kuffner's Euler-angle method (Kuffner 2004,
    "Effective sampling and distance metrics for 3D rigid body path planning", §3)."""
    yaw = -np.pi + 2 * np.pi * rng.random(n)
    pitch = np.arccos(1 - 2 * rng.random(n)) + np.pi / 2
    flip = rng.random(n) < 0.5
    pitch = np.where(flip, np.where(pitch < np.pi, pitch + np.pi, pitch - np.pi), pitch)
    roll = -np.pi + 2 * np.pi * rng.random(n)
    return euler_zyx_to_matrix(yaw, pitch, roll)


def sample_uniform_poses(
    rng: np.random.Generator, n: int, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """(n, 4, 4) poses: translation uniform in the box [low, high], rotation uniform (Kuffner)."""
    low = np.asarray(low, dtype=np.float64)
    high = np.asarray(high, dtype=np.float64)
    if low.shape != (3,) or high.shape != (3,) or (high < low).any():
        raise GeometryError(f"sampling box needs low <= high, each (3,), got {low} and {high}")
    t = low + (high - low) * rng.random((n, 3))
    return make_transform(sample_uniform_rotations(rng, n), t)


def se3_distance(T_a: np.ndarray, T_b: np.ndarray, rotation_weight: float) -> np.ndarray:
    """Kuffner's weighted metric: ‖t_a − t_b‖ + w·(1 − |q_a·q_b|), broadcast over batches.

    :param rotation_weight: metres that one unit of ``1 − |q_a·q_b|`` counts for.
    """
    T_a = np.asarray(T_a, dtype=np.float64)
    T_b = np.asarray(T_b, dtype=np.float64)
    dt = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    qa = matrix_to_quaternion(T_a[..., :3, :3])
    qb = matrix_to_quaternion(T_b[..., :3, :3])
    dot = np.abs(np.sum(qa * qb, axis=-1))
    return dt + rotation_weight * (1 - np.clip(dot, 0.0, 1.0))


def slerp(q_a: np.ndarray, q_b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(K, 4) quaternions along the shortest arc from ``q_a`` to ``q_b`` at fractions ``s``."""
    q_a = np.asarray(q_a, dtype=np.float64)
    q_b = np.asarray(q_b, dtype=np.float64)
    s = np.atleast_1d(np.asarray(s, dtype=np.float64))[:, None]
    dot = float(np.dot(q_a, q_b))
    if dot < 0:
        q_b, dot = -q_b, -dot
    if dot > 0.9995:
        q = q_a + s * (q_b - q_a)
        return q / np.linalg.norm(q, axis=1, keepdims=True)
    theta = np.arccos(dot)
    return (np.sin((1 - s) * theta) * q_a + np.sin(s * theta) * q_b) / np.sin(theta)


def interpolate_poses(T_a: np.ndarray, T_b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(K, 4, 4) poses between two poses: translation linear, rotation by slerp, at ``s``∈[0,1]."""
    s = np.atleast_1d(np.asarray(s, dtype=np.float64))
    q = slerp(matrix_to_quaternion(T_a[:3, :3]), matrix_to_quaternion(T_b[:3, :3]), s)
    t = T_a[:3, 3] + s[:, None] * (T_b[:3, 3] - T_a[:3, 3])
    return make_transform(quaternion_to_matrix(q), t)
