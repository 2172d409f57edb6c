"""Message conversions (stamps, poses, pose arrays, camera info, markers) as round trips and
against slow references, with every rejection's message; and the parameter layer: declared
from a config dataclass with descriptions and ranges, read back, refused with a clear message,
and the shipped config/*.yaml files equal to the dataclass defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray
from sensor_msgs.msg import CameraInfo
from visualization_msgs.msg import Marker

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.paths import config_dir
from ptpnet_core.se3 import is_rotation, make_transform, sample_uniform_poses
from ptpnet_ros.conversions import (
    ConversionError,
    camera_info_to_camera,
    camera_to_camera_info,
    distortion_norm,
    matrices_to_pose_array,
    matrix_to_pose,
    ns_to_stamp,
    pose_array_to_matrices,
    pose_to_matrix,
    restamp_camera_info,
    stamp_to_ns,
    trajectory_markers,
)

N_CASES = 50


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    return sample_uniform_poses(rng, n, [-2.0, -2.0, -2.0], [2.0, 2.0, 2.0])


def test_stamp_round_trip_is_exact():
    rng = np.random.default_rng(0)
    for ns in [0, 1, 999_999_999, 1_000_000_000, *rng.integers(0, 2**62, N_CASES).tolist()]:
        stamp = ns_to_stamp(ns)
        assert 0 <= stamp.nanosec < 10**9
        assert stamp_to_ns(stamp) == ns
    assert stamp_to_ns(Time(sec=1_700_000_000, nanosec=5)) == 1_700_000_000_000_000_005
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ConversionError, match=r"a stamp needs integer nanoseconds >= 0"):
            ns_to_stamp(bad)


def slow_quaternion_rotation(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation of a unit quaternion by rotating the three basis vectors with q v q*."""
    def mul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
    q, qc = (w, x, y, z), (w, -x, -y, -z)
    cols = [mul(mul(q, (0.0, *e)), qc)[1:] for e in np.eye(3)]
    return np.array(cols).T


def test_pose_round_trip_and_reference():
    rng = np.random.default_rng(1)
    for T in random_poses(rng, N_CASES):
        pose = matrix_to_pose(T)
        q = pose.orientation
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-12)
        np.testing.assert_allclose(slow_quaternion_rotation(q.x, q.y, q.z, q.w), T[:3, :3],
                                   atol=1e-12)
        assert (pose.position.x, pose.position.y, pose.position.z) == tuple(T[:3, 3])
        np.testing.assert_allclose(pose_to_matrix(pose), T, atol=1e-12)


def test_pose_array_round_trip_keeps_stamp_and_frame():
    rng = np.random.default_rng(2)
    for case in range(N_CASES):
        n = int(rng.integers(1, 12))
        T = random_poses(rng, n)
        stamp = Time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9)))
        msg = matrices_to_pose_array(T, f"frame_{case}", stamp)
        assert isinstance(msg, PoseArray) and len(msg.poses) == n
        assert msg.header.frame_id == f"frame_{case}"
        assert stamp_to_ns(msg.header.stamp) == stamp_to_ns(stamp)
        assert msg.header.stamp is not stamp
        back = pose_array_to_matrices(msg)
        np.testing.assert_allclose(back, T, atol=1e-12)
        assert is_rotation(back[:, :3, :3]).all()
    assert pose_array_to_matrices(PoseArray()).shape == (0, 4, 4)


def test_slightly_unnormalised_quaternion_is_accepted_and_normalised():
    pose = Pose()
    pose.orientation.w = 1.0 + 5e-4
    T = pose_to_matrix(pose)
    np.testing.assert_allclose(T, np.eye(4), atol=1e-12)


def _pose(x=0.0, y=0.0, z=0.0, qx=0.0, qy=0.0, qz=0.0, qw=1.0) -> Pose:
    p = Pose()
    p.position.x, p.position.y, p.position.z = x, y, z
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = qx, qy, qz, qw
    return p


