"""``rgbd_ingest``: RealSense colour + aligned depth + camera info in, one checked, time-paired
grayscale / depth-in-metres / camera-info triple out, all three with the colour image's stamp.

In:  ``/camera/camera/color/image_raw`` (rgb8/bgr8),
     ``/camera/camera/aligned_depth_to_color/image_raw`` (16UC1 raw units × ``depth_scale``, or
     32FC1 metres), ``/camera/camera/color/camera_info``.
Out: ``/ptpnet/rgbd/gray`` (mono8), ``/ptpnet/rgbd/depth`` (32FC1 metres, 0 = no reading),
     ``/ptpnet/rgbd/camera_info``.

A frame that cannot be used (wrong encoding, sizes that differ, depth not aligned to colour,
camera info that is no pinhole, depth with no reading at all, a partner that never came) is
dropped with a throttled log line naming the reason; the node keeps serving. NaN/inf depth
readings become 0 ("no reading") and are counted in a throttled warning.

Flow control (``max_in_flight``, beyond the paper). A 30 Hz camera gives the perception chain
more frames than two CPU cores can segment and infer. Forwarded all, each stage stays busy, a
new frame waits for the one before it, and ``segmentation`` and ``inference`` compete for the
cores: each takes twice as long as alone. So at most ``max_in_flight`` forwarded frames are
awaiting their result. A frame's result is its trajectory on ``/ptpnet/trajectory``, its
empty ``/ptpnet/mask`` (no shoe: no trajectory comes), or its rejection on
``/ptpnet/trajectory_rejected`` (the inference node publishes no trajectory whose approach stays
inside the visible shoe). A frame that finds the limit reached waits,
and a newer one replaces it. Once a result comes back, the waiting frame goes out, if it has
waited at most ``max_wait_s``; an older one is dropped (``frames_stale``) and the next camera
frame goes out the moment it comes. A chain that takes 40–50 ms a frame behind a camera whose
frames are 33 ms apart would otherwise spend each turn on a frame already up to 33 ms old: in
a simulation of that chain a 10 ms limit took the median image → trajectory latency from 61 to
47 ms and the median age of the newest trajectory at a random instant from 80 to 72 ms, for
20 trajectories a second instead of 25. A frame
without a result after ``in_flight_timeout_s`` stops counting: it was dropped downstream. The
gate only acts while both topics have a publisher. Ingest alone, or ingest with segmentation
alone, forwards every frame. ``max_in_flight:=0`` forwards every frame always: the throughput
of the chain for its latency.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_ros import frame_drops, qos
from ptpnet_ros import motion_status as ms
from ptpnet_ros.conversions import (
    ConversionError,
    camera_info_to_camera,
    copy_stamp,
    restamp_camera_info,
    stamp_to_ns,
)
from ptpnet_ros.image_conversion import (
    ImageConversionError,
    depth_to_metres,
    image_to_msg,
    msg_to_image,
    to_gray,
)
from ptpnet_ros.log_throttle import ThrottledLog
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node
from ptpnet_ros.sync import ApproximateTimeSync, SyncConfig, SyncResult

NODE_NAME = "rgbd_ingest"
COLOUR_ENCODINGS = ("rgb8", "bgr8")
DEPTH_ENCODINGS = ("16UC1", "32FC1")
STREAMS = ("color", "depth", "camera_info")


@dataclass(frozen=True)
class IngestConfig:
    """Parameters of ``rgbd_ingest`` (defaults in ``config/rgbd_ingest.yaml``).

    :raises ConfigError: naming the field.
    """

    depth_scale: float = field(default=0.001, metadata={
        "description": "metres per raw unit of a 16UC1 depth image (D400: 0.001); 32FC1 depth "
                       "is metres already",
        "range": (1e-6, 1.0)})
    log_period_s: float = field(default=2.0, metadata={
        "description": "shortest time between two log lines about one kind of dropped frame, "
                       "seconds",
        "range": (0.0, 3600.0)})
    max_in_flight: int = field(default=1, metadata={
        "description": "forwarded frames awaiting their result (a trajectory, or an empty "
                       "mask) at most; a frame beyond waits, the newest replacing it (see the "
                       "module docstring). 0: forward every frame",
        "range": (0, 100)})
    in_flight_timeout_s: float = field(default=0.5, metadata={
        "description": "a forwarded frame without a result after this long stops counting as "
                       "in flight, seconds",
        "range": (0.01, 60.0)})
    max_wait_s: float = field(default=0.01, metadata={
        "description": "a frame that has waited longer than this for a free slot is dropped "
                       "when the slot frees, and the next camera frame goes instead, seconds "
                       "(camera frames are 33 ms apart at 30 Hz; 1.0: always send the waiting "
                       "frame)",
        "range": (0.0, 1.0)})
    sync: SyncConfig = field(default_factory=SyncConfig)

    def __post_init__(self) -> None:
        if not 1e-6 <= self.depth_scale <= 1.0:
            raise ConfigError(f"depth_scale must be in [1e-6, 1] metres per unit, got "
                              f"{self.depth_scale!r}")
        if not 0.0 <= self.log_period_s <= 3600.0:
            raise ConfigError(f"log_period_s must be in [0, 3600] s, got {self.log_period_s!r}")


class FrameError(PtpnetError, ValueError):
    """One RGB-D frame cannot be used; ``reason`` is a short key for counting and throttling."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class IngestedFrame:
    """One checked frame.

    :param gray: (H, W) uint8 grayscale of the colour image.
    :param depth_m: (H, W) float32 metres aligned to it, 0 = no reading.
    :param camera: the intrinsics from camera info.
    :param non_finite: depth pixels that were NaN/inf and became 0.
    """

    gray: np.ndarray
    depth_m: np.ndarray
    camera: PinholeCamera
    non_finite: int


