"""The perception nodes in-process, each on a private context with parameter overrides, fed
frames from our own renderer: outputs carry their input's stamp (Isaac ROS style), bad input
is dropped with its log message while the node keeps serving, the networks' outputs equal the
predictors' on the same frame, inference never builds a backlog, the calibration is applied,
and the simulated camera publishes what realsense2_camera does. Two subprocess tests run a
node's ``main()``: refusing bad parameters with exit status 1, and exiting cleanly on Ctrl-C.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid

import numpy as np
import pytest
import torch
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.catalog import resolve_shoe
from ptpnet_core.checkpoint import save_checkpoint
from ptpnet_core.depth_model import DepthNoiseModel
from ptpnet_core.errors import ConfigError
from ptpnet_core.hook import load_hook
from ptpnet_core.kinematics import load_calibration
from ptpnet_core.mask_completion import CompletionConfig, complete_mask
from ptpnet_core.models import PtPNet, PtPNetConfig, UNet, UNetConfig
from ptpnet_core.paths import config_dir
from ptpnet_core.predictor import MaskPredictor, TrajectoryPredictor
from ptpnet_core.refine import RefineConfig, refine_trajectory
from ptpnet_core.render import SceneRenderer, random_scene, upright_pose
from ptpnet_core.se3 import invert, is_rotation, make_transform, sample_uniform_rotations
from ptpnet_ros import frame_drops, qos
from ptpnet_ros import motion_status as ms
from ptpnet_ros.conversions import (
    camera_to_camera_info,
    matrices_to_pose_array,
    pose_array_to_matrices,
    stamp_to_ns,
)
from ptpnet_ros.image_conversion import image_to_msg, metres_to_depth, msg_to_image, to_gray
from ptpnet_ros.params import ParameterError, as_overrides

FRAME = "camera_color_optical_frame"
TIMEOUT_S = 20.0
SMALL_PTPNET = PtPNetConfig.compact(input_size=(48, 64), features=32, hidden=(16, 16))
SMALL_UNET = UNetConfig(input_size=(32, 48), base_channels=4, levels=3)


def stamp(k: int, offset_ms: int = 0) -> Time:
    ns = 1_700_000_000 * 10**9 + k * 33_000_000 + offset_ms * 1_000_000
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


@pytest.fixture(scope="module")
def frame():
    """One 80x60 D435-like frame of a generated shoe on the table, from the cell's camera."""
    rng = np.random.default_rng(11)
    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml").resized(80, 60)
    scene = random_scene(resolve_shoe("pump_003"), rng, upright_pose(0.7, 0.5, 0.0))
    rendered = SceneRenderer(scene, camera).render(invert(load_calibration()), rng,
                                                   DepthNoiseModel.from_yaml())
    assert rendered.mask.sum() > 50 and (rendered.depth_m > 0).mean() > 0.5
    return rendered


class Rig:
    """The node under test plus a probe node on one single-threaded executor; every wait is
    bounded."""

    def __init__(self, context, node) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = node
        self.probe = rclpy.create_node(f"probe_{uuid.uuid4().hex[:8]}", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self.executor.add_node(self.probe)
        self.pubs, self.subs = [], []
        self.closed = False

    def publisher(self, msg_type, topic, profile=qos.IMAGE):
        pub = self.probe.create_publisher(msg_type, topic, profile)
        self.pubs.append(pub)
        return pub

    def collect(self, msg_type, topic, profile=qos.IMAGE) -> list:
        received = []
        self.subs.append(self.probe.create_subscription(msg_type, topic, received.append,
                                                        profile))
        return received

    def spin_until(self, condition, what: str, timeout_s: float = TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
            self.executor.spin_once(timeout_sec=0.02)

    def wait_matched(self) -> None:
        self.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in self.pubs)
                        and all(s.get_publisher_count() >= 1 for s in self.subs),
                        "publishers and subscriptions to match")

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.executor.shutdown(timeout_sec=1.0)
        self.probe.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def rig_of(ros_context):
    rigs = []

    def make(node_cls, overrides=None):
        node = node_cls(context=ros_context, parameter_overrides=as_overrides(overrides or {}))
        rig = Rig(ros_context, node)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


def same_stamp(a: Time, b: Time) -> bool:
    return stamp_to_ns(a) == stamp_to_ns(b)


# --- rgbd_ingest -----------------------------------------------------------------------------

def camera_msgs(frame, k, colour="rgb8", depth="16UC1", depth_scale=0.001, depth_offset_ms=3,
                info_camera=None, depth_image=None, depth_frame=FRAME):
    rgb = frame.color if colour == "rgb8" else np.ascontiguousarray(frame.color[..., ::-1])
    if depth_image is None:
        depth_image = metres_to_depth(frame.depth_m, depth, depth_scale)
    return (image_to_msg(rgb, colour, stamp(k), FRAME),
            image_to_msg(depth_image, depth, stamp(k, depth_offset_ms), depth_frame),
            camera_to_camera_info(info_camera or frame.camera, FRAME, stamp(k)))


class IngestProbe:
    def __init__(self, rig, sensor_data=False) -> None:
        from rclpy.qos import qos_profile_sensor_data

        profile = qos_profile_sensor_data if sensor_data else qos.IMAGE
        self.rig = rig
        self.colour = rig.publisher(Image, "/camera/camera/color/image_raw", profile)
        self.depth = rig.publisher(Image, "/camera/camera/aligned_depth_to_color/image_raw",
                                   profile)
        self.info = rig.publisher(CameraInfo, "/camera/camera/color/camera_info", profile)
        self.gray = rig.collect(Image, "/ptpnet/rgbd/gray")
        self.depth_out = rig.collect(Image, "/ptpnet/rgbd/depth")
        self.info_out = rig.collect(CameraInfo, "/ptpnet/rgbd/camera_info")
        rig.wait_matched()

    def send(self, msgs, with_info=True) -> None:
        received = self.rig.node.sync.stats.received
        colour, depth, info = msgs
        self.colour.publish(colour)
        self.depth.publish(depth)
        n = 2
        if with_info:
            self.info.publish(info)
            n = 3
        self.rig.spin_until(lambda: self.rig.node.sync.stats.received >= received + n,
                            "the node to receive the frame")

    def wait_outputs(self, n: int) -> None:
        self.rig.spin_until(lambda: min(len(self.gray), len(self.depth_out),
                                        len(self.info_out)) >= n, f"{n} ingested frame(s)")


def test_ingest_converts_and_keeps_the_colour_stamp(rig_of, frame):
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode, {"depth_scale": 0.0005})
    probe = IngestProbe(rig)
    assert not any(s.switched for s in rig.node.subs)  # a reliable camera keeps it reliable
    cases = [("rgb8", "16UC1"), ("bgr8", "32FC1"), ("rgb8", "32FC1")]
    for k, (colour, depth) in enumerate(cases):
        probe.send(camera_msgs(frame, k, colour, depth, depth_scale=0.0005))
        probe.wait_outputs(k + 1)
    for k, (_, depth) in enumerate(cases):
        gray, depth_msg, info = probe.gray[k], probe.depth_out[k], probe.info_out[k]
        for msg in (gray, depth_msg, info):
            assert same_stamp(msg.header.stamp, stamp(k)), "output must carry the colour stamp"
            assert msg.header.frame_id == FRAME
        assert gray.encoding == "mono8" and depth_msg.encoding == "32FC1"
        np.testing.assert_array_equal(msg_to_image(gray), to_gray(frame.color, "rgb8"))
        raw = metres_to_depth(frame.depth_m, depth, 0.0005)
        expected = raw * np.float32(0.0005) if depth == "16UC1" else raw
        np.testing.assert_allclose(msg_to_image(depth_msg), expected, rtol=1e-6)
        np.testing.assert_array_equal(np.reshape(info.k, (3, 3)), frame.camera.K)
    assert rig.node.frames_out == 3 and not rig.node.log.counts
    # No segmentation or inference in the graph: the flow control (on by default) stands
    # aside and every frame goes out at once.
    assert rig.node.config.max_in_flight == 1 and not rig.node.in_flight


