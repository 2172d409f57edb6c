"""ROS messages ⇄ core types for everything that is not an image pixel buffer
(``image_conversion`` holds those): stamps ⇄ integer nanoseconds, ``geometry_msgs/Pose`` and
``PoseArray`` ⇄ (4, 4) and (N, 4, 4) transforms, ``sensor_msgs/CameraInfo`` ⇄
``PinholeCamera``, and the hook path as ``visualization_msgs/MarkerArray``.

Frames: a ``PoseArray`` in frame ``a`` holding poses of a tool frame E carries ``T_a_E`` per
pose; ``pose_array_to_matrices`` returns exactly those transforms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseArray
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import CameraError, PtpnetError
from ptpnet_core.se3 import is_rotation, make_transform, matrix_to_quaternion, quaternion_to_matrix

NS_PER_S = 1_000_000_000
# A quaternion read off the wire may be a float32 round trip away from unit length; more than
# this and it is not a rotation somebody meant.
QUATERNION_NORM_TOL = 1e-3
ROTATION_TOL = 1e-6


class ConversionError(PtpnetError, ValueError):
    """A message does not hold what its type promises (NaN pose, non-unit quaternion, camera
    info with a zero focal length) or an array cannot become a message."""


# -- stamps -----------------------------------------------------------------------------------

def stamp_to_ns(stamp: Time) -> int:
    """Integer nanoseconds since the epoch of a ``builtin_interfaces/Time`` (exact, no float)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds (>= 0).

    :raises ConversionError: for a negative or non-integer time.
    """
    if isinstance(ns, bool) or not isinstance(ns, (int, np.integer)) or ns < 0:
        raise ConversionError(f"a stamp needs integer nanoseconds >= 0, got {ns!r}")
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def copy_stamp(stamp: Time) -> Time:
    """A new ``Time`` equal to ``stamp`` (messages must not share a mutable header field)."""
    return Time(sec=stamp.sec, nanosec=stamp.nanosec)


# -- poses ------------------------------------------------------------------------------------

def pose_to_matrix(pose: Pose, what: str = "pose") -> np.ndarray:
    """(4, 4) transform of a ``geometry_msgs/Pose`` (metres; quaternion x, y, z, w).

    :raises ConversionError: on NaN/inf, or a quaternion whose norm is not 1 within 1e-3.
    """
    p, q = pose.position, pose.orientation
    t = np.array([p.x, p.y, p.z], dtype=np.float64)
    wxyz = np.array([q.w, q.x, q.y, q.z], dtype=np.float64)
    if not (np.isfinite(t).all() and np.isfinite(wxyz).all()):
        raise ConversionError(f"{what} holds NaN or inf: position {t.tolist()}, quaternion "
                              f"(x, y, z, w) {[q.x, q.y, q.z, q.w]}")
    norm = float(np.linalg.norm(wxyz))
    if abs(norm - 1.0) > QUATERNION_NORM_TOL:
        raise ConversionError(f"{what} has a quaternion of norm {norm:.6f}; expected a unit "
                              f"quaternion (norm 1 within {QUATERNION_NORM_TOL})")
    return make_transform(quaternion_to_matrix(wxyz), t)


def matrix_to_pose(T: np.ndarray, what: str = "transform") -> Pose:
    """``geometry_msgs/Pose`` of a rigid (4, 4) transform.

    :raises ConversionError: on a wrong shape, NaN/inf or a rotation that is not proper
        orthonormal within 1e-6.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ConversionError(f"{what} must be 4x4, got shape {T.shape}")
    _check_rigid(T[None], what)
    x, y, z = (float(v) for v in T[:3, 3])
    w, qx, qy, qz = (float(v) for v in matrix_to_quaternion(T[:3, :3]))
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = x, y, z
    pose.orientation.x, pose.orientation.y, pose.orientation.z = qx, qy, qz
    pose.orientation.w = w
    return pose


def _check_rigid(T: np.ndarray, what: str) -> None:
    bad = ~np.isfinite(T).all(axis=(-1, -2))
    if bad.any():
        raise ConversionError(f"{what} {int(np.argmax(bad))} holds NaN or inf")
    bad = ~is_rotation(T[:, :3, :3], ROTATION_TOL) | ~np.all(
        np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]) <= 1e-9, axis=-1)
    if bad.any():
        raise ConversionError(f"{what} {int(np.argmax(bad))} is not rigid (rotation not "
                              "orthonormal with det +1, or last row not [0, 0, 0, 1])")