@pytest.mark.parametrize(("poses", "pattern"), [
    ([_pose(), _pose(x=float("nan"))], r"pose 1 holds NaN or inf: position \[nan, 0.0, 0.0\]"),
    ([_pose(qw=float("inf"))], r"pose 0 holds NaN or inf"),
    ([_pose(qw=0.0)], r"pose 0 has a quaternion of norm 0.000000; expected a unit quaternion"),
    ([_pose(), _pose(), _pose(qw=1.1)], r"pose 2 has a quaternion of norm 1.100000"),
])
def test_bad_pose_arrays_are_rejected_naming_the_pose(poses, pattern):
    msg = PoseArray()
    msg.poses = poses
    with pytest.raises(ConversionError, match=pattern):
        pose_array_to_matrices(msg)


@pytest.mark.parametrize(("T", "frame", "pattern"), [
    (np.eye(4), "f", r"poses must be \(N, 4, 4\), got shape \(4, 4\)"),
    (np.stack([np.eye(4), np.full((4, 4), np.nan)]), "f", r"transform 1 holds NaN or inf"),
    (np.stack([np.eye(4), make_transform(2 * np.eye(3), [0, 0, 0])]), "f",
     r"transform 1 is not rigid"),
    (make_transform(np.diag([1.0, 1.0, -1.0]), [0, 0, 0])[None], "f",
     r"transform 0 is not rigid"),
    (np.eye(4)[None], "", r"a PoseArray needs a non-empty frame_id, got ''"),
])
def test_bad_matrices_are_rejected(T, frame, pattern):
    with pytest.raises(ConversionError, match=pattern):
        matrices_to_pose_array(T, frame, Time())


def test_camera_info_round_trip_as_realsense_fills_it():
    rng = np.random.default_rng(4)
    for _ in range(N_CASES):
        w, h = int(rng.integers(16, 1280)), int(rng.integers(16, 960))
        cam = PinholeCamera(w, h, *rng.uniform(100, 1000, 2), *rng.uniform(0, 1, 2) * (w, h))
        stamp = Time(sec=12, nanosec=34)
        msg = camera_to_camera_info(cam, "camera_color_optical_frame", stamp)
        assert msg.distortion_model == "plumb_bob" and list(msg.d) == [0.0] * 5
        np.testing.assert_array_equal(np.reshape(msg.r, (3, 3)), np.eye(3))
        P = np.reshape(msg.p, (3, 4))
        np.testing.assert_array_equal(P[:, :3], cam.K)
        np.testing.assert_array_equal(P[:, 3], 0)
        assert camera_info_to_camera(msg) == cam
        assert distortion_norm(msg) == 0.0
        assert msg.header.frame_id == "camera_color_optical_frame"
        assert stamp_to_ns(msg.header.stamp) == 12 * 10**9 + 34


def test_restamp_camera_info_copies_everything_and_leaves_the_input_alone():
    cam = PinholeCamera(640, 480, 615.9, 616.1, 321.5, 240.1)
    msg = camera_to_camera_info(cam, "a", Time(sec=1))
    msg.d = [0.1, -0.2, 0.001, 0.002, 0.03]
    msg.binning_x, msg.roi.width, msg.roi.do_rectify = 2, 100, True
    out = restamp_camera_info(msg, Time(sec=9, nanosec=8), "b")
    assert (out.header.frame_id, out.header.stamp.sec, out.header.stamp.nanosec) == ("b", 9, 8)
    assert (msg.header.frame_id, msg.header.stamp.sec) == ("a", 1)
    for name in ("height", "width", "distortion_model", "binning_x", "binning_y"):
        assert getattr(out, name) == getattr(msg, name)
    for name in ("d", "k", "r", "p"):
        np.testing.assert_array_equal(getattr(out, name), getattr(msg, name))
    assert (out.roi.width, out.roi.do_rectify) == (100, True)
    out.k[0] = 1.0
    assert msg.k[0] == pytest.approx(615.9)
    assert distortion_norm(msg) == pytest.approx(np.linalg.norm(msg.d))