def test_ingest_accepts_a_sensor_data_publisher(rig_of, frame):
    from rclpy.qos import ReliabilityPolicy

    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode)
    # A reliable request gets nothing from a best-effort publisher: the camera subscriptions
    # notice and re-subscribe best effort (matching is what IngestProbe waits for).
    probe = IngestProbe(rig, sensor_data=True)
    # The graph counts an incompatible subscription as present, so matching alone does not
    # mean the switch has happened yet: wait for it (bounded), then for the new match.
    rig.spin_until(lambda: all(s.switched for s in rig.node.subs),
                   "the camera subscriptions to switch to best effort")
    rig.wait_matched()
    assert all(s.subscription.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
               for s in rig.node.subs)
    probe.send(camera_msgs(frame, 0))
    probe.wait_outputs(1)
    assert same_stamp(probe.gray[0].header.stamp, stamp(0))


def test_ingest_drops_bad_frames_with_a_message_and_keeps_serving(rig_of, frame):
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode, {"log_period_s": 0.0})
    drops = rig.collect(DiagnosticStatus, frame_drops.TOPIC, qos.DIAGNOSTICS)
    probe = IngestProbe(rig)
    node = rig.node
    gray16 = np.zeros((60, 80), np.uint16)
    nan_depth = frame.depth_m.copy()
    nan_depth[0, :5] = np.nan
    nan_depth[1, :2] = np.inf
    bad = [
        ("encoding", (image_to_msg(gray16, "16UC1", stamp(0), FRAME),
                      *camera_msgs(frame, 0)[1:]),
         r"colour image rejected: image encoding '16UC1' is not allowed here; expected one of "
         r"['bgr8', 'rgb8']"),
        ("encoding", (camera_msgs(frame, 1)[0], image_to_msg(
            np.zeros((60, 80), np.uint8), "mono8", stamp(1), FRAME), camera_msgs(frame, 1)[2]),
         "depth image rejected: image encoding 'mono8' is not allowed here"),
        ("size", camera_msgs(frame, 2, depth_image=np.ones((30, 40), np.uint16)),
         "depth image is 30x40 but colour 60x80 (rows x columns)"),
        ("size", camera_msgs(frame, 3, info_camera=frame.camera.resized(40, 30)),
         "camera_info is 30x40 but the images are 60x80 (rows x columns)"),
        ("empty_depth", camera_msgs(frame, 4, depth_image=gray16),
         "depth image 16UC1 has no valid reading (all zero, NaN or inf)"),
        ("frame_id", camera_msgs(frame, 5, depth_frame="camera_depth_optical_frame"),
         "depth is in frame 'camera_depth_optical_frame' but colour in "
         "'camera_color_optical_frame': depth must be aligned to colour"),
    ]
    for i, (reason, msgs, text) in enumerate(bad):
        before = node.log.counts[reason]
        probe.send(msgs)
        assert node.log.counts[reason] == before + 1, (i, dict(node.log.counts))
        assert text in node.log.last[reason]
    assert node.frames_out == 0 and probe.gray == []
    # Each drop is said on /ptpnet/frame_dropped too, with the frame's stamp, for a pick.
    rig.spin_until(lambda: len(drops) == len(bad), "a frame_dropped status per bad frame")
    for i, ((_, _, text), status) in enumerate(zip(bad, drops, strict=True)):
        values = ms.status_values(status)
        assert values["stamp"] == ms.stamp_key(stamp(i)) and values["node"] == "rgbd_ingest"
        assert text in values["reason"]

    # No camera info for frame 6: it is given up on once frame 7 (complete, with NaN and inf
    # depth) pairs, and the log names the missing stream.
    probe.send(camera_msgs(frame, 6), with_info=False)
    probe.send(camera_msgs(frame, 7, depth="32FC1", depth_image=nan_depth))
    probe.wait_outputs(1)
    assert node.log.counts["sync_unpaired"] == 1
    assert node.log.last["sync_unpaired"] == (
        f"frame dropped: dropped color stamped {stamp(6).sec}.{stamp(6).nanosec:09d} "
        "(unpaired): no camera_info message within slop")
    assert node.log.counts["non_finite"] == 1
    assert node.log.last["non_finite"].startswith("7 NaN/inf depth readings set to 0")
    out = msg_to_image(probe.depth_out[0])
    assert np.all(np.isfinite(out)) and np.all(out[0, :5] == 0) and np.all(out[1, :2] == 0)
    assert same_stamp(probe.gray[0].header.stamp, stamp(7))

    # And a plain good frame after all that.
    probe.send(camera_msgs(frame, 8))
    probe.wait_outputs(2)
    assert same_stamp(probe.gray[1].header.stamp, stamp(8)) and node.frames_out == 2


def test_ingest_refuses_bad_parameters(ros_context):
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    for overrides, pattern in [
        ({"depth_scale": 0.0}, r"parameter 'depth_scale' = 0.0 is out of range; expected in "
                               r"\[1e-06, 1.0\]"),
        ({"sync.queue_size": 0}, r"parameter 'sync.queue_size' = 0 is out of range"),
        ({"depth_scale": 1}, r"parameter 'depth_scale' must be a double, got 1"),
        ({"max_in_flight": -1}, r"parameter 'max_in_flight' = -1 is out of range"),
        ({"in_flight_timeout_s": 0.0}, r"parameter 'in_flight_timeout_s' = 0.0 is out of range"),
        ({"max_wait_s": 2.0}, r"parameter 'max_wait_s' = 2.0 is out of range"),
    ]:
        with pytest.raises(ParameterError, match=pattern):
            RgbdIngestNode(context=ros_context, parameter_overrides=as_overrides(overrides))