def pose_array_to_matrices(msg: PoseArray) -> np.ndarray:
    """(N, 4, 4) transforms ``T_<frame>_E`` of the N poses in ``msg`` (frame ``header.frame_id``).

    :raises ConversionError: naming the first pose that holds NaN/inf or a non-unit quaternion.
    """
    if len(msg.poses) == 0:
        return np.zeros((0, 4, 4))
    return np.stack([pose_to_matrix(p, f"pose {i}") for i, p in enumerate(msg.poses)])


def matrices_to_pose_array(T: np.ndarray, frame_id: str, stamp: Time) -> PoseArray:
    """``geometry_msgs/PoseArray`` in ``frame_id`` of (N, 4, 4) rigid transforms.

    :param stamp: copied into the header (the stamp of the camera frame the poses come from).
    :raises ConversionError: on a wrong shape or naming the first non-rigid transform.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ConversionError(f"poses must be (N, 4, 4), got shape {T.shape}")
    if not isinstance(frame_id, str) or not frame_id:
        raise ConversionError(f"a PoseArray needs a non-empty frame_id, got {frame_id!r}")
    if len(T):
        _check_rigid(T, "transform")
    msg = PoseArray()
    msg.header.frame_id = frame_id
    msg.header.stamp = copy_stamp(stamp)
    if len(T) == 0:
        return msg
    q = matrix_to_quaternion(T[:, :3, :3])
    poses = []
    for t, (w, x, y, z) in zip(T[:, :3, 3].tolist(), q.tolist(), strict=True):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = t
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = \
            x, y, z, w
        poses.append(pose)
    msg.poses = poses
    return msg


# -- camera info ------------------------------------------------------------------------------

#: Fields of view (degrees, along each image axis) a camera_info's K may give: a D435's colour
#: camera has 69° x 42°; outside these the K belongs to another image size or is no camera's.
MIN_FOV_DEG = 1.0
MAX_FOV_DEG = 170.0


def camera_info_to_camera(msg: CameraInfo, image_shape: tuple[int, ...] | None = None
                          ) -> PinholeCamera:
    """``PinholeCamera`` of a ``sensor_msgs/CameraInfo``'s size and K.

    The core's model is undistorted: D is not applied (the D435 colour stream reports zero or
    near-zero coefficients); ``distortion_norm`` tells a caller how far that is from true.

    :param image_shape: the (rows, columns, …) of the images it comes with, if it must match.
    :raises ConversionError: on a zero size, a size other than ``image_shape``'s, a K that is
        not a pinhole matrix (zero or negative focal length, NaN, non-zero skew or a last row
        other than [0, 0, 1]), or one no camera has (a field of view outside
        [``MIN_FOV_DEG``, ``MAX_FOV_DEG``], the principal point far outside the image).
    """
    K = np.asarray(msg.k, dtype=np.float64)
    if K.shape != (9,):
        raise ConversionError(f"camera_info K must hold 9 numbers, got {K.shape}")
    K = K.reshape(3, 3)
    if not np.isfinite(K).all() or K[0, 1] != 0 or K[1, 0] != 0 \
            or not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        raise ConversionError(f"camera_info K is not a pinhole matrix [[fx 0 cx] [0 fy cy] "
                              f"[0 0 1]]: {K.tolist()}")
    try:
        camera = PinholeCamera.from_K(K, int(msg.width), int(msg.height))
    except CameraError as exc:
        raise ConversionError(f"camera_info does not describe a camera: {exc}") from None
    if image_shape is not None and (camera.height, camera.width) != tuple(image_shape[:2]):
        raise ConversionError(f"camera_info is {camera.height}x{camera.width} but the images "
                              f"are {image_shape[0]}x{image_shape[1]} (rows x columns)")
    fov = [math.degrees(2.0 * math.atan(n / (2.0 * f)))
           for n, f in ((camera.width, K[0, 0]), (camera.height, K[1, 1]))]
    if not all(MIN_FOV_DEG <= a <= MAX_FOV_DEG for a in fov):
        # A K from another resolution or in other units: the nodes would crop and
        # back-project with it (fx = 1e6 once made inference ask for 360 GB).
        raise ConversionError(f"camera_info K gives a field of view of {fov[0]:.3g}° x "
                              f"{fov[1]:.3g}° for {camera.width}x{camera.height} pixels (fx "
                              f"{K[0, 0]:.4g}, fy {K[1, 1]:.4g}); a camera's lies within "
                              f"[{MIN_FOV_DEG:g}, {MAX_FOV_DEG:g}]°")
    if not (-camera.width <= K[0, 2] <= 2 * camera.width
            and -camera.height <= K[1, 2] <= 2 * camera.height):
        raise ConversionError(f"camera_info K's principal point ({K[0, 2]:.4g}, {K[1, 2]:.4g}) "
                              f"lies far outside the {camera.width}x{camera.height} image")
    return camera


def distortion_norm(msg: CameraInfo) -> float:
    """Euclidean norm of the distortion coefficients D (0 for an ideal pinhole)."""
    d = np.asarray(msg.d, dtype=np.float64)
    return float(np.linalg.norm(d)) if d.size else 0.0


def restamp_camera_info(msg: CameraInfo, stamp: Time, frame_id: str) -> CameraInfo:
    """A copy of ``msg`` (every calibration field) with a new stamp and frame id; ``msg`` is
    left as it is."""
    out = CameraInfo()
    out.header.stamp = copy_stamp(stamp)
    out.header.frame_id = frame_id
    out.height, out.width = msg.height, msg.width
    out.distortion_model = msg.distortion_model
    out.d = list(msg.d)
    out.k, out.r, out.p = msg.k.copy(), msg.r.copy(), msg.p.copy()
    out.binning_x, out.binning_y = msg.binning_x, msg.binning_y
    out.roi.x_offset, out.roi.y_offset = msg.roi.x_offset, msg.roi.y_offset
    out.roi.height, out.roi.width = msg.roi.height, msg.roi.width
    out.roi.do_rectify = msg.roi.do_rectify
    return out


def camera_to_camera_info(camera: PinholeCamera, frame_id: str, stamp: Time) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` as realsense2_camera fills it for an undistorted stream:
    K, P = [K | 0], R = I, D = five zeros, ``plumb_bob``, no binning, no ROI."""
    msg = CameraInfo()
    msg.header.frame_id = frame_id
    msg.header.stamp = copy_stamp(stamp)
    msg.width, msg.height = camera.width, camera.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = camera.K.reshape(-1).tolist()
    msg.r = np.eye(3).reshape(-1).tolist()
    P = np.zeros((3, 4))
    P[:, :3] = camera.K
    msg.p = P.reshape(-1).tolist()
    return msg