def ingest_frame(color: Image, depth: Image, info: CameraInfo,
                 depth_scale: float) -> IngestedFrame:
    """Check and convert one colour/depth/camera-info triple.

    :raises FrameError: with ``reason`` ``encoding``, ``malformed``, ``frame_id``, ``size``,
        ``camera_info`` or ``empty_depth`` and a message naming the values.
    """
    try:
        rgb = msg_to_image(color, COLOUR_ENCODINGS)
    except ImageConversionError as exc:
        reason = "encoding" if color.encoding not in COLOUR_ENCODINGS else "malformed"
        raise FrameError(reason, f"colour image rejected: {exc}") from None
    try:
        raw = msg_to_image(depth, DEPTH_ENCODINGS)
    except ImageConversionError as exc:
        reason = "encoding" if depth.encoding not in DEPTH_ENCODINGS else "malformed"
        raise FrameError(reason, f"depth image rejected: {exc}") from None
    frame = color.header.frame_id
    if depth.header.frame_id != frame:
        raise FrameError("frame_id", f"depth is in frame '{depth.header.frame_id}' but colour "
                                     f"in '{frame}': depth must be aligned to colour "
                                     "(realsense2_camera: align_depth.enable:=true)")
    if raw.shape[:2] != rgb.shape[:2]:
        raise FrameError("size", f"depth image is {raw.shape[0]}x{raw.shape[1]} but colour "
                                 f"{rgb.shape[0]}x{rgb.shape[1]} (rows x columns); aligned "
                                 "depth has the colour image's size")
    try:
        camera = camera_info_to_camera(info)
    except ConversionError as exc:
        raise FrameError("camera_info", str(exc)) from None
    if (camera.height, camera.width) != rgb.shape[:2]:
        raise FrameError("size", f"camera_info is {camera.height}x{camera.width} but the "
                                 f"images are {rgb.shape[0]}x{rgb.shape[1]} (rows x columns)")
    non_finite = int(np.count_nonzero(~np.isfinite(raw))) if raw.dtype.kind == "f" else 0
    depth_m = depth_to_metres(raw, depth.encoding, depth_scale)
    if not depth_m.any():
        raise FrameError("empty_depth", f"depth image {depth.encoding} has no valid reading "
                                        "(all zero, NaN or inf)")
    return IngestedFrame(gray=to_gray(rgb, color.encoding), depth_m=depth_m, camera=camera,
                         non_finite=non_finite)


