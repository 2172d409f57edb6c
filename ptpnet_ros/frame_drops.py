"""Frames the perception chain dropped, said where a pick can hear it.

A node that drops a camera frame (``rgbd_ingest``: a wrong encoding, depth without a reading;
``segmentation``: no shoe in view, images its checks refuse; ``inference``: a frame it could
not predict for; ``camera_to_robot``: poses it could not move into ``base_link``) logs the
reason, throttled, and publishes it on ``/ptpnet/frame_dropped`` (``diagnostic_msgs/
DiagnosticStatus``, one per frame, unthrottled; keys ``stamp``, the frame's image stamp as
:func:`ptpnet_ros.motion_status.stamp_key` writes it, ``node`` and ``reason``).
``pick_coordinator`` fails a pick with the last of these reasons once frames newer than the
call have been dropped and no trajectory came, instead of "no trajectory: is the inference
node running?"; ``rgbd_ingest`` frees the frame's flow-control slot at once instead of at its
timeout.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus

from ptpnet_ros import motion_status as ms
from ptpnet_ros import qos
from ptpnet_ros.log_throttle import ThrottledLog

TOPIC = "ptpnet/frame_dropped"


class FrameDrops:
    """Report dropped frames: a throttled log line (``log``, per key) and a status on
    :data:`TOPIC` for every frame.

    :param node: the node that drops them (its name goes into each status).
    :param log: the node's ``ThrottledLog``.
    """

    def __init__(self, node, log: ThrottledLog) -> None:
        self._name = node.get_name()
        self._log = log
        self._pub = qos.create_publisher(node, DiagnosticStatus, TOPIC, qos.DIAGNOSTICS)

    def report(self, stamp: Time, key: str, message: str, level: str = "error",
               reason: str | None = None) -> None:
        """Log ``message`` under ``key`` at ``level`` and publish the drop of the frame of
        ``stamp``; ``reason`` (default ``message``) is what the status says."""
        self._log.report(key, message, level=level)
        self._pub.publish(ms.make_status(self._name, ms.WARN, "frame dropped", {
            "stamp": ms.stamp_key(stamp), "node": self._name,
            "reason": message if reason is None else reason}))