class DownstreamProbe:
    """Stands in for segmentation and inference: publishes their results, so that the ingest's
    flow control acts (it only does while both topics have a publisher)."""

    def __init__(self, rig, matched: bool = True) -> None:
        # matched: the rig waits for the node to subscribe (it does only with flow control).
        create = rig.publisher if matched else rig.probe.create_publisher
        self.rig = rig
        self.trajectory = create(PoseArray, "/ptpnet/trajectory", qos.LATCHED)
        self.mask = create(Image, "/ptpnet/mask", qos.IMAGE)
        self.rejected = create(DiagnosticStatus, "/ptpnet/trajectory_rejected",
                               qos.DIAGNOSTICS)

    def trajectory_for(self, k: int) -> None:
        msg = PoseArray()
        msg.header.stamp = stamp(k)
        msg.header.frame_id = FRAME
        self.trajectory.publish(msg)

    def rejection_for(self, k: int) -> None:
        self.rejected.publish(ms.make_status("inference", ms.WARN, "inside the shoe",
                                             {"stamp": ms.stamp_key(stamp(k))}))

    def mask_for(self, frame, k: int, shoe: bool) -> None:
        mask = (frame.mask if shoe else np.zeros_like(frame.mask)).astype(np.uint8) * 255
        self.mask.publish(image_to_msg(mask, "mono8", stamp(k), FRAME))

    def idle(self, seconds: float = 0.3) -> None:
        """Spin for a while (to see that nothing more comes out)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.rig.executor.spin_once(timeout_sec=0.02)


def stamps_of(msgs) -> list[int]:
    return [stamp_to_ns(m.header.stamp) for m in msgs]


def ingest_with_frame_0_in_flight(rig_of, frame, max_wait_s: float):
    """An ingest node with segmentation and inference stand-ins in the graph (the flow control
    on) that has forwarded frame 0 and awaits its result: ``(rig, downstream, probe)``."""
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode, {"in_flight_timeout_s": 30.0, "max_wait_s": max_wait_s})
    downstream = DownstreamProbe(rig)
    probe = IngestProbe(rig)
    probe.send(camera_msgs(frame, 0))
    probe.wait_outputs(1)
    return rig, downstream, probe


def test_ingest_holds_frames_while_one_awaits_its_result(rig_of, frame):
    """With segmentation and inference in the graph, one frame at a time goes down the chain;
    the newest frame waits for its result and goes out as soon as it comes back."""
    rig, downstream, probe = ingest_with_frame_0_in_flight(rig_of, frame, max_wait_s=1.0)
    probe.send(camera_msgs(frame, 1))
    probe.send(camera_msgs(frame, 2))
    downstream.idle()
    assert stamps_of(probe.gray) == [stamp_to_ns(stamp(0))], "frames 1, 2 must wait"
    # A result for a frame that is not in flight, and a shoe mask (the frame goes on to
    # inference), free nothing.
    downstream.trajectory_for(1)
    downstream.mask_for(frame, 0, shoe=True)
    downstream.idle()
    assert len(probe.gray) == 1
    # Frame 0's trajectory: the newest waiting frame goes, the one it replaced never does.
    downstream.trajectory_for(0)
    probe.wait_outputs(2)
    assert stamps_of(probe.gray) == [stamp_to_ns(stamp(k)) for k in (0, 2)]
    assert rig.node.frames_replaced == 1
    # An empty mask is a result too: no trajectory will come for that frame.
    downstream.mask_for(frame, 2, shoe=False)
    downstream.idle()
    probe.send(camera_msgs(frame, 3))
    probe.wait_outputs(3)
    assert stamps_of(probe.gray)[-1] == stamp_to_ns(stamp(3))
    # So is a rejection: inference publishes no trajectory whose approach stays in the shoe.
    probe.send(camera_msgs(frame, 4))
    downstream.idle()
    assert len(probe.gray) == 3
    downstream.rejection_for(3)
    probe.wait_outputs(4)
    assert stamps_of(probe.gray)[-1] == stamp_to_ns(stamp(4))
    assert stamps_of(probe.depth_out) == stamps_of(probe.gray) == stamps_of(probe.info_out)
    assert rig.node.frames_timed_out == 0


def test_ingest_drops_a_frame_that_waited_too_long_for_the_next(rig_of, frame):
    """A waiting frame older than max_wait_s when its slot frees is dropped; the next camera
    frame then goes out as it comes."""
    rig, downstream, probe = ingest_with_frame_0_in_flight(rig_of, frame, max_wait_s=0.2)
    probe.send(camera_msgs(frame, 1))
    downstream.idle(0.6)  # frame 1 waits longer than 0.2 s
    downstream.trajectory_for(0)
    downstream.idle()
    assert stamps_of(probe.gray) == [stamp_to_ns(stamp(0))]
    assert rig.node.frames_stale == 1 and "stale" in rig.node.log.counts
    assert not rig.node.in_flight and rig.node.waiting is None
    probe.send(camera_msgs(frame, 2))
    probe.wait_outputs(2)
    assert stamps_of(probe.gray)[-1] == stamp_to_ns(stamp(2))
    # A frame that waited less than the limit goes out when the slot frees.
    probe.send(camera_msgs(frame, 3))
    downstream.trajectory_for(2)
    probe.wait_outputs(3)
    assert stamps_of(probe.gray)[-1] == stamp_to_ns(stamp(3))
    assert rig.node.frames_stale == 1


def test_ingest_frees_a_frame_whose_result_never_comes(rig_of, frame):
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode, {"in_flight_timeout_s": 0.2})
    DownstreamProbe(rig)
    probe = IngestProbe(rig)
    probe.send(camera_msgs(frame, 0))
    probe.wait_outputs(1)
    threading.Event().wait(0.3)
    probe.send(camera_msgs(frame, 1))
    probe.wait_outputs(2)
    assert rig.node.frames_timed_out == 1 and "no_result" in rig.node.log.counts


def test_ingest_never_sends_a_waiting_frame_after_a_newer_one(rig_of, frame):
    """A slot freed by the timeout goes to the newest frame; the older one that waited for it
    is replaced, never sent after the newer one (out of order), even with max_wait_s 1 s."""
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode, {"in_flight_timeout_s": 0.3, "max_wait_s": 1.0})
    downstream = DownstreamProbe(rig)
    probe = IngestProbe(rig)
    probe.send(camera_msgs(frame, 0))
    probe.wait_outputs(1)
    probe.send(camera_msgs(frame, 1))  # waits: frame 0 is in flight
    downstream.idle(0.4)  # frame 0's slot times out
    probe.send(camera_msgs(frame, 2))
    probe.wait_outputs(2)
    downstream.trajectory_for(2)
    downstream.idle()
    assert stamps_of(probe.gray) == [stamp_to_ns(stamp(k)) for k in (0, 2)]
    assert rig.node.waiting is None and rig.node.frames_replaced == 1
    assert rig.node.frames_timed_out == 1


def test_ingest_forwards_every_frame_without_flow_control(rig_of, frame):
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    rig = rig_of(RgbdIngestNode, {"max_in_flight": 0})
    DownstreamProbe(rig, matched=False)
    probe = IngestProbe(rig)
    for k in range(3):
        probe.send(camera_msgs(frame, k))
        probe.wait_outputs(k + 1)
    assert not rig.node.result_subs
    assert rig.node.frames_replaced == 0 and not rig.node.in_flight


# --- segmentation ----------------------------------------------------------------------------

def unet_checkpoint(path, constant_logit: float | None = None, seed: int = 0):
    torch.manual_seed(seed)
    model = UNet(SMALL_UNET)
    if constant_logit is not None:
        with torch.no_grad():
            model.out.weight.zero_()
            model.out.bias.fill_(constant_logit)
    return save_checkpoint(path, model, SMALL_UNET, 0, {})


class SegmentationProbe:
    def __init__(self, rig) -> None:
        self.rig = rig
        self.pubs = [rig.publisher(Image, "/ptpnet/rgbd/gray"),
                     rig.publisher(Image, "/ptpnet/rgbd/depth"),
                     rig.publisher(CameraInfo, "/ptpnet/rgbd/camera_info")]
        self.mask = rig.collect(Image, "/ptpnet/mask")
        self.gray = rig.collect(Image, "/ptpnet/masked/gray")
        self.depth = rig.collect(Image, "/ptpnet/masked/depth")
        self.info = rig.collect(CameraInfo, "/ptpnet/masked/camera_info")
        rig.wait_matched()

    def send(self, frame, k) -> None:
        for pub, msg in zip(self.pubs, (
                image_to_msg(frame.gray, "mono8", stamp(k), FRAME),
                image_to_msg(frame.depth_m, "32FC1", stamp(k), FRAME),
                camera_to_camera_info(frame.camera, FRAME, stamp(k))), strict=True):
            pub.publish(msg)


def test_segmentation_masks_with_the_networks_mask_and_keeps_the_stamp(rig_of, frame,
                                                                       tmp_path):
    from ptpnet_ros.segmentation import SegmentationNode

    path = unet_checkpoint(tmp_path / "unet.pt", seed=3)
    # A threshold at the median shoe probability of this frame: about half the pixels are in
    # the random network's mask, so both the mask and the masking are non-trivial.
    logits = MaskPredictor.from_checkpoint(path).logits(frame.gray, frame.depth_m).numpy()
    threshold = float(1.0 / (1.0 + np.exp(-np.median(logits))))
    rig = rig_of(SegmentationNode, {"model_path": str(path), "threshold": threshold,
                                    "completion.enabled": False, "zoom.enabled": False})
    probe = SegmentationProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(lambda: len(probe.mask) == 1 and len(probe.info) == 1
                   and len(probe.gray) == 1 and len(probe.depth) == 1,
                   "the mask and the masked pair")
    expected = MaskPredictor.from_checkpoint(path, threshold=threshold).predict(
        frame.gray, frame.depth_m)
    assert 0.2 < expected.mean() < 0.8
    mask = msg_to_image(probe.mask[0])
    assert probe.mask[0].encoding == "mono8" and set(np.unique(mask)) == {0, 255}
    np.testing.assert_array_equal(mask == 255, expected)
    np.testing.assert_array_equal(msg_to_image(probe.gray[0]), np.where(expected, frame.gray, 0))
    np.testing.assert_array_equal(msg_to_image(probe.depth[0]),
                                  np.where(expected, frame.depth_m, 0))
    for msg in (probe.mask[0], probe.gray[0], probe.depth[0], probe.info[0]):
        assert same_stamp(msg.header.stamp, stamp(0)) and msg.header.frame_id == FRAME


def test_segmentation_all_shoe_and_empty_mask(rig_of, frame, tmp_path):
    from ptpnet_ros.segmentation import SegmentationNode

    # A UNet that calls every pixel shoe, passed on as it comes (the completion would keep
    # only the pixels around the table's largest blob).
    rig = rig_of(SegmentationNode, {"model_path": str(unet_checkpoint(tmp_path / "a.pt", 10.0)),
                                    "completion.enabled": False, "zoom.enabled": False})
    probe = SegmentationProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(lambda: len(probe.info) == 1 and len(probe.gray) == 1
                   and len(probe.depth) == 1, "the masked pair")
    assert np.all(msg_to_image(probe.mask[0]) == 255)
    np.testing.assert_array_equal(msg_to_image(probe.gray[0]), frame.gray)
    np.testing.assert_array_equal(msg_to_image(probe.depth[0]), frame.depth_m)
    rig.close()

    rig = rig_of(SegmentationNode, {"model_path": str(unet_checkpoint(tmp_path / "n.pt", -10.0))})
    drops = rig.collect(DiagnosticStatus, frame_drops.TOPIC, qos.DIAGNOSTICS)
    probe = SegmentationProbe(rig)
    probe.send(frame, 1)
    rig.spin_until(lambda: len(probe.mask) == 1, "the empty mask")
    assert not msg_to_image(probe.mask[0]).any()
    assert same_stamp(probe.mask[0].header.stamp, stamp(1))
    # The decision is made in the callback that published the mask, before it returned.
    assert rig.node.empty_masks == 1 and rig.node.frames_out == 0
    assert "no shoe in view" in rig.node.log.last["empty_mask"]
    assert probe.gray == [] and probe.depth == [] and probe.info == []
    rig.spin_until(lambda: drops, "the frame_dropped status")
    assert ms.status_values(drops[0]) == {
        "stamp": ms.stamp_key(stamp(1)), "node": "segmentation",
        "reason": "no shoe in view: the segmentation's mask is empty"}


def test_segmentation_completes_the_mask_from_the_depth(rig_of, frame, tmp_path):
    from ptpnet_ros.segmentation import SegmentationNode

    # A UNet that sees only the top rows of the shoe: the completion gives the rest back.
    path = unet_checkpoint(tmp_path / "unet.pt", seed=3)
    rig = rig_of(SegmentationNode, {"model_path": str(path), "log_period_s": 0.0,
                                    "zoom.enabled": False})
    rows = np.nonzero(frame.mask.any(axis=1))[0]
    seen = frame.mask & (np.arange(frame.mask.shape[0])[:, None] < rows[0] + 3)
    logits = np.where(seen, 8.0, -8.0).astype(np.float32)

    class TopRows:
        logit_threshold = 0.0

        def logits(self, gray, depth_m):
            return torch.from_numpy(logits)

    rig.node.predictor = TopRows()
    probe = SegmentationProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(lambda: len(probe.mask) == 1 and len(probe.gray) == 1, "the mask")
    expected = complete_mask(logits, frame.depth_m, frame.camera.K, CompletionConfig())
    assert expected.replaced
    mask = msg_to_image(probe.mask[0]) == 255
    np.testing.assert_array_equal(mask, expected.mask)
    iou = (mask & frame.mask).sum() / (mask | frame.mask).sum()
    assert iou > 0.7 > (seen.sum() / frame.mask.sum())
    assert "depth's outline used" in rig.node.log.last["completion"]


def fake_window_px(fake, frame) -> int:
    return sum(h * w for h, w in fake.calls if (h, w) != frame.gray.shape)


def test_segmentation_looks_again_where_the_first_pass_found_no_shoe(rig_of, frame, tmp_path):
    from ptpnet_ros.segmentation import SegmentationNode

    # A UNet that sees nothing in the whole frame and everything in a zoomed window: the node
    # finds the shoe through the second pass on the objects above the table.
    path = unet_checkpoint(tmp_path / "unet.pt", seed=3)
    rig = rig_of(SegmentationNode, {"model_path": str(path), "log_period_s": 0.0})
    assert rig.node.config.zoom.enabled

    class SeesOnlyWindows:
        logit_threshold = 0.0

        def __init__(self) -> None:
            self.calls = []

        def logits(self, gray, depth_m):
            self.calls.append(gray.shape)
            whole = gray.shape == frame.gray.shape
            return torch.full(gray.shape, -8.0 if whole else 8.0)

    rig.node.predictor = fake = SeesOnlyWindows()
    probe = SegmentationProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(lambda: len(probe.mask) == 1 and len(probe.gray) == 1, "the mask")
    assert fake.calls[0] == frame.gray.shape and len(fake.calls) >= 2
    # The shoe, and of the window only what lies near it (the completion keeps the UNet's
    # pixels within near_px of the shoe's blob: at 80x60 a wide rim).
    mask = msg_to_image(probe.mask[0]) == 255
    assert (mask & frame.mask).sum() > 0.9 * frame.mask.sum()
    assert mask.sum() < 4 * frame.mask.sum() < fake_window_px(fake, frame)
    assert "object(s) above the table looked at again" in rig.node.log.last["zoom"]


def test_segmentation_drops_a_frame_whose_camera_info_does_not_fit(rig_of, frame, tmp_path):
    from ptpnet_ros.segmentation import SegmentationNode

    rig = rig_of(SegmentationNode, {"model_path": str(unet_checkpoint(tmp_path / "u.pt", 5.0)),
                                    "log_period_s": 0.0})
    probe = SegmentationProbe(rig)
    small = frame.camera.resized(40, 30)
    for pub, msg in zip(probe.pubs, (
            image_to_msg(frame.gray, "mono8", stamp(0), FRAME),
            image_to_msg(frame.depth_m, "32FC1", stamp(0), FRAME),
            camera_to_camera_info(small, FRAME, stamp(0))), strict=True):
        pub.publish(msg)
    rig.spin_until(lambda: "camera_info" in rig.node.log.last, "the camera_info log line")
    assert "camera_info is 30x40 but the images are 60x80" in rig.node.log.last["camera_info"]
    assert probe.mask == []
    # Negative depth on this public input (the ingest would have cleaned it): skipped.
    for pub, msg in zip(probe.pubs, (
            image_to_msg(frame.gray, "mono8", stamp(1), FRAME),
            image_to_msg(np.full_like(frame.depth_m, -5.0), "32FC1", stamp(1), FRAME),
            camera_to_camera_info(frame.camera, FRAME, stamp(1))), strict=True):
        pub.publish(msg)
    rig.spin_until(lambda: "frame" in rig.node.log.last, "the negative depth's log line")
    assert "depth image has negative values" in rig.node.log.last["frame"]
    probe.send(frame, 2)  # still serving
    rig.spin_until(lambda: len(probe.mask) == 1, "the next frame's mask")


def test_segmentation_refuses_a_missing_model(ros_context, tmp_path):
    from ptpnet_core.checkpoint import CheckpointError
    from ptpnet_ros.segmentation import SegmentationNode

    missing = tmp_path / "nothing.pt"
    with pytest.raises(CheckpointError, match=f"checkpoint {missing} does not exist"):
        SegmentationNode(context=ros_context,
                         parameter_overrides=as_overrides({"model_path": str(missing)}))
    with pytest.raises(ParameterError, match=r"parameter 'device' = 'tpu' is not allowed"):
        SegmentationNode(context=ros_context,
                         parameter_overrides=as_overrides({"device": "tpu"}))


# --- inference -------------------------------------------------------------------------------

def ptpnet_checkpoint(path, seed: int = 0):
    torch.manual_seed(seed)
    return save_checkpoint(path, PtPNet(SMALL_PTPNET), SMALL_PTPNET, 0, {})


class InferenceProbe:
    def __init__(self, rig) -> None:
        self.rig = rig
        self.pubs = [rig.publisher(Image, "/ptpnet/masked/gray"),
                     rig.publisher(Image, "/ptpnet/masked/depth"),
                     rig.publisher(CameraInfo, "/ptpnet/masked/camera_info"),
                     rig.publisher(Image, "/ptpnet/mask")]
        self.trajectories = rig.collect(PoseArray, "/ptpnet/trajectory", qos.LATCHED)
        self.markers = rig.collect(MarkerArray, "/ptpnet/trajectory_markers", qos.LATCHED)
        self.diagnostics = rig.collect(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        rig.wait_matched()

    def send(self, frame, k, mask=None) -> None:
        mask = frame.mask if mask is None else mask
        received = self.rig.node.sync.stats.received
        msgs = (image_to_msg(np.where(mask, frame.gray, 0).astype(np.uint8), "mono8", stamp(k),
                             FRAME),
                image_to_msg(np.where(mask, frame.depth_m, 0).astype(np.float32), "32FC1",
                             stamp(k), FRAME),
                camera_to_camera_info(frame.camera, FRAME, stamp(k)),
                image_to_msg(mask.astype(np.uint8) * 255, "mono8", stamp(k), FRAME))
        for pub, msg in zip(self.pubs, msgs, strict=True):
            pub.publish(msg)
        self.rig.spin_until(lambda: self.rig.node.sync.stats.received >= received + 4,
                            f"frame {k} to reach the node")


def test_inference_publishes_the_predictors_trajectory_with_the_image_stamp(rig_of, frame,
                                                                           tmp_path):
    from ptpnet_ros.inference import InferenceNode

    path = ptpnet_checkpoint(tmp_path / "ptpnet.pt", seed=5)
    rig = rig_of(InferenceNode, {"model_path": str(path), "diagnostics_period_s": 0.1})
    probe = InferenceProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(lambda: probe.trajectories and probe.markers, "the trajectory")
    msg = probe.trajectories[0]
    assert same_stamp(msg.header.stamp, stamp(0)) and msg.header.frame_id == FRAME
    assert len(msg.poses) == 9
    T = pose_array_to_matrices(msg)
    assert is_rotation(T[:, :3, :3], 1e-9).all()
    gray = np.where(frame.mask, frame.gray, 0).astype(np.uint8)
    depth = np.where(frame.mask, frame.depth_m, 0).astype(np.float32)
    predicted = TrajectoryPredictor.from_checkpoint(path).predict(gray, depth, frame.mask)
    # What is published is the prediction after the node's clearance refinement.
    expected = refine_trajectory(predicted, depth, frame.mask, frame.camera.K, load_hook(),
                                 rig.node.config.refine).trajectory
    np.testing.assert_allclose(T, expected, atol=1e-6)
    assert all(same_stamp(m.header.stamp, stamp(0)) for m in probe.markers[0].markers)
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in probe.markers[0].markers[0].points],
                               expected[:, :3, 3], atol=1e-6)

    def processed_status():
        for array in probe.diagnostics:
            values = {kv.key: kv.value for kv in array.status[0].values}
            if values.get("frames_processed") == "1":
                return array.status[0], values
        return None

    rig.spin_until(lambda: processed_status() is not None, "diagnostics after one frame")
    status, values = processed_status()
    assert status.name == "inference: trajectory" and status.level == DiagnosticStatus.OK
    assert values["frames_received"] == "1" and values["frames_replaced"] == "0"
    assert float(values["latency_last_ms"]) > 0


class FixedPredictor:
    """Stands in for the network: always the same trajectory."""

    def __init__(self, T) -> None:
        self.T = T

    def predict(self, gray, depth, mask, K=None):
        return self.T.copy()


def through_the_shoe(frame):
    """A trajectory whose approach runs along the visible shoe surface 2 mm in front of it
    (the hook 2 mm deep), then to a goal 5 cm in front of the shoe and a lift 0.2 m up the
    image: the refinement must move it."""
    from ptpnet_core.refine import visible_points

    points = visible_points(frame.depth_m, frame.mask, frame.camera.K, 10**6)
    left, right = points[np.argmin(points[:, 0])], points[np.argmax(points[:, 0])]
    # E's finger along the camera's x, the shaft up the image (camera -y).
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    path = [left + s * (right - left) for s in np.linspace(0.2, 0.8, 7)]
    centre = points.mean(axis=0)
    toward_camera, up = np.array([0.0, 0.0, -1.0]), np.array([0.0, -1.0, 0.0])
    path = [p + 0.002 * toward_camera for p in path]
    goal = centre + (0.05 + centre[2] - points[:, 2].min()) * toward_camera
    return np.stack([make_transform(R, p) for p in [*path, goal, goal + 0.2 * up]])


def test_inference_refines_the_approach_off_the_visible_shoe_unless_disabled(rig_of, frame,
                                                                             tmp_path):
    from ptpnet_ros.inference import InferenceNode

    T = through_the_shoe(frame)
    depth = np.where(frame.mask, frame.depth_m, 0).astype(np.float32)
    expected = refine_trajectory(T, depth, frame.mask, frame.camera.K, load_hook(),
                                 RefineConfig())
    assert expected.applied and expected.intrusion_before_m > 0.003
    for enabled in (True, False):
        rig = rig_of(InferenceNode, {"model_path": str(ptpnet_checkpoint(tmp_path / "p.pt")),
                                     "refine.enabled": enabled, "log_period_s": 0.0,
                                     # It stays 4 mm short, 1 mm inside the shoe: published
                                     # only without the rejection (tested below).
                                     "refine.reject": False})
        rig.node.predictor = FixedPredictor(T)
        probe = InferenceProbe(rig)
        probe.send(frame, 0)
        rig.spin_until(lambda probe=probe: probe.trajectories, "the trajectory")
        published = pose_array_to_matrices(probe.trajectories[0])
        if enabled:
            np.testing.assert_allclose(published, expected.trajectory, atol=1e-6)
            assert rig.node.stats.refined == 1
            assert "approach moved up to" in rig.node.log.last["refined"]
        else:
            np.testing.assert_allclose(published, T, atol=1e-6)
            assert rig.node.stats.refined == 0
        rig.close()


def test_inference_publishes_no_trajectory_whose_approach_stays_inside_the_shoe(rig_of,
                                                                               frame, tmp_path):
    """An approach the refinement cannot get out of the visible surface (here it may move
    0.5 mm) is not published: the node says why on /ptpnet/trajectory_rejected, counts it,
    and publishes the next frame's trajectory as usual. With ``refine.reject`` off the same
    trajectory goes out."""
    from ptpnet_ros.inference import InferenceNode

    T = through_the_shoe(frame)
    params = {"model_path": str(ptpnet_checkpoint(tmp_path / "p.pt")), "log_period_s": 0.0,
              "refine.max_shift_m": 0.0005, "refine.max_goal_shift_m": 0.0005}
    rig = rig_of(InferenceNode, params)
    rig.node.predictor = FixedPredictor(T)
    probe = InferenceProbe(rig)
    rejected = rig.collect(DiagnosticStatus, "/ptpnet/trajectory_rejected", qos.DIAGNOSTICS)
    rig.wait_matched()
    probe.send(frame, 0)
    rig.spin_until(lambda: rejected, "the rejection")
    values = {kv.key: kv.value for kv in rejected[0].values}
    assert values["stamp"] == f"{stamp(0).sec}.{stamp(0).nanosec:09d}"
    assert float(values["penetration_mm"]) > 0
    assert "inside the shoe surface the camera sees" in rejected[0].message
    assert rejected[0].level == DiagnosticStatus.WARN
    assert rig.node.stats.rejected == 1 and "not executed" in rig.node.log.last["rejected"]
    # A clear approach in the next frame is published: the node keeps serving.
    clear = T.copy()
    clear[:, 2, 3] -= 0.1  # 10 cm toward the camera, off the shoe
    rig.node.predictor = FixedPredictor(clear)
    probe.send(frame, 1)
    rig.spin_until(lambda: probe.trajectories, "the next frame's trajectory")
    assert same_stamp(probe.trajectories[0].header.stamp, stamp(1))
    assert len(rejected) == 1
    rig.close()

    rig = rig_of(InferenceNode, {**params, "refine.reject": False})
    rig.node.predictor = FixedPredictor(T)
    probe = InferenceProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(lambda: probe.trajectories, "the trajectory without the check")
    assert rig.node.stats.rejected == 0
    rig.close()


def test_inference_publishes_a_training_route_where_the_prediction_is_rejected(rig_of, frame,
                                                                              tmp_path):
    """With a route library beside the model, a rejected prediction (as above) is replaced by
    the nearest training route, at the predicted goal, that clears the visible shoe: that is
    published, logged and counted; nothing goes to /ptpnet/trajectory_rejected."""
    from ptpnet_core.routes import ROUTES_FILE, RouteLibrary
    from ptpnet_ros.inference import InferenceNode

    T = through_the_shoe(frame)
    clear = T.copy()
    clear[:-2, 2, 3] -= 0.1  # the same goal; the approach 10 cm toward the camera
    model = ptpnet_checkpoint(tmp_path / "p.pt")
    RouteLibrary.from_trajectories(["sneaker_007"], ["sneaker"], clear[None]).save(
        tmp_path / ROUTES_FILE)

    def send_with(**params):
        rig = rig_of(InferenceNode, {"model_path": str(model), "log_period_s": 0.0,
                                     "refine.max_shift_m": 0.0005,
                                     "refine.max_goal_shift_m": 0.0005, **params})
        rig.node.predictor = FixedPredictor(T)
        probe = InferenceProbe(rig)
        rejected = rig.collect(DiagnosticStatus, "/ptpnet/trajectory_rejected",
                               qos.DIAGNOSTICS)
        rig.wait_matched()
        probe.send(frame, 0)
        return rig, probe, rejected

    rig, probe, rejected = send_with()
    rig.spin_until(lambda: probe.trajectories, "the rerouted trajectory")
    np.testing.assert_allclose(pose_array_to_matrices(probe.trajectories[0]), clear, atol=1e-6)
    assert same_stamp(probe.trajectories[0].header.stamp, stamp(0))
    assert rig.node.stats.rerouted == 1 and rig.node.stats.rejected == 0
    assert "training route of sneaker_007" in rig.node.log.last["rerouted"]
    assert not rejected
    rig.close()
    # With refine.fallback_routes 0 the same frame is rejected.
    rig, probe, rejected = send_with(**{"refine.fallback_routes": 0})
    rig.spin_until(lambda: rejected, "the rejection")
    assert rig.node.stats.rerouted == 0 and rig.node.stats.rejected == 1
    rig.close()


def test_inference_reports_an_empty_mask_and_carries_on(rig_of, frame, tmp_path):
    from ptpnet_ros.inference import InferenceNode

    rig = rig_of(InferenceNode, {"model_path": str(ptpnet_checkpoint(tmp_path / "p.pt")),
                                 "log_period_s": 0.0})
    probe = InferenceProbe(rig)
    probe.send(frame, 0, mask=np.zeros_like(frame.mask))
    rig.spin_until(lambda: rig.node.stats.errors == 1, "the empty-mask error")
    assert "mask is empty" in rig.node.log.last["InferenceError"]
    probe.send(frame, 1)
    rig.spin_until(lambda: len(probe.trajectories) == 1, "a trajectory after the bad frame")
    assert same_stamp(probe.trajectories[0].header.stamp, stamp(1))


class GatedPredictor:
    """Wraps a predictor: the first call blocks until ``release``; records every call."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.entered = threading.Event()
        self.gate = threading.Event()
        self.calls = 0

    def predict(self, gray, depth, mask, K=None):
        self.calls += 1
        if self.calls == 1:
            self.entered.set()
            assert self.gate.wait(TIMEOUT_S), "the test never released the gate"
        return self.inner.predict(gray, depth, mask, K)