class RgbdIngestNode(Node):
    """See the module docstring. ``**kwargs`` go to ``rclpy.node.Node`` (context, overrides)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config: IngestConfig = declare_config(self, IngestConfig)
        self.sync = ApproximateTimeSync(STREAMS, self.config.sync)
        self.log = ThrottledLog(self.get_logger(), self.config.log_period_s)
        self.drops = frame_drops.FrameDrops(self, self.log)
        self.frames_out = 0
        self.pub_gray = qos.create_publisher(self, Image, "ptpnet/rgbd/gray", qos.IMAGE)
        self.pub_depth = qos.create_publisher(self, Image, "ptpnet/rgbd/depth", qos.IMAGE)
        self.pub_info = qos.create_publisher(self, CameraInfo, "ptpnet/rgbd/camera_info",
                                             qos.IMAGE)
        # All three subscriptions are in the node's default mutually exclusive callback group,
        # so the synchroniser (not thread-safe) is only ever entered by one callback at a time.
        # Reliable like realsense2_camera, turning best effort if a sensor-data camera appears.
        self.subs = [
            qos.CameraSubscription(self, Image, "camera/camera/color/image_raw",
                                   lambda m: self._on_message("color", m)),
            qos.CameraSubscription(self, Image, "camera/camera/aligned_depth_to_color/image_raw",
                                   lambda m: self._on_message("depth", m)),
            qos.CameraSubscription(self, CameraInfo, "camera/camera/color/camera_info",
                                   lambda m: self._on_message("camera_info", m)),
        ]
        # Flow control: forwarded frames awaiting a result (stamp ns -> monotonic send time),
        # the frame waiting for a free slot, and the results heard.
        self.in_flight: dict[int, float] = {}
        self.waiting: dict | None = None
        self.waiting_since = 0.0
        self.frames_replaced = 0
        self.frames_stale = 0
        self.frames_timed_out = 0
        self._gate_checked = -np.inf
        self._gate_open = False
        self.result_subs = []
        if self.config.max_in_flight:
            self.result_subs = [
                qos.create_subscription(self, PoseArray, "ptpnet/trajectory",
                                        self._on_trajectory, qos.LATCHED),
                qos.create_subscription(self, Image, "ptpnet/mask", self._on_mask, qos.IMAGE),
            ]
            # A result too, but not needed for the gate to act (an inference node that never
            # rejects need not publish it).
            self.rejection_sub = qos.create_subscription(
                self, DiagnosticStatus, "ptpnet/trajectory_rejected", self._on_rejected,
                qos.DIAGNOSTICS)
            # A frame dropped downstream frees its slot now, not at in_flight_timeout_s.
            self.drop_sub = qos.create_subscription(
                self, DiagnosticStatus, frame_drops.TOPIC, self._on_rejected, qos.DIAGNOSTICS)
        flow = (f"at most {self.config.max_in_flight} frame(s) in flight" if
                self.config.max_in_flight else "every frame forwarded")
        self.get_logger().info(
            f"pairing colour, depth and camera info within {self.config.sync.slop_s * 1e3:.1f} "
            f"ms; depth scale {self.config.depth_scale} m/unit; {flow}")

    def _on_message(self, stream: str, msg: Image | CameraInfo) -> None:
        result = self.sync.add(stream, stamp_to_ns(msg.header.stamp), msg)
        if result.jumped_back_ns:
            self.log.report("jump_back", result.describe_jump())
        self._log_dropped(result)
        if result.group is not None:
            self._offer(result.group)

    # -- flow control -------------------------------------------------------------------------

    def _gated(self) -> bool:
        """Whether the flow control acts: it is on and both result topics have a publisher
        (looked up at most once a second)."""
        if not self.config.max_in_flight:
            return False
        now = time.monotonic()
        if now - self._gate_checked >= 1.0:
            self._gate_checked = now
            self._gate_open = all(self.count_publishers(sub.topic_name) > 0
                                  for sub in self.result_subs)
        return self._gate_open

    def _offer(self, group: dict) -> None:
        """Forward a synchronised frame now, or keep it as the waiting frame."""
        if not self._gated():
            self._publish(group)
            return
        self._expire()
        if len(self.in_flight) < self.config.max_in_flight:
            if self.waiting is not None:
                # An older frame still waits (its slot freed by a timeout, not by a result):
                # this one replaces it, or it would go out after it, out of order.
                self.frames_replaced += 1
                self.waiting = None
            self._forward(group)
            return
        if self.waiting is not None:
            self.frames_replaced += 1
        self.waiting, self.waiting_since = group, time.monotonic()

    def _forward(self, group: dict) -> None:
        if self._publish(group):
            self.in_flight[stamp_to_ns(group["color"].header.stamp)] = time.monotonic()

    def _expire(self) -> None:
        now = time.monotonic()
        timeout = self.config.in_flight_timeout_s
        for stamp_ns, sent in list(self.in_flight.items()):
            if now - sent > timeout:
                del self.in_flight[stamp_ns]
                self.frames_timed_out += 1
                self.log.report("no_result", f"no trajectory or empty mask came back for the "
                                             f"frame stamped {stamp_ns} within {timeout:g} s: "
                                             "segmentation or inference dropped it; the next "
                                             "frame goes out", level="info")

    def _done(self, stamp_ns: int) -> None:
        """A forwarded frame's result came back: the waiting frame may go."""
        if self.in_flight.pop(stamp_ns, None) is None:
            return
        self._expire()
        if self.waiting is not None and len(self.in_flight) < self.config.max_in_flight:
            group, self.waiting = self.waiting, None
            waited = time.monotonic() - self.waiting_since
            if waited <= self.config.max_wait_s:
                self._forward(group)
                return
            self.frames_stale += 1
            self.log.report("stale", f"a frame that waited {waited * 1e3:.0f} ms for a free "
                                     f"slot was dropped (max_wait_s {self.config.max_wait_s:g}); "
                                     "the next frame goes out", level="info")

    def _on_trajectory(self, msg: PoseArray) -> None:
        self._done(stamp_to_ns(msg.header.stamp))

    def _on_rejected(self, msg: DiagnosticStatus) -> None:
        stamp_ns = ms.stamp_key_to_ns(ms.status_values(msg).get("stamp", ""))
        if stamp_ns >= 0:
            self._done(stamp_ns)

    def _on_mask(self, msg: Image) -> None:
        stamp_ns = stamp_to_ns(msg.header.stamp)
        if stamp_ns not in self.in_flight:
            return
        try:
            mask = msg_to_image(msg, ("mono8",))
        except ImageConversionError:
            return  # not ours to judge: the frame's slot frees at the timeout
        # A non-empty mask's frame goes on to inference; only an empty one ends there.
        if not mask.any():
            self._done(stamp_ns)

    def _log_dropped(self, result: SyncResult) -> None:
        for d in result.dropped:
            # The colour image is the frame; its partners' drops follow from it.
            if d.stream == "color" or d.reason in ("late", "duplicate"):
                self.log.report(f"sync_{d.reason}", f"frame dropped: {d.describe()}",
                                level=d.level)

    def _publish(self, group: dict) -> bool:
        """Check, convert and publish one frame; False when it was dropped."""
        color, depth, info = group["color"], group["depth"], group["camera_info"]
        try:
            frame = ingest_frame(color, depth, info, self.config.depth_scale)
        except FrameError as exc:
            self.drops.report(color.header.stamp, exc.reason, f"frame dropped: {exc}")
            return False
        if frame.non_finite:
            self.log.report("non_finite", f"{frame.non_finite} NaN/inf depth readings set to 0 "
                                          "(no reading)")
        stamp, frame_id = color.header.stamp, color.header.frame_id
        self.pub_gray.publish(image_to_msg(frame.gray, "mono8", copy_stamp(stamp), frame_id))
        self.pub_depth.publish(image_to_msg(frame.depth_m, "32FC1", copy_stamp(stamp),
                                            frame_id))
        self.pub_info.publish(restamp_camera_info(info, stamp, frame_id))
        self.frames_out += 1
        return True


def main(args=None) -> int:
    return run_node(RgbdIngestNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
