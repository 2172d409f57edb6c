"""The QoS profiles of ptpnet's topics, chosen on purpose, and the helpers every node uses to
create its publishers and subscriptions with them (overridable by parameter, and loud when a
peer's QoS is incompatible; the camera subscription also adapts to a best-effort camera).

How a publisher (offered QoS) and a subscription (requested QoS) match, per policy (DDS
request-versus-offered; anything incompatible connects nothing and delivers nothing, without an
error unless someone listens for the "incompatible QoS" event):

=============  =================  ==================  ========================================
policy         publisher offers   subscription asks   delivered?
=============  =================  ==================  ========================================
reliability    reliable           reliable            yes, retransmitted until received
reliability    reliable           best effort         yes, but lost samples stay lost
reliability    best effort        best effort         yes, lost samples stay lost
reliability    best effort        reliable            NO: incompatible
durability     transient local    transient local     yes, late joiners get the last `depth`
durability     transient local    volatile            yes, only what is published after joining
durability     volatile           volatile            yes
durability     volatile           transient local     NO: incompatible
=============  =================  ==================  ========================================

History and depth never make endpoints incompatible; they size each side's queue.

Choices:

* ``CAMERA_SUBSCRIPTION`` (what ``rgbd_ingest`` asks of the camera, through
  ``CameraSubscription``): reliable, volatile, keep last 5, matching realsense2_camera's reliable
  default. Reliable it must be: measured on this project's 2-core machine (sim_camera at 640x480
  into rgbd_ingest, 10 s), a best-effort request lost a colour or depth image of about one
  frameset in four (each 0.3-0.9 MB, fragmented), a reliable one none. A reliable request would
  receive nothing at all from a ``SensorDataQoS`` (best-effort) publisher (simulators, Isaac ROS),
  so ``CameraSubscription`` watches for exactly that mismatch and re-subscribes best effort,
  saying so in the log.
* ``IMAGE`` (every image ptpnet publishes, and ptpnet's own subscriptions to them): reliable,
  volatile, keep last 1: matches reliable and best-effort subscribers (RViz either way), and
  between ptpnet's nodes stamps arrive in order. Keep last 1 because a stage slower than the
  camera must work on the newest frame, not queue old ones: with keep last 5 the latency
  benchmark on this 2-core machine measured a median 255 ms from image stamp to trajectory at
  22 Hz, five frames of queueing (see the closing figures in the README for the depth-1 run).
* ``LATCHED`` (results a late joiner must still get: the trajectory, the robot-frame
  trajectory, the simulated scene): reliable, transient local, keep last 1. A subscriber that
  wants the last result on joining must also ask transient local; a volatile one still
  matches.
* ``DIAGNOSTICS``: what ``diagnostic_updater`` uses for ``/diagnostics`` (reliable, volatile,
  keep last 10), so ``rqt_robot_monitor`` and the aggregator match.

Each profile can be changed at launch without code: the helpers declare the standard
``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameters (history, depth,
reliability, durability), e.g. ``--ros-args -p
"qos_overrides./camera/camera/color/image_raw.subscription.depth:=2"``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import (
    PublisherEventCallbacks,
    QoSOfferedIncompatibleQoSInfo,
    QoSRequestedIncompatibleQoSInfo,
    SubscriptionEventCallbacks,
)
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSPolicyKind,
    QoSProfile,
    ReliabilityPolicy,
    qos_policy_name_from_kind,
)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.subscription import Subscription

CAMERA_SUBSCRIPTION = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
IMAGE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

OVERRIDABLE_POLICIES = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
                        QoSPolicyKind.DURABILITY)


def describe(qos: QoSProfile) -> str:
    """``"reliable, transient_local, keep_last 1"``: a profile in one line, for logs."""
    history = qos.history.name.lower()
    depth = f" {qos.depth}" if qos.history == HistoryPolicy.KEEP_LAST else ""
    return f"{qos.reliability.name.lower()}, {qos.durability.name.lower()}, {history}{depth}"


def _policy(kind: Any) -> str:
    try:
        return qos_policy_name_from_kind(kind).lower()
    except (ValueError, TypeError, KeyError):
        return str(kind)


def _log_incompatible(node: Node, sub: Subscription,
                      info: QoSRequestedIncompatibleQoSInfo) -> None:
    policy = _policy(info.last_policy_kind)
    node.get_logger().error(
        f"subscription to {sub.topic_name} requests [{describe(sub.qos_profile)}] but a "
        f"publisher offers an incompatible {policy} policy: nothing from it will arrive "
        f"(incompatible {info.total_count} time(s)); match the publisher or set parameter "
        f"qos_overrides.{sub.topic_name}.subscription.{policy}", throttle_duration_sec=5.0)


def _own(qos: QoSProfile) -> QoSProfile:
    """A copy of ``qos`` for one endpoint. rclpy applies ``qos_overrides`` parameters to the
    profile it is given, in place: handed a module constant such as ``CAMERA_SUBSCRIPTION``,
    one node's override became every later endpoint's default in that process (a test that
    overrode the camera's reliability left the next ingest node best effort from the start)."""
    return copy.copy(qos)


def create_subscription(node: Node, msg_type: type, topic: str, callback: Callable,
                        qos: QoSProfile,
                        callback_group: CallbackGroup | None = None) -> Subscription:
    """A subscription with ``qos`` that can be overridden by the standard ``qos_overrides``
    parameters and that logs an error naming the policy and the fix when a publisher on the
    topic offers an incompatible QoS (the mismatch that otherwise delivers nothing)."""
    sub = node.create_subscription(
        msg_type, topic, callback, _own(qos), callback_group=callback_group,
        event_callbacks=SubscriptionEventCallbacks(
            incompatible_qos=lambda info: _log_incompatible(node, sub, info)),
        qos_overriding_options=QoSOverridingOptions(OVERRIDABLE_POLICIES))
    return sub


def create_publisher(node: Node, msg_type: type, topic: str, qos: QoSProfile,
                     callback_group: CallbackGroup | None = None) -> Publisher:
    """A publisher with ``qos``, overridable by ``qos_overrides`` parameters, that logs an error
    when a subscription on the topic requests a QoS it cannot offer."""
    def incompatible(info: QoSOfferedIncompatibleQoSInfo) -> None:
        policy = _policy(info.last_policy_kind)
        node.get_logger().error(
            f"publisher on {pub.topic_name} offers [{describe(pub.qos_profile)}] but a "
            f"subscription requests an incompatible {policy} policy: it will receive nothing "
            f"(incompatible {info.total_count} time(s))", throttle_duration_sec=5.0)

    pub = node.create_publisher(
        msg_type, topic, _own(qos), callback_group=callback_group,
        event_callbacks=PublisherEventCallbacks(incompatible_qos=incompatible),
        qos_overriding_options=QoSOverridingOptions(OVERRIDABLE_POLICIES))
    return pub


class CameraSubscription:
    """A reliable subscription that turns best effort once when a best-effort publisher appears
    on its topic (the one mismatch a camera driver commonly causes), so that it receives from
    realsense2_camera's reliable publishers and from ``SensorDataQoS`` publishers alike.

    The switch happens on the requested-incompatible-QoS event for the reliability policy: a
    one-shot timer replaces the subscription (it cannot be destroyed inside its own event
    callback). A reliable publisher still matches the best-effort subscription afterwards.

    The event alone is not enough: in a busy test run one of three subscriptions never got it
    (the event is raised once, at discovery). So the graph is also polled every
    ``poll_period_s`` for a best-effort publisher on the topic, until the switch has happened.
    The poll is a graph query, not a message: it costs microseconds, and a poll racing the
    context's shutdown is ignored instead of raising out of the executor.

    :param qos: the requested profile, normally ``CAMERA_SUBSCRIPTION``.
    """

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable,
                 qos: QoSProfile = CAMERA_SUBSCRIPTION,
                 callback_group: CallbackGroup | None = None,
                 poll_period_s: float = 1.0) -> None:
        self._node = node
        self._msg_type = msg_type
        self._callback = callback
        self._callback_group = callback_group
        self._swap_timer = None
        self.switched = False
        self.subscription = node.create_subscription(
            msg_type, topic, callback, _own(qos), callback_group=callback_group,
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._incompatible),
            qos_overriding_options=QoSOverridingOptions(OVERRIDABLE_POLICIES))
        self._poll_timer = None
        if self.subscription.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
            self._poll_timer = node.create_timer(poll_period_s, self._poll_graph,
                                                 callback_group=callback_group)

    def _poll_graph(self) -> None:
        if self.switched or self._swap_timer is not None:
            self._stop_polling()
            return
        try:
            infos = self._node.get_publishers_info_by_topic(self.subscription.topic_name)
        except RuntimeError:
            # rclpy's RCLError / InvalidHandle: the node or context is going away.
            return
        if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            self._request_swap()

    def _stop_polling(self) -> None:
        if self._poll_timer is not None:
            self._node.destroy_timer(self._poll_timer)
            self._poll_timer = None

    def _incompatible(self, info: QoSRequestedIncompatibleQoSInfo) -> None:
        sub = self.subscription
        policy = _policy(info.last_policy_kind)
        if policy != "reliability" or self.switched or \
                sub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
            _log_incompatible(self._node, sub, info)
            return
        self._request_swap()

    def _request_swap(self) -> None:
        sub = self.subscription
        if self._swap_timer is None:
            self._node.get_logger().warning(
                f"a best-effort (sensor data) publisher appeared on {sub.topic_name}; "
                "re-subscribing best effort so that its messages arrive")
            self._swap_timer = self._node.create_timer(0.001, self._swap,
                                                       callback_group=self._callback_group)

    def _swap(self) -> None:
        self._node.destroy_timer(self._swap_timer)
        self._stop_polling()
        old = self.subscription
        profile = QoSProfile(history=old.qos_profile.history, depth=old.qos_profile.depth,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=old.qos_profile.durability)
        # No qos_overriding_options: the first subscription declared those parameters already.
        self.subscription = self._node.create_subscription(
            self._msg_type, old.topic_name, self._callback, profile,
            callback_group=self._callback_group,
            event_callbacks=SubscriptionEventCallbacks(
                incompatible_qos=lambda info: _log_incompatible(self._node, self.subscription,
                                                                info)))
        self._node.destroy_subscription(old)
        self.switched = True