def test_inference_never_builds_a_backlog(rig_of, frame, tmp_path):
    from ptpnet_ros.inference import InferenceNode

    rig = rig_of(InferenceNode, {"model_path": str(ptpnet_checkpoint(tmp_path / "p.pt"))})
    node = rig.node
    gated = GatedPredictor(node.predictor)
    node.predictor = gated
    probe = InferenceProbe(rig)
    probe.send(frame, 0)
    rig.spin_until(gated.entered.is_set, "the network to start on frame 0")
    # Nine frames while the network is busy: each replaces the one waiting before it.
    for k in range(1, 10):
        probe.send(frame, k)
    assert node.mailbox.replaced == 8 and node.stats.received == 10
    gated.gate.set()
    rig.spin_until(lambda: len(probe.trajectories) == 2, "frame 0 and the newest frame")
    rig.spin_until(lambda: node.stats.processed == 2, "the worker to finish")
    assert [stamp_to_ns(t.header.stamp) for t in probe.trajectories] == [
        stamp_to_ns(stamp(0)), stamp_to_ns(stamp(9))]
    assert gated.calls == 2 and node.mailbox.take(timeout_s=0.0) is None


# --- camera_to_robot -------------------------------------------------------------------------

def test_camera_to_robot_applies_the_calibration(rig_of, tmp_path):
    from ptpnet_core.se3 import matrix_to_quaternion
    from ptpnet_ros.camera_to_robot import CameraToRobotNode, to_base

    rng = np.random.default_rng(8)
    R = sample_uniform_rotations(rng, 1)[0]
    w, x, y, z = matrix_to_quaternion(R).tolist()
    calibration = tmp_path / "calibration.yaml"
    calibration.write_text(
        "parent_frame: base_link\nchild_frame: camera_color_optical_frame\nT_base_camera:\n"
        f"  translation: [0.1, -0.4, 0.6]\n  rotation_xyzw: [{x!r}, {y!r}, {z!r}, {w!r}]\n")
    T_base_camera = make_transform(R, [0.1, -0.4, 0.6])
    np.testing.assert_allclose(load_calibration(calibration), T_base_camera, atol=1e-12)
    rig = rig_of(CameraToRobotNode, {"calibration_path": str(calibration), "log_period_s": 0.0})
    drops = rig.collect(DiagnosticStatus, frame_drops.TOPIC, qos.DIAGNOSTICS)
    node = rig.node
    pub = rig.publisher(PoseArray, "/ptpnet/trajectory", qos.LATCHED)
    out = rig.collect(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    rig.wait_matched()

    T_camera_E = make_transform(sample_uniform_rotations(rng, 9), rng.uniform(-0.5, 0.5, (9, 3)))
    pub.publish(matrices_to_pose_array(T_camera_E, FRAME, stamp(0)))
    rig.spin_until(lambda: len(out) == 1, "the robot-frame trajectory")
    assert out[0].header.frame_id == "base_link" and same_stamp(out[0].header.stamp, stamp(0))
    reference = np.stack([T_base_camera @ T for T in T_camera_E])
    np.testing.assert_allclose(pose_array_to_matrices(out[0]), reference, atol=1e-9)

    bad = matrices_to_pose_array(T_camera_E, FRAME, stamp(1))
    bad.poses[4].position.y = float("nan")
    pub.publish(bad)
    rig.spin_until(lambda: node.log.counts["pose"] == 1, "the NaN trajectory to be dropped")
    assert node.log.last["pose"].startswith("trajectory dropped: pose 4 holds NaN or inf")
    rig.spin_until(lambda: drops, "the frame_dropped status")
    dropped = ms.status_values(drops[0])
    assert dropped["stamp"] == ms.stamp_key(stamp(1)) and dropped["node"] == "camera_to_robot"
    assert dropped["reason"].startswith("trajectory dropped: pose 4 holds NaN or inf")
    pub.publish(matrices_to_pose_array(T_camera_E, "base_link", stamp(2)))
    rig.spin_until(lambda: node.log.counts["frame"] == 1, "the wrong-frame trajectory")
    assert "in frame 'base_link', expected 'camera_color_optical_frame'" in node.log.last["frame"]
    # Finite in the camera frame, beyond float range in base_link: dropped, not a dead node.
    huge = T_camera_E.copy()
    huge[:, :3, 3] = np.sign(R[0]) * 1.7e308
    with np.errstate(over="ignore"):
        assert not np.isfinite(to_base(T_base_camera, huge)).all()
    pub.publish(matrices_to_pose_array(huge, FRAME, stamp(2)))
    rig.spin_until(lambda: node.log.counts["pose"] == 2, "the overflowing trajectory")
    assert "overflow when moved into 'base_link'" in node.log.last["pose"]
    pub.publish(matrices_to_pose_array(T_camera_E[:3], FRAME, stamp(3)))
    rig.spin_until(lambda: len(out) == 2, "a good trajectory after the bad ones")
    assert same_stamp(out[1].header.stamp, stamp(3)) and node.published == 2

    # Latched: a subscriber that joins now still gets the last trajectory.
    late = rig.collect(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    rig.spin_until(lambda: len(late) == 1, "the latched trajectory for a late joiner")
    assert same_stamp(late[0].header.stamp, stamp(3))


def test_camera_to_robot_refuses_a_bad_calibration(ros_context, tmp_path):
    from ptpnet_ros.camera_to_robot import CameraToRobotNode

    path = tmp_path / "calibration.yaml"
    path.write_text("T_base_camera:\n  translation: [0, 0, 0]\n  rotation_xyzw: [0, 0, 0, 2]\n")
    with pytest.raises(ConfigError, match=r"must be a unit quaternion"):
        CameraToRobotNode(context=ros_context,
                          parameter_overrides=as_overrides({"calibration_path": str(path)}))


# --- sim_camera ------------------------------------------------------------------------------

SIM = {"image_scale": 0.125, "fps": 30.0, "shoes": ("pump_003", "sneaker_100", "no_such_shoe"),
       "seed": 5}


def test_sim_camera_publishes_what_realsense_publishes_and_resets(rig_of):
    from ptpnet_ros.sim_camera import SimCameraNode, draw_placement

    rig = rig_of(SimCameraNode, SIM)
    node = rig.node
    assert node.shoes == ["pump_003", "sneaker_100"]
    colour = rig.collect(Image, "/camera/camera/color/image_raw")
    depth = rig.collect(Image, "/camera/camera/aligned_depth_to_color/image_raw")
    info = rig.collect(CameraInfo, "/camera/camera/color/camera_info")
    scenes = rig.collect(String, "/sim/scene", qos.LATCHED)
    client = rig.probe.create_client(Trigger, "/sim_camera/reset")
    rig.wait_matched()
    rig.spin_until(lambda: min(len(colour), len(depth), len(info)) >= 3 and scenes,
                   "three frames and the scene")
    stamps = [{stamp_to_ns(m.header.stamp) for m in msgs} for msgs in (colour, depth, info)]
    common = stamps[0] & stamps[1] & stamps[2]
    assert len(common) >= 2, "the three topics of one frame share its stamp"
    camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml").resized(80, 60)
    for c, d, i in zip(colour, depth, info, strict=False):
        assert c.encoding == "rgb8" and d.encoding == "16UC1"
        assert c.header.frame_id == d.header.frame_id == i.header.frame_id == FRAME
        assert (c.height, c.width, d.height, d.width, i.height, i.width) == (60, 80) * 3
        assert i.distortion_model == "plumb_bob" and list(i.d) == [0.0] * 5
        np.testing.assert_allclose(np.reshape(i.k, (3, 3)), camera.K)
        np.testing.assert_allclose(np.reshape(i.p, (3, 4))[:, :3], camera.K)
        raw = msg_to_image(d)
        assert (raw > 0).mean() > 0.5 and 300 < np.median(raw[raw > 0]) < 1500  # millimetres
    # The scene is rendered once; the depth noise still differs from frame to frame.
    first, second = (msg_to_image(d).astype(np.int32) for d in depth[:2])
    assert (first != second).mean() > 0.05
    scene = json.loads(scenes[-1].data)
    box_x, box_y = node.config.workspace_x, node.config.workspace_y
    name, T_W_shoe = draw_placement(np.random.default_rng([5, 0]), node.shoes, box_x, box_y)
    assert (scene["shoe"], scene["seed"], scene["scene_index"]) == (name, 5, 0)
    np.testing.assert_allclose(scene["T_W_shoe"], T_W_shoe)
    np.testing.assert_allclose(scene["T_base_camera"], load_calibration())
    assert box_x[0] <= T_W_shoe[0, 3] <= box_x[1] and box_y[0] <= T_W_shoe[1, 3] <= box_y[1]

    rig.spin_until(lambda: client.service_is_ready(), "the reset service")
    future = client.call_async(Trigger.Request())
    rig.spin_until(future.done, "the reset response")
    response = future.result()
    assert response.success, response.message
    answered = json.loads(response.message)
    assert answered["scene_index"] == 1
    assert answered["family"] == resolve_shoe(answered["shoe"]).family
    rig.spin_until(lambda: json.loads(scenes[-1].data)["scene_index"] == 1, "the new scene")
    new = json.loads(scenes[-1].data)
    _, T_W_shoe_1 = draw_placement(np.random.default_rng([5, 1]), node.shoes, box_x, box_y)
    np.testing.assert_allclose(new["T_W_shoe"], T_W_shoe_1)
    assert not np.allclose(new["T_W_shoe"], scene["T_W_shoe"])


def test_sim_camera_places_shoes_where_the_arm_can_start_the_pick():
    """The default workspace is the cell's layout: the expert's start pose (behind the heel,
    above it) of a placed shoe must be within the arm's reach, or no trajectory can pick it.
    With the old 0.65 m far edge, 13 % of the placements could not."""
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.expert import load_expert_config, start_pose
    from ptpnet_core.kinematics import RobotModel
    from ptpnet_core.paths import config_dir
    from ptpnet_ros.params import load_params_file
    from ptpnet_ros.sim_camera import SimCameraConfig, draw_placement

    config = SimCameraConfig()
    shipped = load_params_file(config_dir() / "sim_camera.yaml", "sim_camera")
    assert tuple(shipped["workspace_x"]) == config.workspace_x
    assert tuple(shipped["workspace_y"]) == config.workspace_y
    planner = load_expert_config()
    robot = RobotModel.from_config()
    names = [n for n in config.shoes if "_" in n and n.split("_")[-1].isdigit()]
    starts = {name: start_pose(resolve_shoe(name), planner) for name in names}
    rng = np.random.default_rng(3)
    unreachable = 0
    n = 150
    for _ in range(n):
        name, T_W_shoe = draw_placement(rng, names, config.workspace_x, config.workspace_y)
        unreachable += not robot._solve_first(T_W_shoe @ starts[name], robot.home).success
    assert unreachable / n <= 0.03, f"{unreachable} of {n} placements out of the arm's reach"


@pytest.mark.parametrize("pool", [0, 2])
def test_sim_camera_noise_is_fresh_or_cycles_its_pool(ros_context, pool):
    from ptpnet_ros.sim_camera import SimCameraNode

    node = SimCameraNode(context=ros_context,
                         parameter_overrides=as_overrides({**SIM, "noise_pool": pool}))
    try:
        sent = []
        node.pub_depth.publish = lambda msg: sent.append(msg_to_image(msg).copy())
        for _ in range(4):
            node._on_timer()
        assert node.frames == 4
        if pool == 0:
            assert all((a != b).any() for a, b in itertools.pairwise(sent))
        else:
            np.testing.assert_array_equal(sent[0], sent[2])
            assert (sent[0] != sent[1]).any()
    finally:
        node.destroy_node()


def test_sim_camera_feeds_rgbd_ingest(ros_context):
    """The two nodes on one executor: every ingested frame carries a stamp the camera sent."""
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode
    from ptpnet_ros.sim_camera import SimCameraNode

    camera = SimCameraNode(context=ros_context, parameter_overrides=as_overrides(SIM))
    rig = Rig(ros_context, camera)
    ingest = RgbdIngestNode(context=ros_context)
    rig.executor.add_node(ingest)
    try:
        colour = rig.collect(Image, "/camera/camera/color/image_raw")
        gray = rig.collect(Image, "/ptpnet/rgbd/gray")
        depth = rig.collect(Image, "/ptpnet/rgbd/depth")
        rig.spin_until(lambda: len(gray) >= 3 and len(depth) >= 3, "three ingested frames")
        sent = {stamp_to_ns(m.header.stamp) for m in colour}
        assert {stamp_to_ns(m.header.stamp) for m in gray} <= sent
        assert msg_to_image(depth[0]).dtype == np.float32
        assert 0.3 < float(np.median(msg_to_image(depth[0])[msg_to_image(depth[0]) > 0])) < 1.5
    finally:
        ingest.destroy_node()
        rig.close()


def test_sim_camera_refuses_bad_parameters(ros_context):
    from ptpnet_ros.sim_camera import SimCameraNode

    for overrides, pattern in [
        ({"shoes": ("nothing_here",)}, r"none of the shoes \['nothing_here'\] is available"),
        ({"workspace_x": (0.6, 0.3)}, r"workspace_x must be \[low, high\] with low <= high"),
        ({"fps": 0.0}, r"parameter 'fps' = 0.0 is out of range"),
    ]:
        with pytest.raises(ConfigError, match=pattern):
            SimCameraNode(context=ros_context, parameter_overrides=as_overrides(overrides))


# --- main() in a process ---------------------------------------------------------------------

def _node_process(module: str, ros_domain_id: int, *ros_args: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    return subprocess.Popen([sys.executable, "-m", module, "--ros-args", *ros_args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_main_refuses_bad_parameters_with_exit_status_1(ros_domain_id):
    proc = _node_process("ptpnet_ros.rgbd_ingest", ros_domain_id, "-p", "depth_scale:=0.0")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, out + err
    assert "refusing to start: parameter 'depth_scale' = 0.0 is out of range" in out + err
    assert "Traceback" not in out + err


def test_main_exits_cleanly_on_ctrl_c(ros_context, ros_domain_id):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    proc = _node_process("ptpnet_ros.camera_to_robot", ros_domain_id)
    watcher = rclpy.create_node("watcher", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(watcher)
    try:
        deadline = time.monotonic() + 60
        while "camera_to_robot" not in watcher.get_node_names():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "camera_to_robot never appeared in the graph"
            executor.spin_once(timeout_sec=0.1)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown(timeout_sec=1.0)
        watcher.destroy_node()
    assert proc.returncode == 0, out + err
    assert "Traceback" not in out + err
