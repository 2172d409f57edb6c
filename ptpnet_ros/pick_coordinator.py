"""``pick_coordinator``: the ``/pick_shoe`` service (``std_srvs/Trigger``). One call is one pick:
fresh frame → trajectory → execution → result.

1. Wait for a ``/ptpnet/trajectory_robot`` (PoseArray in ``base_link``) whose image stamp is
   newer than the call, so the pick uses a frame taken after it was asked for. Where the
   inference node rejects the frames since the call instead (``/ptpnet/trajectory_rejected``:
   the refined approach would pass inside the shoe surface the camera sees), the pick fails as
   ``unsafe_approach`` with its reason, and nothing moves; where the chain dropped them
   (``/ptpnet/frame_dropped``, :mod:`ptpnet_ros.frame_drops`: no shoe in view, images or
   poses its checks refuse), it fails as ``frame_dropped`` with the last reason. A trajectory
   of other than ``n_waypoints`` poses is refused.
2. Publish it on ``/ptpnet/execute_trajectory`` (the only way anything makes the robot move) and
   wait for ``trajectory_streamer`` to accept or refuse it on ``/ptpnet/execution_status``.
3. Wait until the streamer is done (or aborted), then, with ``expect_judge``, for the
   ``/sim_arm/pick_result`` of that trajectory.
4. Answer ``success`` and a message with the outcome and the per-stage latencies (image →
   trajectory, trajectory → robot frame, IK + timing, execution, judge), and publish the same
   figures as key-values on ``/pick_coordinator/report`` (``diagnostic_msgs/DiagnosticStatus``,
   see :mod:`ptpnet_ros.motion_status`) for programs such as the cell runner.

``/plan_shoe`` (``std_srvs/Trigger``) does steps 1 and 2 with ``/ptpnet/plan_trajectory``
instead: the streamer plans the motion (IK, timing, the path bound) and publishes it on
``/ptpnet/planned_joint_trajectory`` to be looked at, and the answer gives its duration and
planning figures; nothing moves. What MoveIt's plan-then-execute gives an integrator who wants
to see a motion before letting the arm make it.

A second call while one runs, of either service, is refused at once. Every wait is bounded
by a parameter, and a missing node gives a failure that says which one, never a hang. An
execution that outlasts its plan by ``execution_margin_s`` fails the pick, and the coordinator
first asks the streamer to bring the arm to rest (``/trajectory_streamer/stop``, waiting at
most ``STOP_WAIT_S``): a pick that has given up never leaves the arm moving.
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_srvs.srv import Trigger

from ptpnet_ros import frame_drops, qos
from ptpnet_ros import motion_status as ms
from ptpnet_ros.conversions import stamp_to_ns
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node
from ptpnet_ros.trajectory_streamer import COMMAND_QOS

NODE_NAME = "pick_coordinator"
#: The stages of one pick, in order, as they appear in the answer and the report (``<key>_ms``).
STAGES = (("image_to_trajectory", "image → trajectory"),
          ("trajectory_to_robot", "trajectory → robot frame"),
          ("ik_timing", "IK + timing"),
          ("execution", "execution"),
          ("judge", "judge"))
#: At shutdown, how long a waiting call is given to answer "shutdown", seconds.
SHUTDOWN_ANSWER_WAIT_S = 1.0
#: Longest wait for the camera-frame trajectory once its robot-frame copy is here, seconds.
CAMERA_COPY_WAIT_S = 2.0
#: While pairing the two copies of a trajectory, how often both inboxes are looked at, seconds.
CAMERA_PAIR_POLL_S = 0.01
#: Messages kept per topic for the waiting call (a few seconds of trajectories at 30 Hz).
INBOX_SIZE = 64
#: While waiting for a trajectory, how often the rejections are looked at, seconds.
REJECTION_POLL_S = 0.05
#: Longest wait for trajectory_streamer's answer to ``~/stop`` after an execution timed out.
STOP_WAIT_S = 1.0


@dataclass(frozen=True)
class CoordinatorConfig:
    """Parameters of ``pick_coordinator`` (defaults in ``config/pick_coordinator.yaml``)."""

    trajectory_timeout_s: float = field(default=5.0, metadata={
        "description": "longest wait for a trajectory from a frame newer than the call, "
                       "seconds", "range": (0.01, 600.0)})
    rejections_to_refuse: int = field(default=5, metadata={
        "description": "the pick fails as unsafe_approach once the inference node has "
                       "rejected this many frames newer than the call before any trajectory "
                       "came (each: its refined approach passes inside the visible shoe)",
        "range": (1, 10000)})
    drops_to_refuse: int = field(default=5, metadata={
        "description": "the pick fails as frame_dropped, with the last reason, once the "
                       "perception chain has dropped this many frames newer than the call "
                       "before any trajectory came (/ptpnet/frame_dropped: no shoe in view, "
                       "images or poses its checks refuse)",
        "range": (1, 10000)})
    n_waypoints: int = field(default=9, metadata={
        "description": "poses a trajectory must have (the network's N); any other count is "
                       "refused, not executed", "range": (2, 1000)})
    accept_timeout_s: float = field(default=2.0, metadata={
        "description": "longest wait for trajectory_streamer to accept or refuse, seconds",
        "range": (0.01, 600.0)})
    execution_margin_s: float = field(default=5.0, metadata={
        "description": "how much longer than its planned duration an execution may take "
                       "before the pick fails, seconds", "range": (0.0, 600.0)})
    judge_timeout_s: float = field(default=30.0, metadata={
        "description": "longest wait for /sim_arm/pick_result after the execution, seconds",
        "range": (0.01, 600.0)})
    expect_judge: bool = field(default=True, metadata={
        "description": "wait for the simulated arm's verdict on /sim_arm/pick_result; false: "
                       "the pick succeeds when the streamer is done"})


class _ShutdownError(Exception):
    """The node is being destroyed while a call waits."""


class _Inbox:
    """The recent messages of one topic, ``(arrival_ns, item)``, for a thread that waits for one
    matching a predicate. A condition variable rather than a bare ``threading.Event``: the
    waiter needs a message with a property (a stamp newer than its call), and checking under the
    same lock that ``put`` takes means none can arrive unseen between check and wait."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: collections.deque[tuple[int, Any]] = collections.deque(maxlen=INBOX_SIZE)
        self._closed = False

    def put(self, arrival_ns: int, item: Any) -> None:
        with self._cond:
            self._items.append((arrival_ns, item))
            self._cond.notify_all()

    def wait_for(self, match: Callable[[Any], bool], timeout_s: float
                 ) -> tuple[int, Any] | None:
        """The first kept ``(arrival_ns, item)`` whose item matches, waiting up to
        ``timeout_s`` seconds for one; None on timeout.

        :raises _ShutdownError: when the inbox is closed while waiting.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for entry in self._items:
                    if match(entry[1]):
                        return entry
                remaining = deadline - time.monotonic()
                if self._closed:
                    raise _ShutdownError
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def matching(self, match: Callable[[Any], bool]) -> list[tuple[int, Any]]:
        """The kept ``(arrival_ns, item)`` whose item matches, oldest first (no wait)."""
        with self._cond:
            return [entry for entry in self._items if match(entry[1])]

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class _PickError(Exception):
    """One pick ended before its result: ``outcome`` names the stage, the text says why."""

    def __init__(self, outcome: str, message: str) -> None:
        super().__init__(message)
        self.outcome = outcome


class PickCoordinator(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config = declare_config(self, CoordinatorConfig)
        self._busy = threading.Lock()
        self._calls = 0
        self._camera_trajectories = _Inbox()
        self._robot_trajectories = _Inbox()
        self._statuses = _Inbox()
        self._results = _Inbox()
        self._rejections = _Inbox()
        self._drops = _Inbox()
        # The service waits (blocking, in its own thread) for messages that other callbacks of
        # this node deliver, and a second call must be answered "busy" while the first waits:
        # so every callback is in one reentrant group and main() spins a multi-threaded
        # executor. The callbacks share only the inboxes (locked) and the busy lock.
        group = ReentrantCallbackGroup()
        self.execute_pub = self.create_publisher(PoseArray, "ptpnet/execute_trajectory",
                                                 COMMAND_QOS, callback_group=group)
        self.plan_pub = self.create_publisher(PoseArray, "ptpnet/plan_trajectory",
                                              COMMAND_QOS, callback_group=group)
        self.report_pub = qos.create_publisher(self, DiagnosticStatus, "~/report",
                                               qos.DIAGNOSTICS, callback_group=group)
        qos.create_subscription(self, PoseArray, "ptpnet/trajectory",
                                self._inbox_callback(self._camera_trajectories), qos.LATCHED,
                                callback_group=group)
        qos.create_subscription(self, PoseArray, "ptpnet/trajectory_robot",
                                self._inbox_callback(self._robot_trajectories), qos.LATCHED,
                                callback_group=group)
        qos.create_subscription(self, DiagnosticStatus, "ptpnet/execution_status",
                                self._inbox_callback(self._statuses, ms.status_values),
                                qos.DIAGNOSTICS, callback_group=group)
        qos.create_subscription(self, DiagnosticStatus, "sim_arm/pick_result",
                                self._inbox_callback(self._results, ms.status_values),
                                qos.DIAGNOSTICS, callback_group=group)
        qos.create_subscription(self, DiagnosticStatus, "ptpnet/trajectory_rejected",
                                self._inbox_callback(self._rejections, ms.status_values),
                                qos.DIAGNOSTICS, callback_group=group)
        qos.create_subscription(self, DiagnosticStatus, frame_drops.TOPIC,
                                self._inbox_callback(self._drops, ms.status_values),
                                qos.DIAGNOSTICS, callback_group=group)
        self._stop_client = self.create_client(Trigger, "trajectory_streamer/stop",
                                               callback_group=group)
        service = self.create_service(Trigger, "pick_shoe", self._on_pick, callback_group=group)
        plan = self.create_service(Trigger, "plan_shoe", self._on_plan, callback_group=group)
        self.get_logger().info(f"ready: {self.resolve_service_name(service.srv_name)}, "
                               f"{self.resolve_service_name(plan.srv_name)}")

    def _name(self, topic: str) -> str:
        """``topic`` as this node resolves it (``/ptpnet/...`` in the root namespace), for the
        answers, so that they name the topics of a namespaced cell."""
        return self.resolve_topic_name(topic)

    def _inbox_callback(self, inbox: _Inbox, convert: Callable[[Any], Any] | None = None
                        ) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            inbox.put(self.get_clock().now().nanoseconds, msg if convert is None
                      else convert(msg))
        return callback

    def prepare_shutdown(self, wait_s: float = SHUTDOWN_ANSWER_WAIT_S) -> None:
        """Wake a call that is waiting (it answers "shutdown") and give it up to ``wait_s``
        to finish, while the executor can still send its answer (``spin.run_node`` calls
        this before stopping the executor)."""
        for inbox in (self._camera_trajectories, self._robot_trajectories, self._statuses,
                      self._results, self._rejections, self._drops):
            inbox.close()
        deadline = time.monotonic() + wait_s
        while self._busy.locked() and time.monotonic() < deadline:
            threading.Event().wait(0.01)

    def destroy_node(self) -> None:
        # Wake a call that is waiting, so that shutdown never waits out its timeouts.
        self.prepare_shutdown(wait_s=0.0)
        super().destroy_node()

    # -- the service ------------------------------------------------------------------------

    def _on_pick(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        return self._serve(response, execute=True)

    def _on_plan(self, request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        return self._serve(response, execute=False)

    def _serve(self, response: Trigger.Response, execute: bool) -> Trigger.Response:
        service = "/pick_shoe" if execute else "/plan_shoe"
        if not self._busy.acquire(blocking=False):
            response.success = False
            response.message = ("busy: a pick or plan is already running; call again when it "
                                "has answered")
            self.get_logger().warning(f"refused {service}: a pick or plan is already running")
            return response
        try:
            self._calls += 1
            report = self._pick(execute)
        except _ShutdownError:
            report = {"success": False, "outcome": "shutdown",
                      "message": "pick_coordinator is shutting down"}
        finally:
            self._busy.release()
        report["call"] = self._calls
        report["service"] = service
        response.success = bool(report["success"])
        response.message = self._answer_text(report)
        level = ms.OK if response.success else ms.WARN
        self.report_pub.publish(ms.make_status(NODE_NAME, level, response.message, report))
        self._log_answer(response.success, f"{service}: {response.message}")
        return response

    def _log_answer(self, success: bool, message: str) -> None:
        # One call site per severity: rclpy remembers each call site's severity and raises
        # ValueError when one line logs at two (this took the node down at the first failed
        # pick after a successful one).
        if success:
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)

    @staticmethod
    def _answer_text(report: dict) -> str:
        stages = [f"{label} {_format_ms(report[f'{key}_ms'])}" for key, label in STAGES
                  if math.isfinite(report.get(f"{key}_ms", math.nan))]
        text = f"{report['outcome']}: {report['message']}"
        return f"{text} ({', '.join(stages)})" if stages else text

    def _pick(self, execute: bool = True) -> dict:
        """One pick, or with ``execute`` false one plan; returns the report (``success``,
        ``outcome``, ``message``, stamp, the stage latencies ``<stage>_ms`` and deviations)."""
        cfg = self.config
        call_ns = self.get_clock().now().nanoseconds
        report: dict[str, Any] = {"stamp": ""}
        try:
            arrival_ns, trajectory = self._wait_for_trajectory(call_ns)
            arrival_ns, trajectory, camera = self._with_camera_copy(arrival_ns, trajectory)
            stamp_ns = stamp_to_ns(trajectory.header.stamp)
            stamp = ms.stamp_key(trajectory.header.stamp)
            report["stamp"] = stamp
            self._stage_latencies(report, stamp_ns, arrival_ns, camera)
            if len(trajectory.poses) != cfg.n_waypoints:
                raise _PickError("bad_trajectory", f"not executed: the trajectory on "
                                 f"{self._name('ptpnet/trajectory_robot')} has "
                                 f"{len(trajectory.poses)} poses, "
                                 f"expected n_waypoints = {cfg.n_waypoints}")

            publisher = self.execute_pub if execute else self.plan_pub
            if publisher.get_subscription_count() == 0:
                raise _PickError("no_streamer", f"nothing subscribes to {publisher.topic_name}: "
                                                f"is trajectory_streamer running?")
            publisher.publish(trajectory)

            def status_of(*states: str) -> Callable[[dict], bool]:
                return lambda v: v.get("stamp") == stamp and v.get("state") in states

            answered = ms.ACCEPTED if execute else ms.PLANNED
            _, status = self._wait(
                self._statuses, status_of(answered, ms.REFUSED), cfg.accept_timeout_s,
                "no_answer", f"trajectory_streamer did not accept or refuse the trajectory "
                             f"within {cfg.accept_timeout_s:g} s: is it running?")
            # A refusal after planning carries the planning time too (NaN-free sum of both).
            report["ik_timing_ms"] = math.fsum(
                v for v in (ms.float_value(status, "ik_ms"), ms.float_value(status, "timing_ms"))
                if math.isfinite(v)) if "ik_ms" in status else math.nan
            if status["state"] == ms.REFUSED:
                raise _PickError("refused", f"refused by trajectory_streamer: "
                                            f"{status.get('reason', '')}")
            report["planned_deviation_m"] = ms.float_value(status, "max_deviation_m")
            duration = ms.float_value(status, "duration_s")
            if not execute:
                report.update(success=True, outcome="planned", duration_s=duration,
                              max_deviation_m=report["planned_deviation_m"],
                              message=f"a {duration:.2f} s motion "
                                      f"({status.get('setpoints', '?')} setpoints), within "
                                      f"{report['planned_deviation_m'] * 1e3:.2f} mm of the "
                                      f"planned hook path; on "
                                      f"{self._name('ptpnet/planned_joint_trajectory')}; "
                                      f"nothing moved")
                return report
            limit = (duration if math.isfinite(duration) else 0.0) + cfg.execution_margin_s
            try:
                done_ns, final = self._wait(
                    self._statuses, status_of(ms.DONE, ms.ABORTED), limit, "execution_timeout",
                    f"the execution did not end within {limit:.1f} s "
                    f"({duration:.2f} s planned): is the arm publishing /joint_states?")
            except _PickError as exc:
                raise _PickError(exc.outcome, f"{exc} {self._stop_arm()}") from None
            report["execution_ms"] = ms.float_value(final, "stream_s") * 1e3
            report["first_setpoint_ms"] = ms.float_value(final, "first_setpoint_latency_ms")
            if final["state"] == ms.ABORTED:
                raise _PickError("aborted", f"execution aborted: {final.get('reason', '')}")
            if not cfg.expect_judge:
                report.update(success=True, outcome="executed",
                              message=f"executed in {report['execution_ms'] / 1e3:.2f} s",
                              max_deviation_m=report["planned_deviation_m"])
                return report
            result_ns, result = self._wait(
                self._results, lambda v: v.get("stamp") == stamp, cfg.judge_timeout_s,
                "no_result", f"no {self._name('sim_arm/pick_result')} within "
                             f"{cfg.judge_timeout_s:g} s of "
                             f"the end of the execution: is sim_arm running?")
            report["judge_ms"] = (result_ns - done_ns) / 1e6
            report.update(success=result.get("success") == "true",
                          outcome=result.get("outcome", "unknown"),
                          message=result.get("message", ""), shoe=result.get("shoe", ""),
                          max_deviation_m=ms.float_value(result, "max_deviation_m"))
            return report
        except _PickError as exc:
            report.update(success=False, outcome=exc.outcome, message=str(exc))
            return report

    def _stop_arm(self) -> str:
        """Ask trajectory_streamer to bring the arm to rest (bounded); what came of it."""
        if not self._stop_client.service_is_ready():
            return "Could not ask trajectory_streamer to stop: its ~/stop service is not up."
        answered = threading.Event()
        future = self._stop_client.call_async(Trigger.Request())
        future.add_done_callback(lambda _: answered.set())
        if not answered.wait(STOP_WAIT_S) or future.result() is None:
            return f"trajectory_streamer did not answer ~/stop within {STOP_WAIT_S:g} s."
        return f"Asked trajectory_streamer to stop: {future.result().message}."

    def _wait_for_trajectory(self, call_ns: int) -> tuple[int, PoseArray]:
        """The first robot-frame trajectory from a frame newer than the call, ``(arrival_ns,
        msg)``. The inference node publishes none for a frame it rejects (its refined approach
        passes inside the visible shoe), and says so on ``/ptpnet/trajectory_rejected``: after
        ``rejections_to_refuse`` such frames, or at the timeout with one among them, the pick
        fails as ``unsafe_approach`` with the inference node's reason."""
        cfg = self.config

        def newer(values: dict) -> bool:
            return ms.stamp_key_to_ns(values.get("stamp", "")) > call_ns

        deadline = time.monotonic() + cfg.trajectory_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            found = self._robot_trajectories.wait_for(
                lambda m: stamp_to_ns(m.header.stamp) > call_ns,
                min(REJECTION_POLL_S, max(remaining, 0.0)))
            if found is not None:
                return found
            rejected = self._rejections.matching(newer)
            if rejected and (len(rejected) >= cfg.rejections_to_refuse or remaining <= 0):
                raise _PickError("unsafe_approach", f"not executed: the inference node "
                                 f"rejected the {len(rejected)} frame(s) since the call; the "
                                 f"last: {rejected[-1][1].get('reason', '')}")
            dropped = self._drops.matching(newer)
            if dropped and (len(dropped) >= cfg.drops_to_refuse or remaining <= 0):
                last = dropped[-1][1]
                raise _PickError("frame_dropped", f"no trajectory: the perception chain "
                                 f"dropped the {len(dropped)} frame(s) since the call; the "
                                 f"last, in {last.get('node', '?')}: {last.get('reason', '')}")
            if remaining <= 0:
                raise _PickError("no_trajectory", f"no trajectory from "
                                                  f"{self._name('ptpnet/trajectory_robot')} "
                                                  f"within {cfg.trajectory_timeout_s:g} s: is "
                                                  f"the inference node running?")

    def _wait(self, inbox: _Inbox, match: Callable[[Any], bool], timeout_s: float,
              outcome: str, message: str) -> tuple[int, Any]:
        found = inbox.wait_for(match, timeout_s)
        if found is None:
            raise _PickError(outcome, message)
        return found

    def _with_camera_copy(self, arrival_ns: int, trajectory: PoseArray
                          ) -> tuple[int, PoseArray, tuple[int, PoseArray] | None]:
        """The robot-frame trajectory to execute and the camera-frame one it was made from,
        ``(arrival_ns, trajectory, camera)``; ``camera`` is ``(arrival_ns, msg)`` or None.

        The two come from different processes, so under load the camera-frame copy may arrive
        here a little after the robot-frame one: it is waited for, up to
        ``CAMERA_COPY_WAIT_S``. A subscription that matched late misses the first copies
        altogether, and both subscriptions keep only the last message (``qos.LATCHED``), so
        a busy node can also miss either copy of a later frame. So the earliest robot-frame
        trajectory from this frame on whose camera-frame copy was also heard is taken (the
        camera streams, so it is a frame or two later), and the pick still has its stage
        latencies. Without any such pair, the first one is executed all the same.
        """
        stamp_ns = stamp_to_ns(trajectory.header.stamp)
        deadline = time.monotonic() + CAMERA_COPY_WAIT_S
        while True:
            cameras = {stamp_to_ns(entry[1].header.stamp): entry
                       for entry in self._camera_trajectories.matching(
                           lambda m: stamp_to_ns(m.header.stamp) >= stamp_ns)}
            # The given trajectory is in its inbox too: with its copy heard, it is the pair.
            heard = frozenset(cameras)
            paired = self._robot_trajectories.matching(
                lambda m, heard=heard: stamp_to_ns(m.header.stamp) in heard)
            if paired:
                later = min(paired, key=lambda entry: stamp_to_ns(entry[1].header.stamp))
                return later[0], later[1], cameras[stamp_to_ns(later[1].header.stamp)]
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return arrival_ns, trajectory, None
            # Either copy may come next, on either inbox: look again shortly.
            self._camera_trajectories.wait_for(
                lambda m, heard=heard: stamp_to_ns(m.header.stamp) >= stamp_ns
                and stamp_to_ns(m.header.stamp) not in heard,
                min(CAMERA_PAIR_POLL_S, remaining))

    @staticmethod
    def _stage_latencies(report: dict, stamp_ns: int, robot_arrival_ns: int,
                         camera: tuple[int, PoseArray] | None) -> None:
        """Image → trajectory (the camera-frame trajectory's arrival) and trajectory → robot
        frame (from there to the robot-frame one), when the camera-frame one was heard.

        The two copies come from two processes over two subscriptions, so under load the
        robot-frame one, made from the other, can be heard first. The camera-frame trajectory
        existed by then, so it counts as ready at the earlier of the two arrivals, and the
        transform stage is 0 ms rather than negative; the two stages always add up to
        image → robot frame."""
        report["image_to_robot_ms"] = (robot_arrival_ns - stamp_ns) / 1e6
        if camera is None:
            report["image_to_trajectory_ms"] = math.nan
            report["trajectory_to_robot_ms"] = math.nan
            return
        ready_ns = min(camera[0], robot_arrival_ns)
        report["image_to_trajectory_ms"] = (ready_ns - stamp_ns) / 1e6
        report["trajectory_to_robot_ms"] = (robot_arrival_ns - ready_ns) / 1e6


def _format_ms(value: float) -> str:
    return f"{value / 1e3:.2f} s" if value >= 1000.0 else f"{value:.0f} ms"


def main(args: list[str] | None = None) -> int:
    # Threads: one for a waiting call, one to answer a second call "busy", two for the
    # subscriptions that deliver what the waiting call needs.
    return run_node(PickCoordinator, NODE_NAME, args=args, threads=4)


if __name__ == "__main__":
    sys.exit(main())
