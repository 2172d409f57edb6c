"""``inference``: PtPNet on the newest masked frame, the hook trajectory out.

In:  ``/ptpnet/masked/gray``, ``/ptpnet/masked/depth``, ``/ptpnet/masked/camera_info`` and
     ``/ptpnet/mask`` (the exact mask: the network's preprocessing weighs pixels by it, and a
     black shoe pixel without a depth reading cannot be told from background otherwise).
Out: ``/ptpnet/trajectory`` (``geometry_msgs/PoseArray``: N poses ``T_camera_E`` of the hook
     tool frame in the image's optical frame, stamp = the image's; latched),
     ``/ptpnet/trajectory_markers`` (the path as a line strip plus axes; latched),
     ``/diagnostics`` every ``diagnostics_period_s``: latency, frames in/out/replaced/refined/
     rejected, errors,
     ``/ptpnet/trajectory_rejected`` (``diagnostic_msgs/DiagnosticStatus``, one per rejected
     frame: ``stamp`` as ``ptpnet_ros.motion_status`` writes it, ``penetration_mm``, and why).

Before publishing, the depth-guided clearance refinement (``ptpnet_core.refine``, parameters
``refine.*``) pushes the predicted approach waypoints off the shoe surface that this frame's
masked depth shows (the goal by at most ``refine.max_goal_shift_m``). ``refine.enabled:
false`` publishes the network's waypoints as they come, as the paper does. A frame whose refined
approach still passes inside the visible shoe surface (``refine.reject``,
``refine.reject_penetration_m``; ``ptpnet_core.refine.rejection``) gets no trajectory: it would
drive the hook into what the camera sees. It is logged, counted and reported on
``/ptpnet/trajectory_rejected``, where ``pick_coordinator`` hears why no trajectory comes.
Before that, with a route library beside the model (``routes.npz``, ``ptpnet_core.routes``), the
``refine.fallback_routes`` training routes nearest the rejected approach are tried at its goal,
and the first that clears the visible surface is published instead (logged and counted as
``frames_rerouted``).

No backlog, ever: a frame that arrives while the network is busy replaces the one waiting in a
one-slot mailbox (the replaced one is counted as dropped), and a worker thread runs the network
on whatever is in the mailbox when it is free. The executor thread only pairs messages and
posts to the mailbox, so it never waits for the network.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from visualization_msgs.msg import MarkerArray

from ptpnet_core.camera import PinholeCamera
from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.hook import load_hook
from ptpnet_core.paths import config_dir
from ptpnet_core.predictor import TrajectoryPredictor
from ptpnet_core.refine import RefineConfig, penetration_m, rejection
from ptpnet_core.refine import warm_up as refine_warm_up
from ptpnet_core.routes import library_beside, refine_with_fallback
from ptpnet_ros import frame_drops, qos
from ptpnet_ros import motion_status as ms
from ptpnet_ros.conversions import (
    ConversionError,
    camera_info_to_camera,
    copy_stamp,
    matrices_to_pose_array,
    stamp_to_ns,
    trajectory_markers,
)
from ptpnet_ros.image_conversion import msg_to_image
from ptpnet_ros.log_throttle import ThrottledLog
from ptpnet_ros.params import declare_config
from ptpnet_ros.segmentation import DEVICES, resolve_model_path
from ptpnet_ros.spin import run_node
from ptpnet_ros.sync import ApproximateTimeSync, SyncConfig

NODE_NAME = "inference"
STREAMS = ("gray", "depth", "camera_info", "mask")
DEFAULT_FRAME = "camera_color_optical_frame"


@dataclass(frozen=True)
class InferenceConfig:
    """Parameters of ``inference`` (defaults in ``config/inference.yaml``).

    :raises ConfigError: naming the field.
    """

    model_path: str = field(default="", metadata={
        "description": "PtPNet checkpoint; empty = models/ptpnet_compact/model.pt of the "
                       "installed package"})
    device: str = field(default="cpu", metadata={
        "description": "torch device PtPNet runs on", "choices": DEVICES})
    threads: int = field(default=1, metadata={
        "description": "torch CPU threads (process-wide: torch.set_num_threads)",
        "range": (1, 64)})
    diagnostics_period_s: float = field(default=1.0, metadata={
        "description": "period of the /diagnostics status, seconds", "range": (0.05, 60.0)})
    intrinsics_tolerance: float = field(default=0.05, metadata={
        "description": "relative difference of fx, fy, cx, cy from config/camera.yaml (scaled "
                       "to the image size) above which a warning says the network sees a "
                       "camera it was not trained for",
        "range": (0.0, 10.0)})
    marker_axis_length_m: float = field(default=0.03, metadata={
        "description": "length of the waypoint axes in the marker array, metres",
        "range": (0.0, 1.0)})
    log_period_s: float = field(default=2.0, metadata={
        "description": "shortest time between two log lines about one kind of problem, seconds",
        "range": (0.0, 3600.0)})
    hook_config: str = field(default="", metadata={
        "description": "hook YAML (ptpnet_core.hook) the refinement checks; empty: "
                       "config/hook.yaml"})
    sync: SyncConfig = field(default_factory=lambda: SyncConfig(slop_s=0.0))
    refine: RefineConfig = field(default_factory=RefineConfig)

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {list(DEVICES)}, got {self.device!r}")


class Mailbox:
    """A one-slot, thread-safe mailbox: ``put`` replaces whatever is waiting; ``take`` waits
    for an item. The worker of a node that must never queue work reads from it."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Any = None
        self._full = False
        self._closed = False
        self.replaced = 0

    def put(self, item: Any) -> bool:
        """Leave ``item``; True if it replaced an item nobody had taken yet."""
        with self._cond:
            replaced = self._full
            self.replaced += int(replaced)
            self._item, self._full = item, True
            self._cond.notify()
            return replaced

    def take(self, timeout_s: float | None = None) -> Any:
        """The waiting item (emptying the slot), or None after ``timeout_s`` or once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._full or self._closed, timeout_s)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def close(self) -> None:
        """Wake every ``take`` for good; later takes return what is left, then None."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