@pytest.mark.parametrize(("edit", "pattern"), [
    (lambda m: setattr(m, "width", 0), r"camera_info does not describe a camera: camera width "
                                       r"must be a positive integer, got 0"),
    (lambda m: m.k.__setitem__(0, 0.0), r"focal lengths must be > 0, got fx=0.0"),
    (lambda m: m.k.__setitem__(1, 0.5), r"camera_info K is not a pinhole matrix"),
    (lambda m: m.k.__setitem__(8, 0.0), r"camera_info K is not a pinhole matrix"),
    (lambda m: m.k.__setitem__(2, float("nan")), r"camera_info K is not a pinhole matrix"),
    (lambda m: setattr(m, "k", [0.0] * 9), r"camera_info K is not a pinhole matrix"),
    # Positive but no camera's: each once made inference allocate tens of gigabytes.
    (lambda m: (m.k.__setitem__(0, 1e6), m.k.__setitem__(4, 1e6)),
     r"camera_info K gives a field of view of 0.00367° x 0.00275° for 64x48 pixels \(fx 1e\+06, "
     r"fy 1e\+06\); a camera's lies within \[1, 170\]°"),
    (lambda m: m.k.__setitem__(4, 1e-6), r"field of view of 56.1° x 180°"),
    (lambda m: m.k.__setitem__(2, 1e5), r"principal point \(1e\+05, 24\) lies far outside the "
                                        r"64x48 image"),
])
def test_bad_camera_info_is_rejected(edit, pattern):
    msg = camera_to_camera_info(PinholeCamera(64, 48, 60.0, 60.0, 32.0, 24.0), "f", Time())
    edit(msg)
    with pytest.raises(ConversionError, match=pattern):
        camera_info_to_camera(msg)
    assert issubclass(ConversionError, PtpnetError)


def test_unfilled_camera_info_is_rejected():
    with pytest.raises(ConversionError, match=r"K is not a pinhole matrix"):
        camera_info_to_camera(CameraInfo())


def test_trajectory_markers_trace_the_path_and_axes():
    rng = np.random.default_rng(6)
    T = random_poses(rng, 9)
    markers = trajectory_markers(T, "camera_color_optical_frame", Time(sec=3), axis_length_m=0.05)
    path, axes = markers.markers
    assert path.type == Marker.LINE_STRIP and axes.type == Marker.LINE_LIST
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in path.points], T[:, :3, 3])
    assert len(axes.points) == 9 * 3 * 2 == len(axes.colors)
    for i in range(9):
        for k in range(3):
            a, b = axes.points[6 * i + 2 * k], axes.points[6 * i + 2 * k + 1]
            np.testing.assert_allclose([b.x - a.x, b.y - a.y, b.z - a.z], 0.05 * T[i, :3, k],
                                       atol=1e-12)
            colour = axes.colors[6 * i + 2 * k]
            assert [colour.r, colour.g, colour.b][k] == 1.0
    for m in markers.markers:
        assert m.header.frame_id == "camera_color_optical_frame" and m.header.stamp.sec == 3
    assert len({(m.ns, m.id) for m in markers.markers}) == 2
    with pytest.raises(ConversionError, match=r"marker poses must be finite \(N, 4, 4\)"):
        trajectory_markers(np.full((2, 4, 4), np.nan), "f", Time())


# --- parameters ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Inner:
    slop_s: float = field(default=0.02, metadata={"description": "slop, seconds",
                                                  "range": (0.0, 1.0)})


@dataclass(frozen=True)
class Example:
    rate_hz: float = field(default=30.0, metadata={"description": "rate, Hz",
                                                   "range": (0.5, 120.0)})
    count: int = field(default=3, metadata={"description": "count", "range": (1, 10)})
    mode: str = field(default="a", metadata={"description": "mode", "choices": ("a", "b")})
    enabled: bool = field(default=True, metadata={"description": "on or off"})
    names: tuple[str, ...] = field(default=("x", "y"), metadata={"description": "names"})
    gains: tuple[float, ...] = field(default=(), metadata={"description": "gains",
                                                           "range": (0.0, 5.0)})
    inner: Inner = field(default_factory=lambda: Inner(slop_s=0.5))

    def __post_init__(self) -> None:
        if self.count == 7:
            raise ConfigError(f"Example.count must not be 7, got {self.count}")


