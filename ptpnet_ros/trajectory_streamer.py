"""``trajectory_streamer``: a hook trajectory in ``base_link`` → IK (pinocchio) + ruckig timing →
joint setpoints streamed at the control rate.

Topics (all remappable):

* in ``/ptpnet/execute_trajectory`` (``geometry_msgs/PoseArray``, poses of the hook frame E in
  ``base_link``; only ``pick_coordinator`` publishes there, so the robot moves only when
  ``/pick_shoe`` asked for it), ``/ptpnet/plan_trajectory`` (the same, planned but never
  streamed: ``/plan_shoe``) and ``/joint_states`` (``sensor_msgs/JointState``, matched by
  joint name).
* out ``/forward_position_controller/commands`` (``std_msgs/Float64MultiArray``, one joint
  vector in radians per control period: ros2_control's forward_position_controller convention);
  ``/ptpnet/joint_trajectory`` (``trajectory_msgs/JointTrajectory``, the whole timed motion
  once per execution in the form a JointTrajectoryController accepts: ``header.stamp`` zero =
  start now, points with ``time_from_start``, positions, velocities and accelerations; latched);
  ``/ptpnet/planned_joint_trajectory`` (the same form, for a plan-only request: to inspect in
  RViz or a plotter, deliberately not the topic a JointTrajectoryController listens on;
  latched); ``/ptpnet/execution_status`` (``diagnostic_msgs/DiagnosticStatus``, see
  :mod:`ptpnet_ros.motion_status`).

Policy:

* The IK is seeded from the latest joint state, and the timing starts with a transfer move from
  it, so the first setpoint is the current position.
* An unreachable or untimeable trajectory, NaN poses, a wrong frame, or no fresh joint state is
  **refused** with the reason; nothing is streamed.
* A trajectory arriving while one executes is **refused** ("busy"), not preempted: preempting
  would start a second plan from a state the first one is still moving through, and the only
  publisher is the coordinator, which never sends two at once.
* Setpoints are sent one per timer tick, each exactly once: a late tick delays the rest of the
  motion rather than skipping samples, so no step between setpoints ever exceeds what the
  velocity limits allow.
* Streaming stops (``aborted``) if ``/joint_states`` goes stale for ``joint_state_timeout_s``.
* ``~/stop`` (``std_srvs/Trigger``) brings a motion to rest: the rest of the plan is replaced
  by the quickest stop from the last setpoint's state within the acceleration and jerk limits
  (``ptpnet_core.timing.stop_motion``, ruckig's velocity interface), streamed as any setpoints
  are and published on ``/ptpnet/joint_trajectory`` (a JointTrajectoryController replaces its
  trajectory with it); the execution then ends ``aborted``, "stopped on request". It answers at
  once with how long the stop takes; with nothing executing it answers that there was nothing
  to stop. What a cancelled FollowJointTrajectory goal does, without the jump in velocity that
  holding the last position would ask of a moving arm.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.kinematics import DEFAULT_PATH_BOUND_M
from ptpnet_ros import motion_status as ms
from ptpnet_ros import qos
from ptpnet_ros.conversions import ConversionError, pose_array_to_matrices, stamp_to_ns
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node

NODE_NAME = "trajectory_streamer"
#: Commands to execute: reliable so a trajectory is not lost, volatile so that a streamer that
#: (re)starts never executes a trajectory somebody sent before it was running.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: Setpoints: reliable keep-last 10, what ros2_control's forward_command_controller subscribes
#: with (rclcpp's SystemDefaultsQoS), so every setpoint reaches it in order.
SETPOINT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: Joint states: best effort matches both reliable publishers (joint_state_broadcaster, sim_arm)
#: and best-effort ones; only the newest state matters.
JOINT_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                             reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)


@dataclass(frozen=True)
class StreamerConfig:
    """Parameters of ``trajectory_streamer`` (defaults in ``config/trajectory_streamer.yaml``).

    :raises ConfigError: naming the field that is out of range.
    """

    control_rate_hz: float = field(default=125.0, metadata={
        "description": "setpoint rate, Hz (the controller's update rate)",
        "range": (1.0, 1000.0)})
    max_deviation_m: float = field(default=DEFAULT_PATH_BOUND_M, metadata={
        "description": "largest distance, metres, of the hook (its catch point, finger tip and "
                       "shaft top) from the planned piecewise path that the IK densification "
                       "and timing may leave; above ~2 mm the executed hook eats the "
                       "refinement's clearance and penetrates shoes the plan picks",
        "range": (0.0001, 0.05)})
    joint_state_timeout_s: float = field(default=0.5, metadata={
        "description": "joint states older than this, seconds, are stale: a trajectory is "
                       "refused and streaming stops",
        "range": (0.01, 10.0)})
    base_frame: str = field(default="base_link", metadata={
        "description": "frame the trajectories must be given in (the robot base)"})
    robot_config: str = field(default="", metadata={
        "description": "robot YAML (ptpnet_core.kinematics); empty: config/robot.yaml"})
    hook_config: str = field(default="", metadata={
        "description": "hook YAML (ptpnet_core.hook); empty: config/hook.yaml"})

    def __post_init__(self) -> None:
        if not self.base_frame:
            raise ConfigError("trajectory_streamer base_frame must be a non-empty frame id")


def joint_trajectory_msg(trajectory, joint_names: tuple[str, ...]) -> JointTrajectory:
    """The ``JointTrajectory`` of a core ``TimedTrajectory`` or ``StopMotion`` (whose first
    point is one control period on): ``header.stamp`` zero (a
    JointTrajectoryController starts it on receipt; a past stamp would make it skip points),
    one point per setpoint with ``time_from_start``, positions, velocities, accelerations."""
    msg = JointTrajectory()
    msg.header.stamp = Time()
    msg.joint_names = list(joint_names)
    points = []
    for t, p, v, a in zip(trajectory.times.tolist(), trajectory.positions.tolist(),
                          trajectory.velocities.tolist(), trajectory.accelerations.tolist(),
                          strict=True):
        sec = math.floor(t)
        points.append(JointTrajectoryPoint(
            positions=p, velocities=v, accelerations=a,
            time_from_start=Duration(sec=sec, nanosec=min(round((t - sec) * 1e9), 999_999_999))))
    msg.points = points
    return msg


class TrajectoryStreamer(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config = declare_config(self, StreamerConfig)
        from ptpnet_core.hook import load_hook
        from ptpnet_core.kinematics import RobotModel

        hook = load_hook(self.config.hook_config or None)
        # One RobotModel, used only from this node's callbacks, which the single-threaded
        # executor of main() runs one at a time (RobotModel is not thread-safe).
        self.robot = RobotModel.from_config(self.config.robot_config or None, hook=hook)
        from ptpnet_core.timing import warm_up

        # The IK and timing kernels compile (or load from numba's cache) here, not during the
        # first pick.
        warm = warm_up(self.robot)
        self._q: np.ndarray | None = None
        self._q_time = -math.inf
        self._active = None
        self._index = 0
        self._stream_start = 0.0

        self.setpoint_pub = self.create_publisher(
            Float64MultiArray, "forward_position_controller/commands", SETPOINT_QOS)
        self.trajectory_pub = qos.create_publisher(self, JointTrajectory,
                                                   "ptpnet/joint_trajectory", qos.LATCHED)
        self.planned_pub = qos.create_publisher(self, JointTrajectory,
                                                "ptpnet/planned_joint_trajectory", qos.LATCHED)
        self.status_pub = qos.create_publisher(self, DiagnosticStatus,
                                               "ptpnet/execution_status", qos.DIAGNOSTICS)
        qos.create_subscription(self, JointState, "joint_states", self._on_joint_state,
                                JOINT_STATE_QOS)
        qos.create_subscription(self, PoseArray, "ptpnet/execute_trajectory",
                                self._on_trajectory, COMMAND_QOS)
        qos.create_subscription(self, PoseArray, "ptpnet/plan_trajectory",
                                lambda msg: self._on_trajectory(msg, execute=False), COMMAND_QOS)
        self.create_service(Trigger, "~/stop", self._on_stop)
        # The stream timer exists from the start but runs only while a trajectory executes.
        self.timer = self.create_timer(1.0 / self.config.control_rate_hz, self._on_tick)
        self.timer.cancel()
        self.get_logger().info(
            f"ready: {len(self.robot.joint_names)} joints, {self.config.control_rate_hz:g} Hz, "
            f"path bound {self.config.max_deviation_m * 1000:g} mm, planning kernels ready "
            f"in {warm:.2f} s")

    @property
    def executing(self) -> bool:
        """Whether a trajectory is being streamed."""
        return self._active is not None

    # -- inputs -----------------------------------------------------------------------------

    def _on_joint_state(self, msg: JointState) -> None:
        index = {name: i for i, name in enumerate(msg.name)}
        missing = [n for n in self.robot.joint_names if n not in index]
        if missing or len(msg.position) != len(msg.name):
            self.get_logger().warning(
                f"ignoring /joint_states: missing joints {missing} or {len(msg.position)} "
                f"positions for {len(msg.name)} names", throttle_duration_sec=5.0)
            return
        q = np.array([msg.position[index[n]] for n in self.robot.joint_names])
        if not np.isfinite(q).all():
            self.get_logger().warning(f"ignoring /joint_states with NaN or inf: {q.tolist()}",
                                      throttle_duration_sec=5.0)
            return
        self._q = q
        self._q_time = time.monotonic()

    def _joint_state_age(self) -> float:
        return time.monotonic() - self._q_time

    def _on_trajectory(self, msg: PoseArray, execute: bool = True) -> None:
        """A trajectory to execute, or with ``execute`` false only to plan (a plan made while
        the arm moves would start from a state it is moving through: refused as busy too)."""
        stamp = ms.stamp_key(msg.header.stamp)
        if self.executing:
            self._refuse(stamp, f"busy: still executing the trajectory stamped "
                                f"{self._active['stamp']}; a new one is refused, not preempted")
            return
        if msg.header.frame_id != self.config.base_frame:
            self._refuse(stamp, f"trajectory is in frame '{msg.header.frame_id}', expected "
                                f"'{self.config.base_frame}'")
            return
        age = self._joint_state_age()
        if self._q is None or age > self.config.joint_state_timeout_s:
            heard = "never" if self._q is None else f"{age:.2f} s ago"
            self._refuse(stamp, f"no fresh /joint_states (last one {heard}, limit "
                                f"{self.config.joint_state_timeout_s:g} s): is the arm running?")
            return
        try:
            waypoints = pose_array_to_matrices(msg)
        except ConversionError as exc:
            self._refuse(stamp, f"bad trajectory: {exc}")
            return
        if len(waypoints) < 2:
            self._refuse(stamp, f"a trajectory needs at least 2 poses, got {len(waypoints)}")
            return
        self._plan_and_start(waypoints, stamp, msg.header.stamp, execute)

    # -- planning and streaming ------------------------------------------------------------

    def _plan_and_start(self, waypoints: np.ndarray, stamp: str, image_stamp: Time,
                        execute: bool = True) -> None:
        from ptpnet_core.timing import time_joint_path

        t0 = time.perf_counter()
        try:
            path = self.robot.solve_trajectory_ik(waypoints, self._q,
                                                  max_dev_m=self.config.max_deviation_m)
        except PtpnetError as exc:
            self._refuse(stamp, f"IK failed: {exc}", ik_ms=(time.perf_counter() - t0) * 1e3)
            return
        t1 = time.perf_counter()
        try:
            trajectory = time_joint_path(path, self.robot.limits,
                                         control_rate_hz=self.config.control_rate_hz)
        except PtpnetError as exc:
            self._refuse(stamp, f"timing failed: {exc}", ik_ms=(t1 - t0) * 1e3,
                         timing_ms=(time.perf_counter() - t1) * 1e3)
            return
        t2 = time.perf_counter()
        if not execute:
            self._publish_plan(trajectory, stamp, (t1 - t0) * 1e3, (t2 - t1) * 1e3)
            return
        self._active = {
            "stamp": stamp, "stamp_ns": stamp_to_ns(image_stamp), "trajectory": trajectory,
            "ik_ms": (t1 - t0) * 1e3, "timing_ms": (t2 - t1) * 1e3,
            # What is streamed: the plan's setpoints, or after ~/stop those sent and the stop.
            "positions": trajectory.positions, "stop": None,
        }
        self._index = 0
        self.trajectory_pub.publish(joint_trajectory_msg(trajectory, self.robot.joint_names))
        self._publish(ms.OK, f"accepted the trajectory stamped {stamp}: "
                             f"{trajectory.duration_s:.2f} s, {len(trajectory.times)} setpoints",
                      state=ms.ACCEPTED, **self._figures())
        self.get_logger().info(
            f"executing {stamp}: IK {self._active['ik_ms']:.1f} ms, timing "
            f"{self._active['timing_ms']:.1f} ms, {trajectory.duration_s:.2f} s")
        self._stream_start = time.monotonic()
        # The first setpoint goes out at the next tick, one control period from now, not from
        # inside this callback: while IK and timing ran (up to half a second on a loaded CPU)
        # no /joint_states could be heard, and the executor delivers the ones that queued
        # before the timer fires. Sent from here, the first tick judged the arm by this node's
        # own deafness and aborted fresh picks as "stale".
        self.timer.reset()

    def _publish_plan(self, trajectory, stamp: str, ik_ms: float, timing_ms: float) -> None:
        """A plan-only request's result: the timed motion on ``planned_joint_trajectory`` and
        a ``planned`` status with the figures an execution would report; nothing streams."""
        self.planned_pub.publish(joint_trajectory_msg(trajectory, self.robot.joint_names))
        text = (f"planned the trajectory stamped {stamp}: {trajectory.duration_s:.2f} s, "
                f"{len(trajectory.times)} setpoints, not executed")
        self._publish(ms.OK, text, state=ms.PLANNED,
                      **self._figures({"stamp": stamp, "trajectory": trajectory,
                                       "ik_ms": ik_ms, "timing_ms": timing_ms}))
        self.get_logger().info(f"{text} (IK {ik_ms:.1f} ms, timing {timing_ms:.1f} ms)")

    def _figures(self, active: dict | None = None) -> dict:
        active = self._active if active is None else active
        trajectory = active["trajectory"]
        return {
            "stamp": active["stamp"], "ik_ms": active["ik_ms"], "timing_ms": active["timing_ms"],
            "duration_s": trajectory.duration_s, "max_deviation_m": trajectory.max_deviation_m,
            "path_start_s": trajectory.path_start_s,
            "path_start_index": math.ceil(trajectory.path_start_s * trajectory.control_rate_hz
                                          - 1e-9),
            "setpoints": len(trajectory.times),
            # For a receiver that checks the steps between setpoints (sim_arm).
            "control_rate_hz": trajectory.control_rate_hz,
        }

    def _on_tick(self) -> None:
        active = self._active
        if active is None:
            self.timer.cancel()
            return
        age = self._joint_state_age()
        if age > self.config.joint_state_timeout_s:
            self._finish(ms.ABORTED, ms.ERROR,
                         f"/joint_states went stale ({age:.2f} s without one, limit "
                         f"{self.config.joint_state_timeout_s:g} s) after {self._index} of "
                         f"{len(active['trajectory'].times)} setpoints")
            return
        positions = active["positions"]
        self.setpoint_pub.publish(Float64MultiArray(data=positions[self._index].tolist()))
        if self._index == 0:
            now_ns = self.get_clock().now().nanoseconds
            active["first_setpoint_latency_ms"] = ms.stamp_age_ms(active["stamp_ns"], now_ns)
        self._index += 1
        if self._index >= len(positions):
            stop = active["stop"]
            if stop is None:
                self._finish(ms.DONE, ms.OK, "")
            else:
                self._finish(ms.ABORTED, ms.WARN, f"stopped on request after {stop['at']} of "
                             f"{len(active['trajectory'].times)} planned setpoints, at rest "
                             f"{stop['duration_s']:.3f} s later")

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """``~/stop``: see the module docstring. Runs in the executor thread, as the ticks do,
        so the plan cannot change under it."""
        from ptpnet_core.timing import stop_motion

        active = self._active
        response.success = True
        if active is None:
            response.message = "nothing to stop: no trajectory is executing"
            return response
        if active["stop"] is not None:
            stop = active["stop"]
            response.message = (f"already stopping the trajectory stamped {active['stamp']}: "
                                f"at rest {stop['duration_s']:.3f} s after setpoint "
                                f"{stop['at']}")
            return response
        at = self._index
        trajectory = active["trajectory"]
        if at == 0:
            # Nothing sent yet: the arm has not been moved by this plan.
            active["stop"] = {"at": 0, "duration_s": 0.0}
            self._finish(ms.ABORTED, ms.WARN, "stopped on request before the first setpoint")
            response.message = (f"stopped the trajectory stamped {active['stamp']} before its "
                                f"first setpoint")
            return response
        try:
            stop = stop_motion(trajectory.positions[at - 1], trajectory.velocities[at - 1],
                               trajectory.accelerations[at - 1], self.robot.limits,
                               self.config.control_rate_hz)
        except PtpnetError as exc:
            # Cannot happen for the streamer's own setpoints; if it did, holding the last
            # setpoint is the only stop left.
            self.get_logger().error(f"~/stop: no smooth stop ({exc}); holding the last setpoint")
            stop = None
        active["stop"] = {"at": at, "duration_s": 0.0 if stop is None else stop.duration_s}
        if stop is None or len(stop.times) == 0:
            active["positions"] = trajectory.positions[:at]
            self._finish(ms.ABORTED, ms.WARN, f"stopped on request after {at} of "
                         f"{len(trajectory.times)} planned setpoints, already at rest")
            response.message = (f"stopped the trajectory stamped {active['stamp']} after "
                                f"{at} setpoints")
            return response
        active["positions"] = np.vstack([trajectory.positions[:at], stop.positions])
        self.trajectory_pub.publish(joint_trajectory_msg(stop, self.robot.joint_names))
        response.message = (f"stopping the trajectory stamped {active['stamp']} after "
                            f"{at} of {len(trajectory.times)} setpoints: at rest in "
                            f"{stop.duration_s:.3f} s ({len(stop.times)} setpoints), joints "
                            f"travel at most {float(stop.travel_rad.max()):.3f} rad")
        self.get_logger().warning(f"~/stop: {response.message}")
        return response

    def _finish(self, state: str, level: bytes, reason: str) -> None:
        self.timer.cancel()
        active = self._active
        stream_s = time.monotonic() - self._stream_start
        figures = self._figures()
        self._active = None
        text = f"{state} the trajectory stamped {active['stamp']}"
        self._publish(level, f"{text}: {reason}" if reason else text, state=state,
                      reason=reason, sent=self._index, stream_s=stream_s,
                      first_setpoint_latency_ms=active.get("first_setpoint_latency_ms", math.nan),
                      **figures)
        detail = f": {reason}" if reason else ""
        line = f"{text} ({self._index} setpoints in {stream_s:.2f} s){detail}"
        # One call site per severity (rclpy raises when one line logs at two).
        if level == ms.ERROR:
            self.get_logger().error(line)
        elif state == ms.ABORTED:
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)

    def _refuse(self, stamp: str, reason: str, **figures: float) -> None:
        """Report a refusal; ``figures``: the planning times spent before it (ik_ms, ...)."""
        self.get_logger().warning(f"refused the trajectory stamped {stamp}: {reason}")
        self._publish(ms.WARN, f"refused the trajectory stamped {stamp}: {reason}",
                      state=ms.REFUSED, stamp=stamp, reason=reason, **figures)

    def _publish(self, level: bytes, message: str, **values) -> None:
        self.status_pub.publish(ms.make_status(NODE_NAME, level, message, values))


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryStreamer, NODE_NAME, args=args)


if __name__ == "__main__":
    sys.exit(main())