@dataclass
class _Stats:
    """Counters the worker and the executor share (ints: assignments are atomic in CPython,
    and the diagnostics only need consistent-enough numbers)."""

    received: int = 0
    processed: int = 0
    refined: int = 0
    rerouted: int = 0
    rejected: int = 0
    errors: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    last_latency_ms: float = float("nan")
    last_age_ms: float = float("nan")


class InferenceNode(Node):
    """See the module docstring. ``**kwargs`` go to ``rclpy.node.Node`` (context, overrides).

    :raises CheckpointError: when the model file is missing or not a PtPNet checkpoint.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config: InferenceConfig = declare_config(self, InferenceConfig)
        # Process-wide: this process runs one network, so its thread count is ours to set.
        torch.set_num_threads(self.config.threads)
        path = resolve_model_path(self.config.model_path, "ptpnet_compact/model.pt")
        self.predictor = TrajectoryPredictor.from_checkpoint(path, self.config.device)
        self.routes = library_beside(path, self.predictor.config.n_waypoints)
        self.training_camera = PinholeCamera.from_yaml(config_dir() / "camera.yaml")
        self.hook = load_hook(self.config.hook_config or None)
        # The refinement's kernels compile (or load from numba's cache) now, not on a frame.
        warm = refine_warm_up()
        self.sync = ApproximateTimeSync(STREAMS, self.config.sync)
        self.log = ThrottledLog(self.get_logger(), self.config.log_period_s)
        self.drops = frame_drops.FrameDrops(self, self.log)
        self.mailbox = Mailbox()
        self.stats = _Stats()
        self._stats_lock = threading.Lock()
        self.pub_trajectory = qos.create_publisher(self, PoseArray, "ptpnet/trajectory",
                                                   qos.LATCHED)
        self.pub_markers = qos.create_publisher(self, MarkerArray, "ptpnet/trajectory_markers",
                                                qos.LATCHED)
        self.pub_diagnostics = qos.create_publisher(self, DiagnosticArray, "/diagnostics",
                                                    qos.DIAGNOSTICS)
        self.pub_rejected = qos.create_publisher(self, DiagnosticStatus,
                                                 "ptpnet/trajectory_rejected", qos.DIAGNOSTICS)
        # Subscriptions and the diagnostics timer stay in the default mutually exclusive group:
        # they are quick and share the synchroniser. The network runs on its own thread (below),
        # not in an executor callback group, so the no-backlog mailbox works the same under any
        # executor, the single-threaded one included.
        self.subs = [
            qos.create_subscription(self, Image, "ptpnet/masked/gray",
                                    lambda m: self._on_message("gray", m), qos.IMAGE),
            qos.create_subscription(self, Image, "ptpnet/masked/depth",
                                    lambda m: self._on_message("depth", m), qos.IMAGE),
            qos.create_subscription(self, CameraInfo, "ptpnet/masked/camera_info",
                                    lambda m: self._on_message("camera_info", m), qos.IMAGE),
            qos.create_subscription(self, Image, "ptpnet/mask",
                                    lambda m: self._on_message("mask", m), qos.IMAGE),
        ]
        self.diagnostics_timer = self.create_timer(self.config.diagnostics_period_s,
                                                   self._publish_diagnostics)
        self._worker = threading.Thread(target=self._work, name="ptpnet_inference_worker",
                                        daemon=True)
        self._worker.start()
        self.get_logger().info(f"PtPNet {path} on {self.config.device}, "
                               f"{self.config.threads} thread(s); refinement kernels ready in "
                               f"{warm:.2f} s; "
                               + (f"{len(self.routes)} training routes for rejected frames "
                                  f"(refine.fallback_routes {self.config.refine.fallback_routes})"
                                  if self.routes is not None else
                                  "no routes.npz beside the model: rejected frames stay "
                                  "rejected"))

    # -- executor side ------------------------------------------------------------------------

    def _on_message(self, stream: str, msg: Image | CameraInfo) -> None:
        result = self.sync.add(stream, stamp_to_ns(msg.header.stamp), msg)
        if result.jumped_back_ns:
            self.log.report("jump_back", result.describe_jump())
        for d in result.dropped:
            self.log.report(f"sync_{d.reason}", f"frame skipped: {d.describe()}", level=d.level)
        if result.group is None:
            return
        self.stats.received += 1
        if self.mailbox.put((result.group, time.monotonic())):
            self.log.report("replaced", "network busy: a waiting frame was replaced by a newer "
                                        f"one ({self.mailbox.replaced} so far)", level="info")

    def _publish_diagnostics(self) -> None:
        with self._stats_lock:
            window, self.stats.latencies_ms = self.stats.latencies_ms, []
            s = self.stats
            values = {
                "frames_received": s.received, "frames_processed": s.processed,
                "frames_refined": s.refined, "frames_rejected": s.rejected,
                "frames_rerouted": s.rerouted,
                "frames_replaced": self.mailbox.replaced, "errors": s.errors,
                "latency_last_ms": s.last_latency_ms, "age_last_ms": s.last_age_ms,
                "latency_mean_ms": float(np.mean(window)) if window else float("nan"),
                "latency_max_ms": float(np.max(window)) if window else float("nan"),
                "frames_in_period": len(window),
            }
        status = DiagnosticStatus(name=f"{self.get_name()}: trajectory", hardware_id="ptpnet")
        if s.errors:
            status.level = DiagnosticStatus.WARN
            status.message = f"{s.errors} frame(s) failed; see the log"
        elif s.processed == 0:
            status.level = DiagnosticStatus.OK
            status.message = "waiting for frames"
        else:
            status.level = DiagnosticStatus.OK
            status.message = f"latency {values['latency_last_ms']:.1f} ms"
        status.values = [KeyValue(key=k, value=f"{v:.3f}" if isinstance(v, float) else str(v))
                         for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.pub_diagnostics.publish(array)

    # -- worker side --------------------------------------------------------------------------

    def _work(self) -> None:
        while not self.mailbox.closed:
            item = self.mailbox.take(timeout_s=0.5)
            if item is None:
                continue
            group, received = item
            try:
                self._infer(group, received)
            except PtpnetError as exc:
                with self._stats_lock:
                    self.stats.errors += 1
                self.drops.report(group["gray"].header.stamp, type(exc).__name__,
                                  f"frame failed: {exc}")
            except Exception as exc:
                # The worker must outlive one bad frame (a CUDA error, a publish racing
                # shutdown): report it and take the next frame.
                with self._stats_lock:
                    self.stats.errors += 1
                self.drops.report(group["gray"].header.stamp, "unexpected",
                                  f"frame failed unexpectedly: {type(exc).__name__}: {exc}")

    def _infer(self, group: dict, received: float) -> None:
        gray_msg, info = group["gray"], group["camera_info"]
        gray = msg_to_image(gray_msg, ("mono8",))
        depth_m = msg_to_image(group["depth"], ("32FC1",))
        mask = msg_to_image(group["mask"], ("mono8",)) > 0
        camera = self._check_camera(info, gray.shape)
        T_camera_E = self.predictor.predict(gray, depth_m, mask, camera.K)
        refinement = refine_with_fallback(T_camera_E, depth_m, mask, camera.K, self.hook,
                                          self.config.refine, self.routes)
        if refinement.route:
            self.log.report("rerouted", f"fallback: {refinement.reason}", level="info")
        elif refinement.applied:
            self.log.report("refined", f"refinement: {refinement.reason}", level="info")
        T_camera_E = refinement.trajectory
        stamp = gray_msg.header.stamp
        unsafe = rejection(refinement, self.config.refine)
        if unsafe:
            self.log.report("rejected", f"no trajectory for the frame of {ms.stamp_key(stamp)}: "
                                        f"{unsafe}", level="warning")
            penetration_mm = penetration_m(refinement, self.config.refine) * 1e3
            self.pub_rejected.publish(ms.make_status(
                NODE_NAME, ms.WARN, unsafe, {"stamp": ms.stamp_key(stamp),
                                             "penetration_mm": penetration_mm,
                                             "reason": unsafe}))
            with self._stats_lock:
                self.stats.processed += 1
                self.stats.refined += refinement.applied
                self.stats.rejected += 1
            return
        frame_id = gray_msg.header.frame_id or DEFAULT_FRAME
        self.pub_trajectory.publish(matrices_to_pose_array(T_camera_E, frame_id, stamp))
        self.pub_markers.publish(trajectory_markers(
            T_camera_E, frame_id, copy_stamp(stamp),
            axis_length_m=self.config.marker_axis_length_m))
        latency_ms = (time.monotonic() - received) * 1e3
        age_ns = self.get_clock().now().nanoseconds - stamp_to_ns(stamp)
        with self._stats_lock:
            self.stats.processed += 1
            self.stats.refined += refinement.applied
            self.stats.rerouted += bool(refinement.route)
            self.stats.last_latency_ms = latency_ms
            self.stats.last_age_ms = age_ns * 1e-6
            self.stats.latencies_ms.append(latency_ms)

    def _check_camera(self, info: CameraInfo, shape: tuple[int, ...]) -> PinholeCamera:
        """The frame's camera, after checking it against the images and the training camera
        (a mismatch in intrinsics is reported, not refused)."""
        try:
            camera = camera_info_to_camera(info, shape)
        except ConversionError as exc:
            raise ConfigError(f"camera_info rejected: {exc}") from None
        trained = self.training_camera.resized(camera.width, camera.height)
        for name in ("fx", "fy", "cx", "cy"):
            ours, theirs = getattr(camera, name), getattr(trained, name)
            if abs(ours - theirs) > self.config.intrinsics_tolerance * abs(theirs):
                self.log.report("intrinsics", f"camera {name} = {ours:.2f} differs from the "
                                              f"training camera's {theirs:.2f} by more than "
                                              f"{self.config.intrinsics_tolerance:.0%}: the "
                                              "trajectory may be off")
                break
        return camera

    def destroy_node(self) -> None:
        """Stop the worker (it finishes the frame it is on) before the node goes."""
        self.mailbox.close()
        if self._worker.is_alive():
            self._worker.join(timeout=10.0)
        super().destroy_node()


def main(args=None) -> int:
    return run_node(InferenceNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
