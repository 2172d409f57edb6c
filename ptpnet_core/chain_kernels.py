"""Compiled kernels for the arm's hot paths: forward kinematics of a chain of revolute joints,
its Levenberg–Marquardt IK, and the distance of points to polylines.

They serve :class:`ptpnet_core.kinematics.RobotModel` (the trajectory IK solves about twenty
poses a trajectory and checks each step of its joint path) and :mod:`ptpnet_core.timing` (the
deviation check of every sampled setpoint). In Python with pinocchio and numpy, each such call
cost its per-call overhead many times over: six joints and three tool points are too small for
vectorising to pay.

A chain is described by arrays: ``placements`` (J, 4, 4), each joint's fixed placement in its
parent joint at q = 0; ``axes`` (J,) 0, 1 or 2, the placement axis each joint turns about;
``q_index`` (J,) its entry in the joint vector; ``tail`` (4, 4), the frame in the last joint.
Poses are in the chain's root frame. Numba compiles each kernel on first use and caches it
beside this file (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _turn(R, axis, angle):
    """R ← R · rot(axis, angle) in place: right-multiplying by a rotation about one axis mixes
    the other two columns."""
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        i, j = 1, 2
    elif axis == 1:
        i, j = 2, 0
    else:
        i, j = 0, 1
    for r in range(3):
        ci, cj = R[r, i], R[r, j]
        R[r, i] = ci * c + cj * s
        R[r, j] = cj * c - ci * s


@numba.njit(cache=True, nogil=True)
def _advance(R, t, P):
    """(R, t) ← (R, t) · P in place for a rigid (4, 4) P."""
    for r in range(3):
        t[r] += R[r, 0] * P[0, 3] + R[r, 1] * P[1, 3] + R[r, 2] * P[2, 3]
    for r in range(3):
        a, b, c = R[r, 0], R[r, 1], R[r, 2]
        for k in range(3):
            R[r, k] = a * P[0, k] + b * P[1, k] + c * P[2, k]


@numba.njit(cache=True, nogil=True)
def chain_pose(placements, axes, q_index, tail, q, R, t, origins, joint_axes):
    """Root ← frame at joints ``q``: writes the rotation into R (3, 3) and the translation into
    t (3,); with ``origins`` and ``joint_axes`` (J, 3) of at least J rows, also each joint's
    origin and unit axis in the root frame (for the geometric Jacobian)."""
    for r in range(3):
        t[r] = 0.0
        for k in range(3):
            R[r, k] = 1.0 if r == k else 0.0
    keep = origins.shape[0] >= placements.shape[0]
    for j in range(placements.shape[0]):
        _advance(R, t, placements[j])
        a = axes[j]
        if keep:
            for r in range(3):
                origins[j, r] = t[r]
                joint_axes[j, r] = R[r, a]  # turning about the axis leaves this column
        _turn(R, a, q[q_index[j]])
    _advance(R, t, tail)


@numba.njit(cache=True, nogil=True)
def chain_points(placements, axes, q_index, tail, Q, R_out, t_out, points):
    """(K, P, 3) positions in the output frame of ``points`` (P, 3), given in the chain's last
    frame, for joint rows Q (K, nq); the output frame is root ← (R_out, t_out), applied after
    the chain (base ← root)."""
    K, P = Q.shape[0], points.shape[0]
    out = np.empty((K, P, 3))
    R = np.empty((3, 3))
    t = np.empty(3)
    none = np.empty((0, 3))
    for k in range(K):
        chain_pose(placements, axes, q_index, tail, Q[k], R, t, none, none)
        for p in range(P):
            x, y, z = points[p, 0], points[p, 1], points[p, 2]
            w0 = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
            w1 = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
            w2 = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
            for r in range(3):
                out[k, p, r] = R_out[r, 0] * w0 + R_out[r, 1] * w1 + R_out[r, 2] * w2 \
                    + t_out[r]
    return out


@numba.njit(cache=True, nogil=True)
def log3(M, out):
    """out (3,) ← log(M) for a rotation M (3, 3), stable at 0 and near π; returns the angle."""
    vx, vy, vz = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
    c = (M[0, 0] + M[1, 1] + M[2, 2] - 1.0) * 0.5
    s = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    theta = math.atan2(s, c)
    if theta < 1e-6:
        f = 0.5 * (1.0 + theta * theta / 6.0)
        out[0], out[1], out[2] = f * vx, f * vy, f * vz
    elif theta < math.pi - 1e-4:
        f = theta / (2.0 * s)
        out[0], out[1], out[2] = f * vx, f * vy, f * vz
    else:
        # Near π the skew part vanishes; the axis comes from the symmetric part (the largest
        # diagonal entry, for conditioning), its sign from what is left of the skew part.
        k = 0
        if M[1, 1] > M[k, k]:
            k = 1
        if M[2, 2] > M[k, k]:
            k = 2
        one_c = 1.0 - c
        a = np.empty(3)
        a[k] = math.sqrt(max((M[k, k] - c) / one_c, 0.0))
        for i in range(3):
            if i != k:
                a[i] = (M[k, i] + M[i, k]) / (2.0 * one_c * a[k])
        if a[0] * vx + a[1] * vy + a[2] * vz < 0.0:
            a = -a
        n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        for i in range(3):
            out[i] = theta * a[i] / n
    return theta


@numba.njit(cache=True, nogil=True)
def _pose_error(R, t, R_goal, t_goal, e, M):
    """e (6,) ← [t_goal − t (root frame); log(Rᵀ R_goal) (the frame's own axes)]; returns
    ‖e‖² and writes Rᵀ R_goal into M."""
    for r in range(3):
        e[r] = t_goal[r] - t[r]
        for k in range(3):
            M[r, k] = R[0, r] * R_goal[0, k] + R[1, r] * R_goal[1, k] + R[2, r] * R_goal[2, k]
    w = np.empty(3)
    log3(M, w)
    e[3], e[4], e[5] = w[0], w[1], w[2]
    cost = 0.0
    for i in range(6):
        cost += e[i] * e[i]
    return cost


@numba.njit(cache=True, nogil=True)
def _cholesky_solve(A, b, x):
    """x ← A⁻¹ b for a symmetric positive definite A (n, n), A overwritten by its factor."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= A[i, k] * A[j, k]
            A[i, j] = v / d
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= A[i, k] * x[k]
        x[i] = v / A[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= A[k, i] * x[k]
        x[i] = v / A[i, i]


@numba.njit(cache=True, nogil=True)
def solve_ik(placements, axes, q_index, tail, R_goal, t_goal, q_seed, lower, upper,
             iterations, stop_position, stop_rotation):
    """Levenberg–Marquardt IK of the chain's frame onto (R_goal, t_goal) from ``q_seed``
    (clipped into [lower, upper]), every iterate projected into the limits.

    The error is the position offset in the root frame and the rotation log in the frame's own
    axes; its Jacobian is exact: −J_v for the position, −J_l⁻¹(φ)·Rᵀ·J_ω for the rotation log φ
    (J_l the left Jacobian of SO(3), J_v and J_ω the geometric Jacobian in the root frame).
    Sugihara's damping λ = μ‖e‖² + 1e-8, μ halving after each accepted step down to 1e-3, λ
    growing tenfold on a rejected one (up to 1e6); a step's largest joint change is capped at
    0.5 rad. Stops once the position error is within ``stop_position`` (m) and the rotation
    within ``stop_rotation`` (rad), after ``iterations``, or when no step lowers the error.

    :returns: (q, iterations used, position error m, rotation error rad) at the returned q.
    """
    J = placements.shape[0]
    nq = q_seed.shape[0]
    q = np.empty(nq)
    for i in range(nq):
        q[i] = min(max(q_seed[i], lower[i]), upper[i])
    R, t, R_new, t_new = np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    origins, joint_axes = np.empty((J, 3)), np.empty((J, 3))
    origins_new, joint_axes_new = np.empty((J, 3)), np.empty((J, 3))
    e, e_new, M = np.empty(6), np.empty(6), np.empty((3, 3))
    chain_pose(placements, axes, q_index, tail, q, R, t, origins, joint_axes)
    cost = _pose_error(R, t, R_goal, t_goal, e, M)
    Jac = np.zeros((6, nq))
    JJt = np.empty((6, 6))
    A, x, step, q_new = np.empty((6, 6)), np.empty(6), np.empty(nq), np.empty(nq)
    Jl_inv = np.empty((3, 3))
    mu = 1.0
    it = 0
    while it < iterations:
        ep = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        er = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
        if ep <= stop_position and er <= stop_rotation:
            break
        it += 1
        # J_l⁻¹(φ) = I − ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ))[φ]×².
        th2 = er * er
        if er < 1e-4:
            g = 1.0 / 12.0 + th2 / 720.0
        else:
            g = 1.0 / th2 - (1.0 + math.cos(er)) / (2.0 * er * math.sin(er))
        px, py, pz = e[3], e[4], e[5]
        S = np.array([[0.0, -pz, py], [pz, 0.0, -px], [-py, px, 0.0]])
        for r in range(3):
            for k in range(3):
                S2 = S[r, 0] * S[0, k] + S[r, 1] * S[1, k] + S[r, 2] * S[2, k]
                Jl_inv[r, k] = (1.0 if r == k else 0.0) - 0.5 * S[r, k] + g * S2
        for j in range(J):
            c = q_index[j]
            zx, zy, zz = joint_axes[j, 0], joint_axes[j, 1], joint_axes[j, 2]
            dx, dy, dz = t[0] - origins[j, 0], t[1] - origins[j, 1], t[2] - origins[j, 2]
            Jac[0, c] = -(zy * dz - zz * dy)
            Jac[1, c] = -(zz * dx - zx * dz)
            Jac[2, c] = -(zx * dy - zy * dx)
            # The axis in the frame's own axes: Rᵀ z.
            lx = R[0, 0] * zx + R[1, 0] * zy + R[2, 0] * zz
            ly = R[0, 1] * zx + R[1, 1] * zy + R[2, 1] * zz
            lz = R[0, 2] * zx + R[1, 2] * zy + R[2, 2] * zz
            for r in range(3):
                Jac[3 + r, c] = -(Jl_inv[r, 0] * lx + Jl_inv[r, 1] * ly + Jl_inv[r, 2] * lz)
        for r in range(6):
            for k in range(r, 6):
                v = 0.0
                for i in range(nq):
                    v += Jac[r, i] * Jac[k, i]
                JJt[r, k] = v
                JJt[k, r] = v
        lam = mu * cost + 1e-8
        cost_new = cost
        while True:
            for r in range(6):
                for k in range(6):
                    A[r, k] = JJt[r, k] + (lam if r == k else 0.0)
            _cholesky_solve(A, e, x)
            biggest = 0.0
            for i in range(nq):
                v = 0.0
                for r in range(6):
                    v -= Jac[r, i] * x[r]
                step[i] = v
                biggest = max(biggest, abs(v))
            scale = 0.5 / biggest if biggest > 0.5 else 1.0
            for i in range(nq):
                q_new[i] = min(max(q[i] + step[i] * scale, lower[i]), upper[i])
            chain_pose(placements, axes, q_index, tail, q_new, R_new, t_new, origins_new,
                       joint_axes_new)
            cost_new = _pose_error(R_new, t_new, R_goal, t_goal, e_new, M)
            if cost_new < cost or lam > 1e6:
                break
            lam *= 10.0
        if cost_new >= cost:
            break
        # The trial's pose and joint frames become the current ones.
        q, q_new = q_new, q
        e, e_new = e_new, e
        R, R_new = R_new, R
        t, t_new = t_new, t
        origins, origins_new = origins_new, origins
        joint_axes, joint_axes_new = joint_axes_new, joint_axes
        cost = cost_new
        mu = max(mu * 0.5, 1e-3)
    # e is always the error at q.
    position_error = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    rotation_error = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
    return q, it, position_error, rotation_error


@numba.njit(cache=True, nogil=True)
def segment_distances(p, a, b):
    """(K, P) distances of points p (K, P, 3) to the segments [a, b] (P, 3): each point column
    to its own segment (a point where a = b)."""
    K, P = p.shape[0], p.shape[1]
    out = np.empty((K, P))
    for j in range(P):
        dx, dy, dz = b[j, 0] - a[j, 0], b[j, 1] - a[j, 1], b[j, 2] - a[j, 2]
        dd = dx * dx + dy * dy + dz * dz
        for k in range(K):
            rx, ry, rz = p[k, j, 0] - a[j, 0], p[k, j, 1] - a[j, 1], p[k, j, 2] - a[j, 2]
            s = (rx * dx + ry * dy + rz * dz) / dd if dd > 0.0 else 0.0
            s = min(max(s, 0.0), 1.0)
            ex, ey, ez = rx - s * dx, ry - s * dy, rz - s * dz
            out[k, j] = math.sqrt(ex * ex + ey * ey + ez * ez)
    return out


@numba.njit(cache=True, nogil=True)
def polyline_distances(p, row_segment, vertices, vertex_label):
    """(K,) for each row k the largest over points j of the distance of p[k, j] (K, P, 3) to
    polyline j (the chords between consecutive ``vertices`` (M, P, 3)), counting only chords
    whose end vertex's label is within 1 of ``row_segment[k]``; inf where no chord counts."""
    K, P, M = p.shape[0], p.shape[1], vertices.shape[0]
    out = np.empty(K)
    if M == 1:
        for k in range(K):
            worst = 0.0
            for j in range(P):
                dx = p[k, j, 0] - vertices[0, j, 0]
                dy = p[k, j, 1] - vertices[0, j, 1]
                dz = p[k, j, 2] - vertices[0, j, 2]
                worst = max(worst, dx * dx + dy * dy + dz * dz)
            out[k] = math.sqrt(worst)
        return out
    C = M - 1
    inv_dd = np.empty((C, P))
    for c in range(C):
        for j in range(P):
            dx = vertices[c + 1, j, 0] - vertices[c, j, 0]
            dy = vertices[c + 1, j, 1] - vertices[c, j, 1]
            dz = vertices[c + 1, j, 2] - vertices[c, j, 2]
            dd = dx * dx + dy * dy + dz * dz
            inv_dd[c, j] = 1.0 / dd if dd > 0.0 else 0.0
    best = np.empty(P)
    for k in range(K):
        seg = row_segment[k]
        for j in range(P):
            best[j] = np.inf
        for c in range(C):
            if abs(vertex_label[c + 1] - seg) > 1:
                continue
            for j in range(P):
                ax, ay, az = vertices[c, j, 0], vertices[c, j, 1], vertices[c, j, 2]
                dx = vertices[c + 1, j, 0] - ax
                dy = vertices[c + 1, j, 1] - ay
                dz = vertices[c + 1, j, 2] - az
                rx, ry, rz = p[k, j, 0] - ax, p[k, j, 1] - ay, p[k, j, 2] - az
                s = (rx * dx + ry * dy + rz * dz) * inv_dd[c, j]
                s = min(max(s, 0.0), 1.0)
                ex, ey, ez = rx - s * dx, ry - s * dy, rz - s * dz
                d2 = ex * ex + ey * ey + ez * ez
                if d2 < best[j]:
                    best[j] = d2
        worst = 0.0
        for j in range(P):
            worst = max(worst, best[j])
        out[k] = math.sqrt(worst)
    return out


@numba.njit(cache=True, nogil=True)
def line_deviation(placements, axes, q_index, tail, R_out, t_out, points, q_a, q_b, fractions,
                   T_a, T_b):
    """Largest distance of ``points`` (P, 3) of the chain's frame, at the joint rows
    q_a + f·(q_b − q_a) for f in ``fractions``, from the straight segments each point makes
    between the poses T_a and T_b (4, 4) of the frame (in the output frame, see
    :func:`chain_points`)."""
    K, P = fractions.shape[0], points.shape[0]
    Q = np.empty((K, q_a.shape[0]))
    for k in range(K):
        for i in range(q_a.shape[0]):
            Q[k, i] = q_a[i] + fractions[k] * (q_b[i] - q_a[i])
    p = chain_points(placements, axes, q_index, tail, Q, R_out, t_out, points)
    a, b = np.empty((P, 3)), np.empty((P, 3))
    for j in range(P):
        for r in range(3):
            a[j, r] = T_a[r, 0] * points[j, 0] + T_a[r, 1] * points[j, 1] \
                + T_a[r, 2] * points[j, 2] + T_a[r, 3]
            b[j, r] = T_b[r, 0] * points[j, 0] + T_b[r, 1] * points[j, 1] \
                + T_b[r, 2] * points[j, 2] + T_b[r, 3]
    return segment_distances(p, a, b).max()
