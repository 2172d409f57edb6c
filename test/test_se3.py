"""SE(3)/SO(3) properties over many seeded random cases."""

import numpy as np
import pytest
from scipy import stats

from ptpnet_core import se3
from ptpnet_core.errors import GeometryError

SEEDS = range(20)


def random_rotation(rng):
    return se3.quaternion_to_matrix(rng.normal(size=4))


@pytest.mark.parametrize("seed", SEEDS)
def test_projection_is_the_nearest_rotation(seed):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(3, 3)) * rng.uniform(0.1, 3)
    R = se3.project_to_so3(M)
    assert se3.is_rotation(R, tol=1e-9)
    best = np.linalg.norm(M - R)
    # No other rotation, random or a small perturbation of the answer, is closer to M.
    candidates = np.concatenate([
        se3.quaternion_to_matrix(rng.normal(size=(500, 4))),
        np.stack([R @ se3.quaternion_to_matrix(np.r_[1.0, rng.normal(scale=0.05, size=3)])
                  for _ in range(200)]),
    ])
    assert (np.linalg.norm(M - candidates, axis=(1, 2)) >= best - 1e-12).all()


def test_projection_fixes_rotations_and_reflections():
    rng = np.random.default_rng(0)
    R = np.stack([random_rotation(rng) for _ in range(50)])
    np.testing.assert_allclose(se3.project_to_so3(R), R, atol=1e-12)
    reflected = R * np.array([1.0, 1.0, -1.0])  # det = -1: must still come out proper
    assert se3.is_rotation(se3.project_to_so3(reflected), tol=1e-9).all()


def test_projection_rejects_nan():
    with pytest.raises(GeometryError, match="NaN or inf"):
        se3.project_to_so3(np.full((3, 3), np.nan))


@pytest.mark.parametrize("seed", SEEDS)
def test_waypoint_round_trip(seed):
    rng = np.random.default_rng(seed)
    T = se3.make_transform(np.stack([random_rotation(rng) for _ in range(9)]),
                           rng.normal(size=(9, 3)))
    w = se3.matrices_to_waypoints(T)
    assert w.shape == (9, 12)
    np.testing.assert_allclose(w[:, 3:6], T[:, 0, :3])  # row-major: r11 r12 r13 first
    np.testing.assert_allclose(se3.waypoints_to_matrices(w), T, atol=1e-12)
    np.testing.assert_allclose(se3.waypoints_to_matrices(w.reshape(-1)), T, atol=1e-12)


def test_waypoint_errors_name_the_problem():
    with pytest.raises(GeometryError, match="12 numbers a waypoint, got 100"):
        se3.waypoints_to_matrices(np.zeros(100))
    with pytest.raises(GeometryError, match="NaN or inf"):
        se3.waypoints_to_matrices(np.full(108, np.inf))


@pytest.mark.parametrize("seed", SEEDS)
def test_inverse_and_quaternion_round_trip(seed):
    rng = np.random.default_rng(seed)
    R = np.stack([random_rotation(rng) for _ in range(30)])
    T = se3.make_transform(R, rng.normal(size=(30, 3)))
    np.testing.assert_allclose(se3.invert(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(se3.quaternion_to_matrix(se3.matrix_to_quaternion(R)), R,
                               atol=1e-12)


def test_kuffner_sampling_is_uniform_on_so3():
    rng = np.random.default_rng(7)
    n = 40_000
    R = se3.sample_uniform_rotations(rng, n)
    assert se3.is_rotation(R, tol=1e-9).all()
    # Each entry of a uniform rotation has mean 0 and variance 1/3.
    assert np.abs(R.mean(axis=0)).max() < 5 * np.sqrt(1 / 3 / n)
    # The rotation angle of a uniform rotation has density (1 - cos w) / pi on [0, pi].
    angles = se3.rotation_angle(R)
    cdf = lambda w: (w - np.sin(w)) / np.pi  # noqa: E731
    assert stats.kstest(angles, cdf).pvalue > 1e-3
    # The rotation axis is uniform on the sphere: its z component is uniform on [-1, 1].
    axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    assert stats.kstest(axis[:, 2], stats.uniform(-1, 2).cdf).pvalue > 1e-3


def test_kuffner_distance():
    rng = np.random.default_rng(3)
    A = se3.make_transform(np.stack([random_rotation(rng) for _ in range(100)]),
                           rng.normal(size=(100, 3)))
    B = se3.make_transform(np.stack([random_rotation(rng) for _ in range(100)]),
                           rng.normal(size=(100, 3)))
    d = se3.se3_distance(A, B, rotation_weight=0.5)
    np.testing.assert_allclose(d, se3.se3_distance(B, A, rotation_weight=0.5))
    np.testing.assert_allclose(se3.se3_distance(A, A, 0.5), 0, atol=1e-12)
    # Same rotation: pure translation distance. Same position: 0.5 * (1 - |cos(w/2)|).
    same_rot = A.copy()
    same_rot[:, :3, 3] = B[:, :3, 3]
    np.testing.assert_allclose(se3.se3_distance(A, same_rot, 0.5),
                               np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1), atol=1e-9)
    same_pos = B.copy()
    same_pos[:, :3, 3] = A[:, :3, 3]
    w = se3.rotation_angle(np.swapaxes(A[:, :3, :3], 1, 2) @ B[:, :3, :3])
    np.testing.assert_allclose(se3.se3_distance(A, same_pos, 0.5),
                               0.5 * (1 - np.abs(np.cos(w / 2))), atol=1e-9)


def test_interpolation_is_geodesic():
    rng = np.random.default_rng(5)
    for _ in range(20):
        Ta = se3.make_transform(random_rotation(rng), rng.normal(size=3))
        Tb = se3.make_transform(random_rotation(rng), rng.normal(size=3))
        s = np.linspace(0, 1, 11)
        path = se3.interpolate_poses(Ta, Tb, s)
        np.testing.assert_allclose(path[0], Ta, atol=1e-9)
        np.testing.assert_allclose(path[-1], Tb, atol=1e-9)
        steps = se3.rotation_angle(np.swapaxes(path[:-1, :3, :3], 1, 2) @ path[1:, :3, :3])
        np.testing.assert_allclose(steps, steps.mean(), atol=1e-7)  # constant angular speed


def test_axis_angle_rotations_broadcast_and_match_the_axis_rotations():
    angles = np.array([0.0, 0.3, -1.2, np.pi])
    for axis, rot in (([1.0, 0, 0], se3.rot_x), ([0, 1.0, 0], se3.rot_y),
                      ([0, 0, 1.0], se3.rot_z)):
        R = se3.axis_angle_to_matrix(np.array(axis), angles)
        assert R.shape == (4, 3, 3)
        for a, r in zip(angles, R, strict=True):
            np.testing.assert_allclose(r, rot(a), atol=1e-12)
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(2, 5, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    turns = rng.uniform(-3, 3, size=(2, 5))
    R = se3.axis_angle_to_matrix(axes, turns)
    assert R.shape == (2, 5, 3, 3) and se3.is_rotation(R).all()
    np.testing.assert_allclose(se3.rotation_angle(R), np.abs(turns), atol=1e-9)
    # The axis is what the rotation leaves where it is.
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", R, axes), axes, atol=1e-12)