@pytest.fixture
def make_node(ros_context):
    import rclpy

    nodes = []

    def make(overrides=()):
        node = rclpy.create_node("params_under_test", context=ros_context,
                                 parameter_overrides=list(overrides))
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def test_declared_parameters_have_descriptions_ranges_and_are_read_only(make_node):
    from rcl_interfaces.msg import ParameterType

    from ptpnet_ros.params import declare_config

    node = make_node()
    config = declare_config(node, Example)
    assert config == Example()
    assert config.inner.slop_s == 0.5  # the nested field's default, not Inner's
    described = {d.name: d for d in node.describe_parameters(
        ["rate_hz", "count", "mode", "enabled", "names", "gains", "inner.slop_s"])}
    rate = described["rate_hz"]
    assert rate.description == "rate, Hz" and rate.read_only
    assert rate.type == ParameterType.PARAMETER_DOUBLE
    assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == \
        (0.5, 120.0)
    assert (described["count"].integer_range[0].from_value,
            described["count"].integer_range[0].to_value) == (1, 10)
    assert described["mode"].additional_constraints == "one of ['a', 'b']"
    assert described["gains"].additional_constraints == "every element in [0.0, 5.0]"
    assert described["gains"].type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert described["names"].type == ParameterType.PARAMETER_STRING_ARRAY
    assert described["inner.slop_s"].floating_point_range[0].to_value == 1.0
    result = node.set_parameters([__import__("rclpy").parameter.Parameter("count", value=4)])
    assert not result[0].successful and "read-only" in result[0].reason


def test_overrides_are_read_back_into_the_dataclass(make_node):
    from ptpnet_ros.params import as_overrides, declare_config

    node = make_node(as_overrides({"rate_hz": 10.0, "count": 9, "mode": "b", "enabled": False,
                                   "names": ("p",), "gains": (1.0, 2.5),
                                   "inner.slop_s": 0.0}))
    assert declare_config(node, Example) == Example(
        rate_hz=10.0, count=9, mode="b", enabled=False, names=("p",), gains=(1.0, 2.5),
        inner=Inner(slop_s=0.0))


@pytest.mark.parametrize(("overrides", "pattern"), [
    ({"rate_hz": 500.0}, r"parameter 'rate_hz' = 500.0 is out of range; expected in "
                         r"\[0.5, 120.0\]"),
    ({"count": 0}, r"parameter 'count' = 0 is out of range; expected in \[1, 10\]"),
    ({"rate_hz": 30}, r"parameter 'rate_hz' must be a double, got 30 \(write a decimal point"),
    ({"count": "3"}, r"parameter 'count' must be an integer, got '3'"),
    ({"mode": "c"}, r"parameter 'mode' = 'c' is not allowed; expected one of \['a', 'b'\]"),
    ({"gains": (1.0, 9.0)}, r"parameter 'gains' = \[1.0, 9.0\] is out of range; expected "
                            r"every element in \[0.0, 5.0\]"),
    ({"count": 7}, r"invalid parameters: Example.count must not be 7, got 7"),
    ({"inner.slop_s": 2.0}, r"parameter 'inner.slop_s' = 2.0 is out of range"),
])
def test_bad_parameters_refuse_with_a_message(make_node, overrides, pattern):
    from ptpnet_ros.params import ParameterError, as_overrides, declare_config

    node = make_node(as_overrides(overrides))
    with pytest.raises(ParameterError, match=pattern):
        declare_config(node, Example)
    assert issubclass(ParameterError, ConfigError)


def test_undocumented_or_unsupported_fields_are_refused():
    from ptpnet_ros.params import ParameterError, parameter_specs

    @dataclass(frozen=True)
    class NoDescription:
        x: float = 1.0

    @dataclass(frozen=True)
    class BadType:
        x: dict = field(default_factory=dict, metadata={"description": "d"})

    @dataclass(frozen=True)
    class BadKey:
        x: float = field(default=1.0, metadata={"description": "d", "units": "m"})

    with pytest.raises(ParameterError, match=r"NoDescription.x has no description"):
        parameter_specs(NoDescription)
    with pytest.raises(ParameterError, match=r"BadType.x has type .*dict.*; a parameter field "
                                             r"must be bool, int, float, str"):
        parameter_specs(BadType)
    with pytest.raises(ParameterError, match=r"BadKey.x has unknown metadata \['units'\]"):
        parameter_specs(BadKey)


