"""``segmentation``: the UNet shoe mask of each ingested frame, and the foreground-masked pair.

In:  ``/ptpnet/rgbd/gray`` (mono8), ``/ptpnet/rgbd/depth`` (32FC1 m),
     ``/ptpnet/rgbd/camera_info``.
Out: ``/ptpnet/mask`` (mono8, 0/255), ``/ptpnet/masked/gray``, ``/ptpnet/masked/depth``
     (non-shoe pixels 0), ``/ptpnet/masked/camera_info``; all with the input's stamp.

An empty mask (no shoe in view) is published, so that anyone watching ``/ptpnet/mask`` sees
"no shoe" for that stamp, but the masked pair is not: the trajectory network has nothing to
work on, and ``inference`` never sees a frame it must refuse.

The mask is ``ptpnet_core.segment.segment_frame``'s, as ``ptpnet eval`` scores it (beyond the
paper, both): the UNet's zoomed second pass (parameters ``zoom.*``) runs the UNet again on a
window around a shoe far from the camera, or on the objects above the table when the first pass
finds none; the depth-guided mask completion (``ptpnet_core.mask_completion``, parameters
``completion.*``) lets the UNet choose which blob standing out of the table plane is the shoe
and takes the blob's outline where the UNet lost it. ``zoom.enabled:=false`` and
``completion.enabled:=false`` publish the UNet's one-pass mask as it comes. A frame whose
camera info does not describe a camera of the images' size is dropped with a log line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from ptpnet_core.errors import ConfigError, GeometryError, PtpnetError
from ptpnet_core.mask_completion import CompletionConfig
from ptpnet_core.paths import models_dir
from ptpnet_core.predictor import MaskPredictor
from ptpnet_core.segment import ZoomConfig, segment_frame
from ptpnet_ros import frame_drops, qos
from ptpnet_ros.conversions import (
    ConversionError,
    camera_info_to_camera,
    copy_stamp,
    restamp_camera_info,
    stamp_to_ns,
)
from ptpnet_ros.image_conversion import ImageConversionError, image_to_msg, msg_to_image
from ptpnet_ros.log_throttle import ThrottledLog
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node
from ptpnet_ros.sync import ApproximateTimeSync, SyncConfig

NODE_NAME = "segmentation"
STREAMS = ("gray", "depth", "camera_info")
DEVICES = ("cpu", "cuda")


def resolve_model_path(model_path: str, default_relative: str) -> Path:
    """``model_path``, or ``models_dir()/<default_relative>`` when it is empty."""
    return Path(model_path) if model_path else models_dir() / default_relative


@dataclass(frozen=True)
class SegmentationConfig:
    """Parameters of ``segmentation`` (defaults in ``config/segmentation.yaml``).

    :raises ConfigError: naming the field.
    """

    model_path: str = field(default="", metadata={
        "description": "UNet checkpoint; empty = models/unet/model.pt of the installed package"})
    device: str = field(default="cpu", metadata={
        "description": "torch device the UNet runs on", "choices": DEVICES})
    threads: int = field(default=1, metadata={
        "description": "torch CPU threads (process-wide: torch.set_num_threads); one thread "
                       "stays fast when other processes share the cores",
        "range": (1, 64)})
    threshold: float = field(default=0.5, metadata={
        "description": "shoe probability above which a pixel is in the mask",
        "range": (0.01, 0.99)})
    log_period_s: float = field(default=2.0, metadata={
        "description": "shortest time between two log lines about one kind of skipped frame, "
                       "seconds",
        "range": (0.0, 3600.0)})
    sync: SyncConfig = field(default_factory=lambda: SyncConfig(slop_s=0.0))
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    zoom: ZoomConfig = field(default_factory=ZoomConfig)

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {list(DEVICES)}, got {self.device!r}")
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold must be in (0, 1), got {self.threshold!r}")


def mask_images(gray: np.ndarray, depth_m: np.ndarray,
                mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The foreground-masked pair: (H, W) uint8 gray and float32 depth, 0 outside ``mask``."""
    return (np.where(mask, gray, np.uint8(0)).astype(np.uint8, copy=False),
            np.where(mask, depth_m, np.float32(0)).astype(np.float32, copy=False))