# -- markers ----------------------------------------------------------------------------------

def trajectory_markers(T: np.ndarray, frame_id: str, stamp: Time, namespace: str = "ptpnet",
                       axis_length_m: float = 0.03,
                       colour: Sequence[float] = (1.0, 0.55, 0.0, 1.0)) -> MarkerArray:
    """The hook path for RViz: a LINE_STRIP through the N positions and, per waypoint, its
    x/y/z axes (red/green/blue LINE_LIST segments ``axis_length_m`` long).

    :param T: (N, 4, 4) ``T_<frame_id>_E``.
    :param colour: RGBA in [0, 1] of the path.
    :raises ConversionError: on a wrong shape or NaN/inf.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.isfinite(T).all():
        raise ConversionError(f"marker poses must be finite (N, 4, 4), got shape {T.shape}")
    path = Marker()
    path.header.frame_id = frame_id
    path.header.stamp = copy_stamp(stamp)
    path.ns, path.id = f"{namespace}/path", 0
    path.type, path.action = Marker.LINE_STRIP, Marker.ADD
    path.pose.orientation.w = 1.0
    path.scale.x = 0.004
    path.color = ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]),
                           a=float(colour[3]))
    path.points = [Point(x=x, y=y, z=z) for x, y, z in T[:, :3, 3].tolist()]
    # Lifetime zero = until replaced: the next trajectory overwrites these ids.
    path.lifetime = Duration()

    axes = Marker()
    axes.header.frame_id = frame_id
    axes.header.stamp = copy_stamp(stamp)
    axes.ns, axes.id = f"{namespace}/axes", 0
    axes.type, axes.action = Marker.LINE_LIST, Marker.ADD
    axes.pose.orientation.w = 1.0
    axes.scale.x = 0.002
    rgb = [ColorRGBA(r=1.0, a=1.0), ColorRGBA(g=1.0, a=1.0), ColorRGBA(b=1.0, a=1.0)]
    points, colours = [], []
    for pose in T:
        origin = pose[:3, 3]
        for k in range(3):
            tip = origin + axis_length_m * pose[:3, k]
            points += [Point(x=origin[0], y=origin[1], z=origin[2]),
                       Point(x=tip[0], y=tip[1], z=tip[2])]
            colours += [rgb[k], rgb[k]]
    axes.points, axes.colors = points, colours
    return MarkerArray(markers=[path, axes])