def _node_configs():
    from ptpnet_ros import camera_to_robot, inference, rgbd_ingest, segmentation, sim_camera

    return [(rgbd_ingest.NODE_NAME, rgbd_ingest.IngestConfig),
            (segmentation.NODE_NAME, segmentation.SegmentationConfig),
            (inference.NODE_NAME, inference.InferenceConfig),
            (camera_to_robot.NODE_NAME, camera_to_robot.CameraToRobotConfig),
            (sim_camera.NODE_NAME, sim_camera.SimCameraConfig)]


@pytest.mark.parametrize(("node_name", "config_cls"), _node_configs())
def test_config_files_hold_every_parameter_with_the_dataclass_default(node_name, config_cls):
    from ptpnet_ros.params import config_defaults, load_params_file, parameter_specs

    from_file = load_params_file(config_dir() / f"{node_name}.yaml", node_name)
    assert from_file == config_defaults(config_cls)
    specs = parameter_specs(config_cls)
    assert all(s.description for s in specs)
    # Doubles in the file carry a decimal point, or rclpy would refuse them as integers.
    for s in specs:
        if s.scalar is float and not s.is_array:
            assert isinstance(from_file[s.name], float), s.name


def test_load_params_file_errors(tmp_path):
    from ptpnet_ros.params import load_params_file

    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    a: 1\nother:\n  ros__parameters:\n    b: 2\n")
    with pytest.raises(ConfigError, match=r"has no block for node 'mine'; it has \['/\*\*', "
                                          r"'other'\]"):
        load_params_file(path, "mine")
    assert load_params_file(path, "other") == {"a": 1, "b": 2}
    path.write_text("mine:\n  params: {}\n")
    with pytest.raises(ConfigError, match=r"'mine' needs a ros__parameters mapping"):
        load_params_file(path, "mine")
    with pytest.raises(ConfigError, match=r"cannot read parameter file"):
        load_params_file(tmp_path / "missing.yaml", "mine")


# --- QoS -------------------------------------------------------------------------------------

def test_qos_profiles_are_the_documented_choices():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from ptpnet_ros import qos

    assert qos.describe(qos.CAMERA_SUBSCRIPTION) == "reliable, volatile, keep_last 5"
    assert qos.describe(qos.IMAGE) == "reliable, volatile, keep_last 1"
    assert qos.describe(qos.LATCHED) == "reliable, transient_local, keep_last 1"
    assert qos.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.DIAGNOSTICS.reliability == ReliabilityPolicy.RELIABLE


def test_qos_helpers_declare_overrides_and_apply_them(make_node):
    from rclpy.parameter import Parameter
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import Image

    from ptpnet_ros import qos

    node = make_node([Parameter("qos_overrides./cam.subscription.reliability",
                                value="best_effort")])
    sub = qos.create_subscription(node, Image, "/cam", lambda m: None, qos.CAMERA_SUBSCRIPTION)
    pub = qos.create_publisher(node, Image, "/out", qos.LATCHED)
    assert sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert pub.qos_profile.durability == qos.LATCHED.durability
    names = set(node.get_parameters_by_prefix("qos_overrides"))
    assert {"/cam.subscription.reliability", "/cam.subscription.durability",
            "/out.publisher.depth", "/out.publisher.history"} <= names
    # The override is that node's alone: the profile constants are not changed by it, and
    # the next node's subscription gets the profile as written.
    assert qos.CAMERA_SUBSCRIPTION.reliability == ReliabilityPolicy.RELIABLE
    other = make_node([])
    assert qos.create_subscription(other, Image, "/cam", lambda m: None,
                                   qos.CAMERA_SUBSCRIPTION).qos_profile.reliability \
        == ReliabilityPolicy.RELIABLE
