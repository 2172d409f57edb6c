"""``camera_to_robot``: the hook trajectory from the camera's optical frame into ``base_link``.

In:  ``/ptpnet/trajectory`` (PoseArray of ``T_camera_E`` in ``camera_color_optical_frame``).
Out: ``/ptpnet/trajectory_robot`` (PoseArray of ``T_base_E = T_base_camera · T_camera_E`` in
     ``base_link``, same stamp; latched).

``T_base_camera`` comes from the hand-eye calibration file (``config/calibration.yaml`` by
default) once, at start-up. A trajectory in another frame, with no poses, or with a NaN or
non-unit quaternion is logged and dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.node import Node

from ptpnet_core.kinematics import load_calibration
from ptpnet_ros import frame_drops, qos
from ptpnet_ros.conversions import ConversionError, matrices_to_pose_array, pose_array_to_matrices
from ptpnet_ros.log_throttle import ThrottledLog
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node

NODE_NAME = "camera_to_robot"


@dataclass(frozen=True)
class CameraToRobotConfig:
    """Parameters of ``camera_to_robot`` (defaults in ``config/camera_to_robot.yaml``)."""

    calibration_path: str = field(default="", metadata={
        "description": "hand-eye calibration YAML with T_base_camera; empty = "
                       "config/calibration.yaml of the installed package"})
    camera_frame: str = field(default="camera_color_optical_frame", metadata={
        "description": "frame the incoming trajectory must be in (the calibration's child "
                       "frame)"})
    base_frame: str = field(default="base_link", metadata={
        "description": "frame id of the outgoing trajectory (the calibration's parent frame)"})
    log_period_s: float = field(default=2.0, metadata={
        "description": "shortest time between two log lines about one kind of dropped "
                       "trajectory, seconds",
        "range": (0.0, 3600.0)})


def to_base(T_base_camera: np.ndarray, T_camera_E: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ``T_base_E`` from (N, 4, 4) ``T_camera_E`` and the (4, 4) calibration."""
    return np.einsum("ij,njk->nik", T_base_camera, T_camera_E)


class CameraToRobotNode(Node):
    """See the module docstring. ``**kwargs`` go to ``rclpy.node.Node`` (context, overrides).

    :raises ConfigError: when the calibration file is missing or malformed.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config: CameraToRobotConfig = declare_config(self, CameraToRobotConfig)
        self.T_base_camera = load_calibration(self.config.calibration_path or None)
        self.log = ThrottledLog(self.get_logger(), self.config.log_period_s)
        self.drops = frame_drops.FrameDrops(self, self.log)
        self.published = 0
        self.pub = qos.create_publisher(self, PoseArray, "ptpnet/trajectory_robot",
                                        qos.LATCHED)
        # Transient local, so a trajectory published before this node started still arrives.
        self.sub = qos.create_subscription(self, PoseArray, "ptpnet/trajectory",
                                           self._on_trajectory, qos.LATCHED)
        t = self.T_base_camera[:3, 3]
        self.get_logger().info(f"T_base_camera translation ({t[0]:.3f}, {t[1]:.3f}, "
                               f"{t[2]:.3f}) m")

    def _on_trajectory(self, msg: PoseArray) -> None:
        if msg.header.frame_id != self.config.camera_frame:
            self.drops.report(msg.header.stamp, "frame", f"trajectory dropped: it is in frame "
                                                         f"'{msg.header.frame_id}', expected "
                                                         f"'{self.config.camera_frame}'")
            return
        if not msg.poses:
            self.drops.report(msg.header.stamp, "empty", "trajectory dropped: it has no poses")
            return
        try:
            T_camera_E = pose_array_to_matrices(msg)
        except ConversionError as exc:
            self.drops.report(msg.header.stamp, "pose", f"trajectory dropped: {exc}")
            return
        with np.errstate(over="ignore", invalid="ignore"):
            T_base_E = to_base(self.T_base_camera, T_camera_E)
        if not np.isfinite(T_base_E).all():
            # Finite in the camera frame but beyond float range once moved (1e308 m).
            self.drops.report(msg.header.stamp, "pose",
                              "trajectory dropped: its poses overflow when moved into "
                              f"'{self.config.base_frame}' (positions up to "
                              f"{np.abs(T_camera_E[:, :3, 3]).max():.3g} m)")
            return
        self.pub.publish(matrices_to_pose_array(T_base_E, self.config.base_frame,
                                                msg.header.stamp))
        self.published += 1


def main(args=None) -> int:
    return run_node(CameraToRobotNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