class SegmentationNode(Node):
    """See the module docstring. ``**kwargs`` go to ``rclpy.node.Node`` (context, overrides).

    :raises CheckpointError: when the model file is missing or not a UNet checkpoint.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config: SegmentationConfig = declare_config(self, SegmentationConfig)
        # Process-wide: this process runs one network, so its thread count is ours to set.
        torch.set_num_threads(self.config.threads)
        path = resolve_model_path(self.config.model_path, "unet/model.pt")
        self.predictor = MaskPredictor.from_checkpoint(path, self.config.device,
                                                       self.config.threshold)
        self.sync = ApproximateTimeSync(STREAMS, self.config.sync)
        self.log = ThrottledLog(self.get_logger(), self.config.log_period_s)
        self.drops = frame_drops.FrameDrops(self, self.log)
        self.frames_out = 0
        self.empty_masks = 0
        self.pub_mask = qos.create_publisher(self, Image, "ptpnet/mask", qos.IMAGE)
        self.pub_gray = qos.create_publisher(self, Image, "ptpnet/masked/gray", qos.IMAGE)
        self.pub_depth = qos.create_publisher(self, Image, "ptpnet/masked/depth", qos.IMAGE)
        self.pub_info = qos.create_publisher(self, CameraInfo, "ptpnet/masked/camera_info",
                                             qos.IMAGE)
        # One mutually exclusive group (the default) for the three inputs: the synchroniser is
        # entered by one callback at a time, and a frame's UNet pass blocks the next frame's
        # callbacks; the keep-last-5 queues then drop old frames instead of building a backlog.
        self.subs = [
            qos.create_subscription(self, Image, "ptpnet/rgbd/gray",
                                    lambda m: self._on_message("gray", m), qos.IMAGE),
            qos.create_subscription(self, Image, "ptpnet/rgbd/depth",
                                    lambda m: self._on_message("depth", m), qos.IMAGE),
            qos.create_subscription(self, CameraInfo, "ptpnet/rgbd/camera_info",
                                    lambda m: self._on_message("camera_info", m), qos.IMAGE),
        ]
        self.get_logger().info(f"UNet {path} on {self.config.device}, "
                               f"{self.config.threads} thread(s)")

    def _on_message(self, stream: str, msg: Image | CameraInfo) -> None:
        result = self.sync.add(stream, stamp_to_ns(msg.header.stamp), msg)
        if result.jumped_back_ns:
            self.log.report("jump_back", result.describe_jump())
        for d in result.dropped:
            self.log.report(f"sync_{d.reason}", f"frame skipped: {d.describe()}", level=d.level)
        if result.group is not None:
            self._segment(result.group)

    def _segment(self, group: dict) -> None:
        gray_msg, depth_msg, info = group["gray"], group["depth"], group["camera_info"]
        stamp = gray_msg.header.stamp
        try:
            gray = msg_to_image(gray_msg, ("mono8",))
            depth_m = msg_to_image(depth_msg, ("32FC1",))
        except ImageConversionError as exc:
            self.drops.report(stamp, "encoding", f"frame skipped: {exc}")
            return
        if gray.shape != depth_m.shape:
            self.drops.report(stamp, "size", f"frame skipped: gray is {gray.shape} but "
                                             f"depth {depth_m.shape}")
            return
        try:
            camera = camera_info_to_camera(info, gray.shape)
        except ConversionError as exc:
            self.drops.report(stamp, "camera_info", f"frame skipped: {exc}")
            return
        try:
            segmented = segment_frame(self.predictor, gray, depth_m, camera.K,
                                      self.config.zoom, self.config.completion)
        except GeometryError as exc:
            self.drops.report(stamp, "completion", f"frame skipped: {exc}")
            return
        except PtpnetError as exc:
            # The images themselves (negative depth on a remapped input, say): the ingest
            # cleans what a camera sends, but this input is public.
            self.drops.report(stamp, "frame", f"frame skipped: {exc}")
            return
        mask = segmented.mask
        if segmented.zoom.on_objects and segmented.zoom.windows:
            self.log.report("zoom", f"zoomed second pass: {segmented.zoom.reason}",
                            level="info")
        if segmented.completion is not None and segmented.completion.replaced:
            self.log.report("completion", f"mask completion: {segmented.completion.reason}",
                            level="info")
        frame_id = gray_msg.header.frame_id
        self.pub_mask.publish(image_to_msg(mask.astype(np.uint8) * np.uint8(255), "mono8",
                                           copy_stamp(stamp), frame_id))
        if not mask.any():
            self.empty_masks += 1
            self.drops.report(stamp, "empty_mask", "no shoe in view: empty mask published, "
                                                   "masked pair not", level="info",
                              reason="no shoe in view: the segmentation's mask is empty")
            return
        gray_fg, depth_fg = mask_images(gray, depth_m, mask)
        self.pub_gray.publish(image_to_msg(gray_fg, "mono8", copy_stamp(stamp), frame_id))
        self.pub_depth.publish(image_to_msg(depth_fg, "32FC1", copy_stamp(stamp), frame_id))
        self.pub_info.publish(restamp_camera_info(info, stamp, frame_id))
        self.frames_out += 1


def main(args=None) -> int:
    return run_node(SegmentationNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
