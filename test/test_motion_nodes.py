"""The motion half of the cell, node by node, in one process on a private ROS context:
``trajectory_streamer`` (refusals with their reasons and nothing streamed; a reachable
trajectory as JTC-shaped JointTrajectory and every setpoint exactly once, checked against the
core IK + timing; busy; stale joint states; ``~/stop`` to rest within the limits),
``sim_arm`` (the lag recurrence, bad setpoints dropped; its verdict against the core judge on
the path it published) and ``pick_coordinator``
(busy at once, a bounded clear failure, only a trajectory newer than the call, the arm stopped
when an execution outlasts its plan, a whole pick with its stage latencies)."""

from __future__ import annotations

import itertools
import json
import math
import re
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ptpnet_core.benchmarks.motion import pick_waypoints
from ptpnet_core.kinematics import RobotModel
from ptpnet_core.se3 import make_transform, rot_z
from ptpnet_core.timing import REFERENCE_SAG_M, time_joint_path
from ptpnet_ros import frame_drops, pick_coordinator, qos
from ptpnet_ros import motion_status as ms
from ptpnet_ros.conversions import matrices_to_pose_array, ns_to_stamp, stamp_to_ns
from ptpnet_ros.params import as_overrides
from ptpnet_ros.pick_coordinator import PickCoordinator
from ptpnet_ros.sim_arm import (
    JOINT_STATE_QOS,
    SimArm,
    distance_to_polyline,
    planned_tool_paths,
)
from ptpnet_ros.trajectory_streamer import COMMAND_QOS, SETPOINT_QOS, TrajectoryStreamer

WAIT_S = 20.0


class Recorder:
    """Every message of one subscription, for the test thread to wait on (bounded)."""

    def __init__(self, convert: Callable | None = None) -> None:
        self._cond = threading.Condition()
        self._items: list = []
        self._convert = convert

    def __call__(self, msg) -> None:
        with self._cond:
            self._items.append(msg if self._convert is None else self._convert(msg))
            self._cond.notify_all()

    @property
    def items(self) -> list:
        with self._cond:
            return list(self._items)

    def wait_for(self, match: Callable, what: str, timeout_s: float = WAIT_S):
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for item in self._items:
                    if match(item):
                        return item
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(f"no {what} within {timeout_s} s; got "
                                         f"{self._items[-5:]}")
                self._cond.wait(remaining)


class Graph:
    """Each node spun by an executor of its own in a thread of its own, as the separate
    processes of the cell spin them (one executor serving every node here would make each of
    its wake-ups walk all their entities, too slow for two 125 Hz loops on a busy machine);
    the test thread only publishes, calls and waits."""

    def __init__(self, context) -> None:
        self.context = context
        self._spinning: dict[Node, tuple] = {}
        self.probe = self.add(Node("motion_test_probe", context=context))

    def add(self, node: Node, threads: int = 1) -> Node:
        executor = (SingleThreadedExecutor(context=self.context) if threads == 1
                    else MultiThreadedExecutor(num_threads=threads, context=self.context))
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        self._spinning[node] = (executor, thread)
        return node

    def remove(self, node: Node) -> None:
        executor, thread = self._spinning.pop(node)
        executor.shutdown()
        thread.join(timeout=5.0)
        node.destroy_node()

    def record(self, msg_type, topic: str, qos_profile, convert: Callable | None = None
               ) -> Recorder:
        recorder = Recorder(convert)
        self.probe.create_subscription(msg_type, topic, recorder, qos_profile)
        return recorder

    def wait_matched(self, publisher, timeout_s: float = WAIT_S) -> None:
        """Wait (bounded) until ``publisher`` has a subscriber, so nothing is published into
        the void while discovery is still going on."""
        deadline = time.monotonic() + timeout_s
        while publisher.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                raise AssertionError(f"nobody subscribed to {publisher.topic_name}")
            threading.Event().wait(0.01)

    def close(self) -> None:
        for node in list(self._spinning)[::-1]:
            self.remove(node)


@pytest.fixture
def graph(ros_context):
    g = Graph(ros_context)
    try:
        yield g
    finally:
        g.close()


@pytest.fixture(scope="module")
def robot():
    return RobotModel.from_config()


#: The streamer's stale /joint_states limit in the tests that run whole motions. Here every node
#: shares one interpreter (and its GIL and garbage collector) with the whole suite; on CI one
#: pause of 0.86 s between two joint states aborted a pick whose verdict the test was about.
#: Staleness itself has its own tests, at 0.2 s.
IN_PROCESS_STATE_TIMEOUT_S = 5.0
#: The coordinator's allowed overrun of a whole motion in those tests. The streamer sends one
#: setpoint a tick, and with four nodes' executors sharing one GIL the 125 Hz ticks come late:
#: on 2026-12-24, in one working tree (not in a fresh clone), a 3.92 s plan took 10 to 60 s,
#: and the pick failed on the coordinator's 5 s margin before its verdict, which the test is
#: about, came. Overruns have their own test (the stale-state abort); the cell runs each
#: node in its own process.
IN_PROCESS_EXECUTION_MARGIN_S = 120.0
#: ... and the arm's fallback end of a motion without setpoints (10 s at 125 Hz).
IN_PROCESS_MOTION_END_PERIODS = 1250


def streamer(graph: Graph, **params) -> TrajectoryStreamer:
    return graph.add(TrajectoryStreamer(context=graph.context,
                                        parameter_overrides=as_overrides(params)))


def arm(graph: Graph, **params) -> SimArm:
    return graph.add(SimArm(context=graph.context, parameter_overrides=as_overrides(params)))


def statuses(graph: Graph) -> Recorder:
    return graph.record(DiagnosticStatus, "/ptpnet/execution_status", qos.DIAGNOSTICS,
                        ms.status_values)


def now_stamp(node: Node) -> Time:
    return node.get_clock().now().to_msg()


def state_of(recorder: Recorder, stamp: Time, *states: str, timeout_s: float = WAIT_S) -> dict:
    key = ms.stamp_key(stamp)
    return recorder.wait_for(lambda v: v.get("stamp") == key and v.get("state") in states,
                             f"status {states} for {key}", timeout_s)


def wait_joint_states(graph: Graph, node: TrajectoryStreamer) -> None:
    """Until the streamer has heard the arm (bounded)."""
    deadline = time.monotonic() + WAIT_S
    while node._joint_state_age() > 0.1:
        assert time.monotonic() < deadline, "the streamer never heard /joint_states"
        threading.Event().wait(0.01)


# -- trajectory_streamer ----------------------------------------------------------------------

def test_streamer_refuses_with_the_reason_and_streams_nothing(graph, robot):
    node = streamer(graph)
    status = statuses(graph)
    setpoints = graph.record(Float64MultiArray, "/forward_position_controller/commands",
                             SETPOINT_QOS)
    plans = graph.record(JointTrajectory, "/ptpnet/joint_trajectory", qos.LATCHED)
    pub = graph.probe.create_publisher(PoseArray, "/ptpnet/execute_trajectory", COMMAND_QOS)
    graph.wait_matched(pub)
    W = pick_waypoints()

    stamp = now_stamp(graph.probe)
    pub.publish(matrices_to_pose_array(W, "base_link", stamp))
    refused = state_of(status, stamp, ms.REFUSED, ms.ACCEPTED)
    assert refused["state"] == ms.REFUSED
    assert "no fresh /joint_states (last one never" in refused["reason"]

    arm(graph, judge=False)
    wait_joint_states(graph, node)
    cases = []
    far = W.copy()
    far[:, 0, 3] += 3.0
    cases.append((matrices_to_pose_array(far, "base_link", now_stamp(graph.probe)),
                  ["IK failed: waypoint 0 of 9", "is unreachable: out of reach"]))
    wrong_frame = matrices_to_pose_array(W, "camera_color_optical_frame",
                                         ns_to_stamp(stamp_to_ns(stamp) + 1))
    cases.append((wrong_frame, ["in frame 'camera_color_optical_frame', expected 'base_link'"]))
    nan = matrices_to_pose_array(W, "base_link", ns_to_stamp(stamp_to_ns(stamp) + 2))
    nan.poses[4].position.y = math.nan
    cases.append((nan, ["bad trajectory: pose 4 holds NaN or inf"]))
    short = matrices_to_pose_array(W[:1], "base_link", ns_to_stamp(stamp_to_ns(stamp) + 3))
    cases.append((short, ["needs at least 2 poses, got 1"]))
    for msg, expected in cases:
        pub.publish(msg)
        refused = state_of(status, msg.header.stamp, ms.REFUSED, ms.ACCEPTED)
        assert refused["state"] == ms.REFUSED
        for text in expected:
            assert text in refused["reason"], refused["reason"]
    assert not node.executing
    # The streamer publishes setpoints and the plan in the callback that accepts, so after the
    # refusals have been reported, none can be on the way.
    assert setpoints.items == [] and plans.items == []


def test_streamer_streams_every_setpoint_once_with_a_jtc_trajectory(graph, robot):
    node = streamer(graph, joint_state_timeout_s=IN_PROCESS_STATE_TIMEOUT_S)
    sim = arm(graph, judge=False)
    status = statuses(graph)
    setpoints = graph.record(Float64MultiArray, "/forward_position_controller/commands",
                             SETPOINT_QOS, lambda m: np.array(m.data))
    plans = graph.record(JointTrajectory, "/ptpnet/joint_trajectory", qos.LATCHED)
    pub = graph.probe.create_publisher(PoseArray, "/ptpnet/execute_trajectory", COMMAND_QOS)
    graph.wait_matched(pub)
    wait_joint_states(graph, node)
    W = pick_waypoints()
    stamp = now_stamp(graph.probe)
    pub.publish(matrices_to_pose_array(W, "base_link", stamp))
    accepted = state_of(status, stamp, ms.ACCEPTED, ms.REFUSED)
    assert accepted["state"] == ms.ACCEPTED, accepted

    # A second trajectory while the first executes is refused, and the first goes on.
    second = ns_to_stamp(stamp_to_ns(stamp) + 1)
    pub.publish(matrices_to_pose_array(W, "base_link", second))
    busy = state_of(status, second, ms.REFUSED, ms.ACCEPTED)
    assert busy["state"] == ms.REFUSED
    assert busy["reason"].startswith(f"busy: still executing the trajectory stamped "
                                     f"{ms.stamp_key(stamp)}")

    done = state_of(status, stamp, ms.DONE, ms.ABORTED)
    assert done["state"] == ms.DONE, done
    plan = plans.wait_for(lambda m: True, "joint trajectory")
    # What a JointTrajectoryController takes: start now, named joints, timed full points.
    assert (plan.header.stamp.sec, plan.header.stamp.nanosec) == (0, 0)
    assert tuple(plan.joint_names) == robot.joint_names
    times = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                      for p in plan.points])
    assert np.allclose(times, np.arange(len(times)) / 125.0, atol=1e-9)
    for point in plan.points:
        assert len(point.positions) == len(point.velocities) == len(point.accelerations) == 6

    # The same plan as the core's IK + timing from the state the arm was in (home).
    reference = time_joint_path(robot.solve_trajectory_ik(W, sim.home), robot.limits)
    positions = np.array([p.positions for p in plan.points])
    assert positions.shape == reference.positions.shape
    assert np.allclose(positions, reference.positions, atol=1e-9)
    assert np.allclose([p.velocities for p in plan.points], reference.velocities, atol=1e-9)
    assert np.allclose([p.accelerations for p in plan.points], reference.accelerations,
                       atol=1e-9)

    # Every setpoint exactly once, in order, the first at the current position.
    streamed = np.array(setpoints.items)
    assert streamed.shape == positions.shape
    assert np.array_equal(streamed, positions)
    assert np.allclose(streamed[0], sim.home, atol=1e-12)
    assert int(done["sent"]) == int(accepted["setpoints"]) == len(positions)
    # Status values carry 6 significant digits.
    assert float(accepted["duration_s"]) == pytest.approx(reference.duration_s, rel=1e-5)
    assert float(accepted["max_deviation_m"]) <= 0.005
    assert float(done["first_setpoint_latency_ms"]) > 0
    for key in ("ik_ms", "timing_ms"):
        assert float(accepted[key]) > 0


def test_streamer_plans_without_moving_on_a_plan_request(graph, robot):
    """``/ptpnet/plan_trajectory``: the same IK and timing as an execution, published on
    ``/ptpnet/planned_joint_trajectory`` (not where a JointTrajectoryController listens) with
    a ``planned`` status; no setpoint goes out and the arm stays where it is. An unreachable
    one is refused with the reason, as for an execution."""
    node = streamer(graph, joint_state_timeout_s=IN_PROCESS_STATE_TIMEOUT_S)
    sim = arm(graph, judge=False)
    status = statuses(graph)
    setpoints = graph.record(Float64MultiArray, "/forward_position_controller/commands",
                             SETPOINT_QOS, lambda m: np.array(m.data))
    planned = graph.record(JointTrajectory, "/ptpnet/planned_joint_trajectory", qos.LATCHED)
    for_jtc = graph.record(JointTrajectory, "/ptpnet/joint_trajectory", qos.LATCHED)
    pub = graph.probe.create_publisher(PoseArray, "/ptpnet/plan_trajectory", COMMAND_QOS)
    graph.wait_matched(pub)
    wait_joint_states(graph, node)
    W = pick_waypoints()
    stamp = now_stamp(graph.probe)
    pub.publish(matrices_to_pose_array(W, "base_link", stamp))
    answer = state_of(status, stamp, ms.PLANNED, ms.REFUSED, ms.ACCEPTED)
    assert answer["state"] == ms.PLANNED, answer
    plan = planned.wait_for(lambda m: True, "the planned joint trajectory")
    reference = time_joint_path(robot.solve_trajectory_ik(W, sim.home), robot.limits)
    positions = np.array([p.positions for p in plan.points])
    assert np.allclose(positions, reference.positions, atol=1e-9)
    assert int(answer["setpoints"]) == len(reference.times)
    assert float(answer["duration_s"]) == pytest.approx(reference.duration_s, rel=1e-5)
    assert float(answer["ik_ms"]) > 0 and float(answer["timing_ms"]) > 0
    threading.Event().wait(0.3)
    assert setpoints.items == [] and for_jtc.items == [] and not node.executing

    # Out of reach: refused with the IK's reason, nothing published.
    far = W.copy()
    far[:, 0, 3] += 2.0
    stamp2 = ns_to_stamp(stamp_to_ns(stamp) + 1)
    pub.publish(matrices_to_pose_array(far, "base_link", stamp2))
    refused = state_of(status, stamp2, ms.PLANNED, ms.REFUSED)
    assert refused["state"] == ms.REFUSED and refused["reason"].startswith("IK failed"), refused
    assert len(planned.items) == 1 and setpoints.items == []


def test_a_slow_plan_is_not_mistaken_for_stale_joint_states(graph):
    # IK + timing block the streamer's executor (half a second on a loaded 2-core machine):
    # no /joint_states can be heard meanwhile, though the arm keeps publishing. The stream
    # must judge the arm by the states that queued, not by its own deafness.
    node = streamer(graph, joint_state_timeout_s=0.2)
    solve = node.robot.solve_trajectory_ik

    def slow_solve(*args, **kwargs):
        time.sleep(0.45)
        return solve(*args, **kwargs)

    node.robot.solve_trajectory_ik = slow_solve
    arm(graph, judge=False)
    status = statuses(graph)
    pub = graph.probe.create_publisher(PoseArray, "/ptpnet/execute_trajectory", COMMAND_QOS)
    graph.wait_matched(pub)
    wait_joint_states(graph, node)
    stamp = now_stamp(graph.probe)
    pub.publish(matrices_to_pose_array(pick_waypoints(), "base_link", stamp))
    accepted = state_of(status, stamp, ms.ACCEPTED, ms.REFUSED)
    assert accepted["state"] == ms.ACCEPTED, accepted
    assert float(accepted["ik_ms"]) >= 450
    done = state_of(status, stamp, ms.DONE, ms.ABORTED)
    assert done["state"] == ms.DONE, done
    assert int(done["sent"]) == int(accepted["setpoints"])


def test_streamer_stops_when_joint_states_go_stale(graph):
    node = streamer(graph, joint_state_timeout_s=0.2)
    sim = arm(graph, judge=False)
    status = statuses(graph)
    setpoints = graph.record(Float64MultiArray, "/forward_position_controller/commands",
                             SETPOINT_QOS)
    pub = graph.probe.create_publisher(PoseArray, "/ptpnet/execute_trajectory", COMMAND_QOS)
    graph.wait_matched(pub)
    wait_joint_states(graph, node)
    stamp = now_stamp(graph.probe)
    pub.publish(matrices_to_pose_array(pick_waypoints(), "base_link", stamp))
    accepted = state_of(status, stamp, ms.ACCEPTED, ms.REFUSED)
    assert accepted["state"] == ms.ACCEPTED
    setpoints.wait_for(lambda m: True, "a setpoint")
    graph.remove(sim)
    aborted = state_of(status, stamp, ms.DONE, ms.ABORTED)
    assert aborted["state"] == ms.ABORTED
    assert "/joint_states went stale" in aborted["reason"]
    assert "limit 0.2 s" in aborted["reason"]
    assert 0 < int(aborted["sent"]) < int(accepted["setpoints"])
    assert not node.executing
    count = len(setpoints.items)
    assert count == int(aborted["sent"])


def stop_call(client) -> Trigger.Response:
    future, done = call(client)
    assert done.wait(WAIT_S), "~/stop did not answer"
    return future.result()


def test_stop_brings_the_arm_to_rest_within_the_limits_and_the_streamer_serves_on(graph, robot):
    node = streamer(graph, joint_state_timeout_s=IN_PROCESS_STATE_TIMEOUT_S)
    arm(graph, judge=False)
    status = statuses(graph)
    setpoints = graph.record(Float64MultiArray, "/forward_position_controller/commands",
                             SETPOINT_QOS, lambda m: np.array(m.data))
    plans = graph.record(JointTrajectory, "/ptpnet/joint_trajectory", qos.LATCHED)
    pub = graph.probe.create_publisher(PoseArray, "/ptpnet/execute_trajectory", COMMAND_QOS)
    client = graph.probe.create_client(Trigger, "/trajectory_streamer/stop")
    assert client.wait_for_service(timeout_sec=WAIT_S)
    graph.wait_matched(pub)
    wait_joint_states(graph, node)

    idle = stop_call(client)
    assert idle.success and idle.message == "nothing to stop: no trajectory is executing"

    stamp = now_stamp(graph.probe)
    pub.publish(matrices_to_pose_array(pick_waypoints(), "base_link", stamp))
    accepted = state_of(status, stamp, ms.ACCEPTED, ms.REFUSED)
    assert accepted["state"] == ms.ACCEPTED, accepted
    plan = plans.wait_for(lambda m: True, "the joint trajectory")
    planned = np.array([p.positions for p in plan.points])
    velocities = np.array([p.velocities for p in plan.points])
    # Stop in the middle of the hook path, where the arm moves.
    middle = len(planned) // 2
    deadline = time.monotonic() + WAIT_S * 6
    while len(setpoints.items) < middle:
        assert time.monotonic() < deadline, "the streamer did not get half way"
        threading.Event().wait(0.005)
    answer = stop_call(client)
    assert answer.success, answer.message
    assert answer.message.startswith(f"stopping the trajectory stamped {ms.stamp_key(stamp)}")
    again = stop_call(client)
    assert again.message.startswith("already stopping") or again.message.startswith("nothing")

    aborted = state_of(status, stamp, ms.DONE, ms.ABORTED)
    assert aborted["state"] == ms.ABORTED
    assert aborted["reason"].startswith("stopped on request after ")
    at = int(aborted["reason"].split("after ")[1].split(" of")[0])
    assert middle <= at < len(planned)
    assert np.abs(velocities[at - 1]).max() > 0.05  # it was moving when stopped
    streamed = np.array(setpoints.items)
    assert len(streamed) == int(aborted["sent"]) > at
    # The plan up to the stop, then the stop the core computes from the last state sent.
    assert np.array_equal(streamed[:at], planned[:at])
    stop_plan = plans.wait_for(lambda m: len(m.points) == len(streamed) - at, "the stop")
    assert np.allclose([p.positions for p in stop_plan.points], streamed[at:], atol=1e-12)
    assert np.allclose(stop_plan.points[-1].velocities, 0.0)
    # Within the velocity limits at every step, and at rest at the end.
    dt = 1.0 / 125.0
    steps = np.abs(np.diff(streamed, axis=0)) / dt
    assert (steps <= robot.limits.velocity * 1.001 + 1e-9).all()
    assert np.abs(streamed[-1] - streamed[-2]).max() / dt < 0.01
    assert not node.executing

    # The streamer takes the next trajectory as usual.
    assert stop_call(client).message == "nothing to stop: no trajectory is executing"
    wait_joint_states(graph, node)
    later = ns_to_stamp(stamp_to_ns(now_stamp(graph.probe)) + 1)
    pub.publish(matrices_to_pose_array(pick_waypoints(), "base_link", later))
    assert state_of(status, later, ms.ACCEPTED, ms.REFUSED)["state"] == ms.ACCEPTED
    assert stop_call(client).success
    assert state_of(status, later, ms.DONE, ms.ABORTED)["state"] == ms.ABORTED


# -- sim_arm ----------------------------------------------------------------------------------

def test_sim_arm_follows_through_its_lag_and_drops_bad_setpoints(graph):
    tau, rate = 0.05, 125.0
    # One step to the target, which the limit check would refuse (see the test below).
    sim = arm(graph, judge=False, lag_time_constant_s=tau, control_rate_hz=rate,
              enforce_limits=False)
    states = graph.record(JointState, "/joint_states", JOINT_STATE_QOS,
                          lambda m: (tuple(m.name), np.array(m.position)))
    pub = graph.probe.create_publisher(Float64MultiArray, "/forward_position_controller/commands",
                                       SETPOINT_QOS)
    graph.wait_matched(pub)
    states.wait_for(lambda s: True, "a joint state")
    target = sim.home + np.array([0.1, -0.05, 0.02, 0.0, 0.03, -0.2])
    pub.publish(Float64MultiArray(data=[0.0, math.nan, 0.0, 0.0, 0.0, 0.0]))
    pub.publish(Float64MultiArray(data=[0.0] * 5))
    pub.publish(Float64MultiArray(data=target.tolist()))
    states.wait_for(lambda s: np.abs(s[1] - target).max() < 0.5 * np.abs(target - sim.home).max(),
                    "the arm half way to the target")
    rows = states.items
    assert all(names == sim.joint_names for names, _ in rows)
    q = np.array([r[1] for r in rows])
    assert np.isfinite(q).all()
    moving = np.flatnonzero(np.abs(q - sim.home).max(axis=1) > 0)
    first = int(moving[0])
    # Before the good setpoint, the bad ones changed nothing.
    assert np.array_equal(q[:first], np.broadcast_to(sim.home, (first, 6)))
    # From then on, the distance to the command shrinks by exp(-dt/tau) every period.
    decay = math.exp(-1.0 / (rate * tau))
    error = target - q[first - 1:]
    assert len(error) >= 3
    assert np.allclose(error[1:], decay * error[:-1], atol=1e-12)


def test_sim_arm_stops_on_a_setpoint_beyond_the_limits_and_serves_the_next_motion(graph,
                                                                                     robot):
    """A setpoint outside the position limits, or a step faster than the velocity limits allow
    in one setpoint period, is a protective stop: the arm holds its last command, refuses the
    rest of the motion, and reports it as ``arm_fault`` naming the joint; the next motion runs
    and is judged as usual."""
    rate = 125.0
    limits = robot.limits
    step = 0.5 * limits.velocity / rate  # half the fastest step: allowed
    # A home half a step inside wrist_3's upper limit, so that one step leaves it.
    home = robot.home.copy()
    home[5] = limits.upper[5] - 0.5 * step[5]
    sim = arm(graph, judge=True, motion_end_periods=10, setpoint_rate_hz=rate,
              home=home.tolist())
    assert np.array_equal(sim.home, home)
    results = graph.record(DiagnosticStatus, "/sim_arm/pick_result", qos.DIAGNOSTICS,
                           ms.status_values)
    states = graph.record(JointState, "/joint_states", JOINT_STATE_QOS,
                          lambda m: np.array(m.position))
    scene_pub = graph.probe.create_publisher(String, "/sim/scene", qos.LATCHED)
    scene_pub.publish(String(data=json.dumps({
        "shoe": "pump_000", "T_W_shoe": make_transform(rot_z(0.1), [0.5, 0.0, 0.0]).tolist(),
        "seed": 0})))
    pub = graph.probe.create_publisher(Float64MultiArray, "/forward_position_controller/commands",
                                       SETPOINT_QOS)
    graph.wait_matched(pub)
    states.wait_for(lambda q: True, "a joint state")
    down = np.array([1.0, 1.0, 1.0, 1.0, 1.0, -1.0]) * step  # away from wrist_3's limit

    def motion(setpoints: list[np.ndarray], what: str) -> tuple[dict, np.ndarray]:
        """Publish the setpoints (fewer than the queues' depth of 10) and wait for the
        verdict; returns it with the joint states published meanwhile."""
        seen_results, seen_states = len(results.items), len(states.items)
        for q in setpoints:
            pub.publish(Float64MultiArray(data=q.tolist()))
        deadline = time.monotonic() + 60.0
        while len(results.items) <= seen_results:
            assert time.monotonic() < deadline, f"no {what} within 60 s"
            threading.Event().wait(0.01)
        return results.items[seen_results], np.array(states.items[seen_states:])

    # Two allowed steps, then the elbow jumps 0.2 rad in one 8 ms period, then more steps.
    good = [home + k * down for k in (1, 2)]
    jump = good[-1] + np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    result, q = motion([*good, jump, jump + down, jump + 2 * down], "the jump's verdict")
    assert result["outcome"] == "arm_fault" and result["success"] == "false", result
    assert "elbow_joint" in result["message"] and "velocity limit" in result["message"], result
    # The arm never went past the last allowed setpoint (and went home once the motion ended).
    assert np.abs(q - home).max(axis=0)[2] <= 2 * step[2] + 1e-12
    assert np.allclose(q[-1], home)

    # One allowed step over wrist_3's upper limit.
    result, q = motion([home + 0.5 * down, home - down], "the out-of-limits verdict")
    assert result["outcome"] == "arm_fault", result
    assert "wrist_3_joint" in result["message"] and "outside its limits" in result["message"]
    assert q[:, 5].max() <= limits.upper[5]

    # The faults were the motions', not the arm's: an allowed motion is judged as a pick.
    result, _ = motion([home + k * down for k in (1, 2, 3)], "an allowed motion's verdict")
    assert result["outcome"] not in ("arm_fault", "no_scene"), result
    assert result["shoe"] == "pump_000"


def test_sim_arm_checks_the_steps_at_the_rate_the_streamer_announces(graph, robot):
    """Steps that a 50 Hz stream may make are a fault at sim_arm's default 125 Hz, and not
    once the streamer's ``accepted`` status says the motion runs at 50 Hz."""
    sim = arm(graph, judge=True, motion_end_periods=10)
    results = graph.record(DiagnosticStatus, "/sim_arm/pick_result", qos.DIAGNOSTICS,
                           ms.status_values)
    scene_pub = graph.probe.create_publisher(String, "/sim/scene", qos.LATCHED)
    scene_pub.publish(String(data=json.dumps({
        "shoe": "pump_000", "T_W_shoe": make_transform(rot_z(0.1), [0.5, 0.0, 0.0]).tolist(),
        "seed": 0})))
    status_pub = graph.probe.create_publisher(DiagnosticStatus, "/ptpnet/execution_status",
                                              qos.DIAGNOSTICS)
    pub = graph.probe.create_publisher(Float64MultiArray, "/forward_position_controller/commands",
                                       SETPOINT_QOS)
    graph.wait_matched(pub)
    graph.wait_matched(status_pub)
    deadline = time.monotonic() + 60.0
    while sim.scene is None:
        assert time.monotonic() < deadline, "sim_arm never loaded the scene"
        threading.Event().wait(0.01)
    step = 0.8 * robot.limits.velocity / 50.0  # within the limits at 50 Hz, not at 125 Hz
    assert (step > robot.limits.velocity / 125.0 * 1.05).all()

    def motion(announce: float | None, stamp: str) -> dict:
        seen = len(results.items)
        if announce is not None:
            status_pub.publish(ms.make_status("trajectory_streamer", ms.OK, "accepted", {
                "state": ms.ACCEPTED, "stamp": stamp, "control_rate_hz": announce}))
            threading.Event().wait(0.2)
        for k in (1, 2, 3):
            pub.publish(Float64MultiArray(data=(sim.home - k * step).tolist()))
        deadline = time.monotonic() + 60.0
        while len(results.items) <= seen:
            assert time.monotonic() < deadline, "no verdict within 60 s"
            threading.Event().wait(0.01)
        return results.items[seen]

    assert motion(None, "")["outcome"] == "arm_fault"
    assert motion(50.0, "1.000000000")["outcome"] != "arm_fault"
    # The announced rate is that motion's: the next one without it is checked at 125 Hz.
    assert motion(None, "")["outcome"] == "arm_fault"


def test_sim_arm_judges_a_motion_against_the_scene_it_began_in(graph):
    """A reset while the arm moves (``ptpnet pick --reset`` beside a running pick) changes the
    scene for the next motion, not the verdict of this one."""
    sim = arm(graph, judge=True, motion_end_periods=25)
    results = graph.record(DiagnosticStatus, "/sim_arm/pick_result", qos.DIAGNOSTICS,
                           ms.status_values)
    scene_pub = graph.probe.create_publisher(String, "/sim/scene", qos.LATCHED)
    pub = graph.probe.create_publisher(Float64MultiArray, "/forward_position_controller/commands",
                                       SETPOINT_QOS)
    graph.wait_matched(pub)

    def scene(shoe: str) -> None:
        scene_pub.publish(String(data=json.dumps({
            "shoe": shoe, "T_W_shoe": make_transform(rot_z(0.1), [0.5, 0.0, 0.0]).tolist(),
            "seed": 0})))
        deadline = time.monotonic() + 60.0
        while sim.scene is None or sim.scene["name"] != shoe:
            assert time.monotonic() < deadline, f"sim_arm never loaded {shoe}"
            threading.Event().wait(0.01)

    scene("pump_000")
    step = np.full(6, 0.002)
    pub.publish(Float64MultiArray(data=(sim.home + step).tolist()))
    scene("sneaker_000")  # loaded while the motion goes on
    pub.publish(Float64MultiArray(data=(sim.home + 2 * step).tolist()))
    result = results.wait_for(lambda v: True, "the motion's verdict", 60.0)
    assert result["shoe"] == "pump_000", result


def test_sim_arm_rides_out_a_pause_in_the_setpoints(graph):
    """A loaded machine delays the streamer's setpoints by tenths of a second; the arm must not
    take that for the end of the motion (judging half a pick and jumping home)."""
    sim = arm(graph, judge=False, enforce_limits=False)
    states = graph.record(JointState, "/joint_states", JOINT_STATE_QOS,
                          lambda m: np.array(m.position))
    pub = graph.probe.create_publisher(Float64MultiArray, "/forward_position_controller/commands",
                                       SETPOINT_QOS)
    graph.wait_matched(pub)
    states.wait_for(lambda q: True, "a joint state")
    target = sim.home + np.array([0.1, -0.05, 0.02, 0.0, 0.03, -0.2])
    pub.publish(Float64MultiArray(data=target.tolist()))
    states.wait_for(lambda q: np.allclose(q, target), "the arm at the target")
    arrived = len(states.items)
    threading.Event().wait(0.4)
    paused = np.array(states.items[arrived:])
    assert len(paused) > 10 and np.allclose(paused, target), "a 0.4 s pause ended the motion"
    # Once the setpoints have stopped for good, the motion ends and the arm goes home.
    deadline = time.monotonic() + 5.0
    while not np.allclose(states.items[-1], sim.home):
        assert time.monotonic() < deadline, "the arm did not go home after the motion ended"
        threading.Event().wait(0.01)


def test_sim_arm_judges_its_first_motion_against_a_scene_that_comes_late(graph):
    """Right after start-up the latched scene can reach the arm after its first motion ended;
    the judgement waits for it instead of reporting that there is no scene."""
    sim = arm(graph, motion_end_periods=10, enforce_limits=False)
    results = graph.record(DiagnosticStatus, "/sim_arm/pick_result", qos.DIAGNOSTICS,
                           ms.status_values)
    states = graph.record(JointState, "/joint_states", JOINT_STATE_QOS,
                          lambda m: np.array(m.position))
    pub = graph.probe.create_publisher(Float64MultiArray, "/forward_position_controller/commands",
                                       SETPOINT_QOS)
    graph.wait_matched(pub)
    states.wait_for(lambda q: True, "a joint state")
    target = sim.home + np.array([0.05, -0.05, 0.02, 0.0, 0.03, -0.1])
    pub.publish(Float64MultiArray(data=target.tolist()))
    states.wait_for(lambda q: np.allclose(q, target), "the arm at the target")
    deadline = time.monotonic() + WAIT_S
    while not np.allclose(states.items[-1], sim.home):  # the motion has ended
        assert time.monotonic() < deadline, "the motion did not end"
        threading.Event().wait(0.01)
    threading.Event().wait(0.3)
    assert sim.scene is None and not results.items
    scene_pub = graph.probe.create_publisher(String, "/sim/scene", qos.LATCHED)
    scene_pub.publish(String(data=json.dumps({
        "shoe": "pump_000", "T_W_shoe": make_transform(rot_z(0.1), [0.5, 0.0, 0.0]).tolist(),
        "seed": 0})))
    result = results.wait_for(lambda v: True, "a pick result", timeout_s=60.0)
    assert result["outcome"] != "no_scene", result
    assert result["shoe"] == "pump_000"


def test_sim_arm_reports_each_scene_it_loaded_and_each_it_could_not_use(graph):
    """The cell runner waits on these statuses before each pick (``ptpnet_ros.cell``)."""
    arm(graph, judge=True)
    scenes = graph.record(DiagnosticStatus, "/sim_arm/scene_status", qos.LATCHED,
                          ms.status_values)
    scene_pub = graph.probe.create_publisher(String, "/sim/scene", qos.LATCHED)
    graph.wait_matched(scene_pub)
    scene_pub.publish(String(data=json.dumps({
        "shoe": "pump_000", "T_W_shoe": make_transform(rot_z(0.1), [0.5, 0.0, 0.0]).tolist(),
        "seed": 0, "scene_index": 7})))
    loaded = scenes.wait_for(lambda v: v.get("scene_index") == "7", "scene 7's status", 60.0)
    assert loaded["loaded"] == "true" and loaded["shoe"] == "pump_000"
    assert float(loaded["load_s"]) > 0
    scene_pub.publish(String(data=json.dumps({
        "shoe": "pump_000", "T_W_shoe": [[1, 0], [0, 1]], "seed": 0, "scene_index": 8})))
    refused = scenes.wait_for(lambda v: v.get("scene_index") == "8", "scene 8's status", 60.0)
    assert refused["loaded"] == "false"
    scene_pub.publish(String(data="not json"))
    garbage = scenes.wait_for(lambda v: v.get("scene_index") == "", "the bad scene's status",
                              60.0)
    assert garbage["loaded"] == "false"


def test_planned_tool_paths_follow_the_slerped_hook(robot):
    """The deviation's reference: each tool point's path along the planned waypoints, as the
    streamer interpolates them; a turn in place sweeps the finger tip along an arc."""
    from ptpnet_core import se3

    points = robot.tool_points_E
    T0 = make_transform(np.eye(3), [0.5, 0.0, 0.2])
    T1 = make_transform(rot_z(np.radians(40.0)), [0.5, 0.0, 0.2])   # turn about E's origin
    T2 = make_transform(rot_z(np.radians(40.0)), [0.5, 0.1, 0.2])   # then a straight move
    paths = planned_tool_paths(np.array([T0, T1, T2]), points)
    assert paths.shape[1:] == (len(points), 3)
    steps = np.linalg.norm(np.diff(paths, axis=0), axis=2)
    assert steps.max() <= 0.001 + 1e-12
    # Dense samples of the true paths lie on the polylines.
    s = np.linspace(0.0, 1.0, 501)
    truth = np.concatenate([se3.interpolate_poses(T0, T1, s), se3.interpolate_poses(T1, T2, s)])
    truth_points = np.einsum("mij,pj->mpi", truth[:, :3, :3], points) + truth[:, None, :3, 3]
    for k in range(len(points)):
        assert distance_to_polyline(truth_points[:, k], paths[:, k]).max() < 1e-6
    # The point farthest from E's z axis sweeps an arc of r·40°, then moves 0.1 m.
    radial = np.linalg.norm(points[:, :2], axis=1)
    k = int(radial.argmax())
    assert radial[k] > 0.02
    arc = np.linalg.norm(np.diff(paths[:, k], axis=0), axis=1).sum()
    assert arc == pytest.approx(radial[k] * np.radians(40.0) + 0.1, rel=1e-4)


def test_distance_to_polyline_against_dense_sampling():
    rng = np.random.default_rng(7)
    for _ in range(30):
        vertices = rng.normal(0, 0.2, (int(rng.integers(1, 6)), 3))
        points = rng.normal(0, 0.3, (40, 3))
        s = np.linspace(0, 1, 4001)
        dense = (vertices[None, 0] if len(vertices) == 1 else np.concatenate(
            [a + s[:, None] * (b - a) for a, b in itertools.pairwise(vertices)]))
        slow = np.linalg.norm(points[:, None] - dense[None], axis=2).min(axis=1)
        fast = distance_to_polyline(points, vertices)
        assert np.all(fast <= slow + 1e-12)
        assert np.allclose(fast, slow, atol=5e-4)


# -- pick_coordinator -------------------------------------------------------------------------

def call(client):
    """Call /pick_shoe; returns the future and an event set when it completes."""
    future = client.call_async(Trigger.Request())
    done = threading.Event()
    future.add_done_callback(lambda _: done.set())
    return future, done


def coordinator_client(graph: Graph, **params):
    """A coordinator and a /pick_shoe client for it."""
    coordinator = graph.add(PickCoordinator(context=graph.context,
                                            parameter_overrides=as_overrides(params)), threads=4)
    client = graph.probe.create_client(Trigger, "/pick_shoe")
    assert client.wait_for_service(timeout_sec=WAIT_S)
    return coordinator, client


def test_coordinator_refuses_a_second_call_at_once_and_fails_clearly_without_trajectory(graph):
    coordinator, client = coordinator_client(graph, trajectory_timeout_s=1.5)
    reports = graph.record(DiagnosticStatus, "/pick_coordinator/report", qos.DIAGNOSTICS,
                           ms.status_values)
    first, first_done = call(client)
    # The second call is made once the first is being served (its report is not out yet).
    deadline = time.monotonic() + WAIT_S
    while not coordinator._busy.locked():
        assert time.monotonic() < deadline
        threading.Event().wait(0.005)
    second, second_done = call(client)
    assert second_done.wait(WAIT_S)
    assert not first_done.is_set(), "the busy answer must not wait for the running pick"
    assert second.result().success is False
    assert second.result().message.startswith("busy: a pick or plan is already running")
    assert first_done.wait(WAIT_S)
    answer = first.result()
    assert answer.success is False
    assert answer.message == ("no_trajectory: no trajectory from /ptpnet/trajectory_robot "
                              "within 1.5 s: is the inference node running?")
    report = reports.wait_for(lambda v: True, "a report")
    assert report["outcome"] == "no_trajectory" and report["success"] == "false"


def test_coordinator_fails_as_unsafe_when_the_inference_node_rejects_the_frames(graph):
    """Rejections of frames older than the call do not count; once ``rejections_to_refuse``
    newer ones came and no trajectory, the pick fails with the inference node's reason, long
    before the trajectory timeout, and nothing is sent for execution."""
    _, client = coordinator_client(graph, trajectory_timeout_s=30.0, rejections_to_refuse=3)
    probe = graph.probe
    rejected_pub = probe.create_publisher(DiagnosticStatus, "/ptpnet/trajectory_rejected",
                                          qos.DIAGNOSTICS)
    executed = refusing_streamer(graph)
    graph.wait_matched(rejected_pub)

    def reject(stamp) -> None:
        rejected_pub.publish(ms.make_status("inference", ms.WARN, "inside", {
            "stamp": ms.stamp_key(stamp), "penetration_mm": 4.0,
            "reason": "the approach still passes 4.0 mm inside the shoe surface"}))

    for _ in range(5):
        reject(ns_to_stamp(probe.get_clock().now().nanoseconds - 10 * 10**9))
    started = time.monotonic()
    camera = probe.create_timer(0.05, lambda: reject(now_stamp(probe)))
    future, done = call(client)
    assert done.wait(WAIT_S)
    camera.cancel()
    answer = future.result()
    assert answer.success is False
    import re

    found = re.match(r"unsafe_approach: not executed: the inference node rejected the (\d+) "
                     r"frame\(s\) since the call; the last: the approach still passes 4\.0 mm "
                     r"inside the shoe surface", answer.message)
    assert found, answer.message
    assert int(found.group(1)) >= 3
    assert time.monotonic() - started < 10.0
    assert executed.items == []


def test_coordinator_ignores_rejections_of_frames_older_than_the_call(graph):
    _, client = coordinator_client(graph, trajectory_timeout_s=1.0, rejections_to_refuse=1)
    probe = graph.probe
    rejected_pub = probe.create_publisher(DiagnosticStatus, "/ptpnet/trajectory_rejected",
                                          qos.DIAGNOSTICS)
    graph.wait_matched(rejected_pub)
    old = ns_to_stamp(probe.get_clock().now().nanoseconds - 10 * 10**9)
    rejected_pub.publish(ms.make_status("inference", ms.WARN, "inside", {
        "stamp": ms.stamp_key(old), "reason": "old frame"}))
    future, done = call(client)
    assert done.wait(WAIT_S)
    assert future.result().message.startswith("no_trajectory: no trajectory from "
                                              "/ptpnet/trajectory_robot within 1 s")


def test_coordinator_logs_a_failed_answer_after_a_successful_one(graph):
    # rclpy raises ValueError when one call site logs at two severities; the coordinator once
    # logged its answers through one such site and died at its first failure after a success.
    coordinator, _ = coordinator_client(graph)
    for success in (True, False, True):
        coordinator._log_answer(success, f"test answer, success {success}")


def refusing_streamer(graph: Graph) -> Recorder:
    """A stand-in trajectory_streamer that records each trajectory sent for execution and
    refuses it; the recorder."""
    probe = graph.probe
    status_pub = probe.create_publisher(DiagnosticStatus, "/ptpnet/execution_status",
                                        qos.DIAGNOSTICS)
    executed = Recorder()

    def refuse(msg: PoseArray) -> None:
        executed(msg)
        status_pub.publish(ms.make_status("fake_streamer", ms.WARN, "refused", {
            "state": ms.REFUSED, "stamp": ms.stamp_key(msg.header.stamp),
            "reason": "test: refused on purpose"}))

    probe.create_subscription(PoseArray, "/ptpnet/execute_trajectory", refuse, COMMAND_QOS)
    return executed


def test_coordinator_executes_only_a_trajectory_newer_than_the_call(graph):
    _, client = coordinator_client(graph, trajectory_timeout_s=10.0, accept_timeout_s=5.0)
    probe = graph.probe
    robot_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    executed = refusing_streamer(graph)
    W = pick_waypoints()
    old_stamp = ns_to_stamp(probe.get_clock().now().nanoseconds - 10 * 10**9)
    graph.wait_matched(robot_pub)
    robot_pub.publish(matrices_to_pose_array(W, "base_link", old_stamp))
    before_ns = probe.get_clock().now().nanoseconds
    # A camera-rate stream of fresh trajectories, as camera_to_robot would publish.
    camera = probe.create_timer(0.05, lambda: robot_pub.publish(
        matrices_to_pose_array(W, "base_link", now_stamp(probe))))
    future, done = call(client)
    assert done.wait(WAIT_S)
    camera.cancel()
    answer = future.result()
    assert answer.success is False
    assert answer.message.startswith("refused: refused by trajectory_streamer: test: refused "
                                     "on purpose")
    runs = executed.items
    assert len(runs) == 1
    assert stamp_to_ns(runs[0].header.stamp) > before_ns
    assert np.allclose([[p.position.x, p.position.y, p.position.z] for p in runs[0].poses],
                       W[:, :3, 3])


def test_coordinator_fails_with_the_reason_the_chain_dropped_the_frames_for(graph):
    """A frame the chain drops (here: no shoe in view) says so on /ptpnet/frame_dropped; once
    ``drops_to_refuse`` frames newer than the call were dropped and no trajectory came, the
    pick fails with the last reason, long before the trajectory timeout. Older drops do not
    count."""
    _, client = coordinator_client(graph, trajectory_timeout_s=30.0, drops_to_refuse=3)
    probe = graph.probe
    drop_pub = probe.create_publisher(DiagnosticStatus, frame_drops.TOPIC, qos.DIAGNOSTICS)
    executed = refusing_streamer(graph)
    graph.wait_matched(drop_pub)

    def drop(stamp, reason) -> None:
        drop_pub.publish(ms.make_status("segmentation", ms.WARN, "frame dropped", {
            "stamp": ms.stamp_key(stamp), "node": "segmentation", "reason": reason}))

    old = ns_to_stamp(probe.get_clock().now().nanoseconds - 10 * 10**9)
    for _ in range(5):
        drop(old, "an old frame")
    started = time.monotonic()
    camera = probe.create_timer(0.05, lambda: drop(
        now_stamp(probe), "no shoe in view: the segmentation's mask is empty"))
    future, done = call(client)
    assert done.wait(WAIT_S)
    camera.cancel()
    answer = future.result()
    assert answer.success is False
    assert re.match(r"frame_dropped: no trajectory: the perception chain dropped the \d+ "
                    r"frame\(s\) since the call; the last, in segmentation: no shoe in view: "
                    r"the segmentation's mask is empty", answer.message), answer.message
    assert time.monotonic() - started < 10.0
    assert executed.items == []


def test_coordinator_refuses_a_trajectory_without_n_waypoints_poses(graph):
    _, client = coordinator_client(graph, trajectory_timeout_s=10.0)
    probe = graph.probe
    robot_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    executed = refusing_streamer(graph)
    graph.wait_matched(robot_pub)
    camera = probe.create_timer(0.05, lambda: robot_pub.publish(
        matrices_to_pose_array(pick_waypoints()[:3], "base_link", now_stamp(probe))))
    future, done = call(client)
    assert done.wait(WAIT_S)
    camera.cancel()
    assert future.result().message == (
        "bad_trajectory: not executed: the trajectory on /ptpnet/trajectory_robot has 3 poses, "
        "expected n_waypoints = 9")
    assert executed.items == []


def test_coordinator_stops_the_arm_when_an_execution_outlasts_its_plan(graph):
    """A stand-in streamer accepts (0.1 s planned) and never finishes: the pick fails after the
    margin, and the coordinator asks ~/stop first; without that service it says so."""
    _, client = coordinator_client(graph, trajectory_timeout_s=10.0, execution_margin_s=0.3,
                                   expect_judge=False)
    probe = graph.probe
    robot_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    status_pub = probe.create_publisher(DiagnosticStatus, "/ptpnet/execution_status",
                                        qos.DIAGNOSTICS)

    def accept(msg: PoseArray) -> None:
        status_pub.publish(ms.make_status("fake_streamer", ms.OK, "accepted", {
            "state": ms.ACCEPTED, "stamp": ms.stamp_key(msg.header.stamp), "duration_s": 0.1,
            "ik_ms": 1.0, "timing_ms": 1.0}))

    probe.create_subscription(PoseArray, "/ptpnet/execute_trajectory", accept, COMMAND_QOS)
    W = pick_waypoints()
    graph.wait_matched(robot_pub)
    camera = probe.create_timer(0.05, lambda: robot_pub.publish(
        matrices_to_pose_array(W, "base_link", now_stamp(probe))))
    try:
        future, done = call(client)
        assert done.wait(WAIT_S)
        answer = future.result()
        assert answer.success is False
        assert answer.message.startswith("execution_timeout: the execution did not end within "
                                         "0.4 s (0.10 s planned)")
        assert ("/joint_states? Could not ask trajectory_streamer to stop: its ~/stop service "
                "is not up.") in answer.message

        stops = []

        def stop(request, response):
            stops.append(request)
            response.success, response.message = True, "test: stopping in 0.2 s"
            return response

        service = probe.create_service(Trigger, "/trajectory_streamer/stop", stop)
        coordinator = next(n for n in graph._spinning if isinstance(n, PickCoordinator))
        deadline = time.monotonic() + WAIT_S
        while not coordinator._stop_client.service_is_ready():
            assert time.monotonic() < deadline, "the coordinator never saw ~/stop"
            threading.Event().wait(0.01)
        future, done = call(client)
        assert done.wait(WAIT_S)
        answer = future.result()
        assert answer.message.startswith("execution_timeout: ")
        assert "/joint_states? Asked trajectory_streamer to stop: test: stopping in 0.2 s." \
            in answer.message
        assert len(stops) == 1
        probe.destroy_service(service)
    finally:
        camera.cancel()


@pytest.mark.parametrize("robot_copies_missed", [(), (3, 4)],
                         ids=["camera_copies_missed", "robot_copies_missed_too"])
def test_coordinator_takes_the_next_pair_when_the_camera_copy_was_missed(graph, monkeypatch,
                                                                         robot_copies_missed):
    """A camera-frame subscription that matched late misses the copy of the first robot-frame
    trajectory (a fresh cell under load did this): the pick takes the next trajectory heard on
    both topics, so its stage latencies are measured, rather than reporting none. Both
    subscriptions keep only the last message, so a busy coordinator can also miss the
    robot-frame copy of the first frame whose camera-frame copy it heard (CI did this on
    2026-12-24: the pick waited for that copy and reported no stage latencies); the next
    frame heard on both is taken then.

    What is tested is which pair is taken, not how long the coordinator waits for one: this
    shared machine stops the whole test process for 0.6-1.7 s at a time (seen on 2026-12-24
    with every Python thread parked in a wait), and a few such stops outlast the node's 2 s
    (``CAMERA_COPY_WAIT_S``) before the sixth frame. So the wait is the test's own bound."""
    monkeypatch.setattr(pick_coordinator, "CAMERA_COPY_WAIT_S", WAIT_S)
    _, client = coordinator_client(graph, trajectory_timeout_s=10.0, accept_timeout_s=5.0)
    probe = graph.probe
    camera_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory", qos.LATCHED)
    robot_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    reports = graph.record(DiagnosticStatus, "/pick_coordinator/report", qos.DIAGNOSTICS,
                           ms.status_values)
    executed = refusing_streamer(graph)
    graph.wait_matched(camera_pub)
    graph.wait_matched(robot_pub)
    W = pick_waypoints()
    ticks = itertools.count()
    camera_stamps: list[int] = []
    robot_stamps: list[int] = []

    def perceive() -> None:
        stamp = now_stamp(probe)
        tick = next(ticks)
        # The first three robot-frame trajectories have no camera-frame copy heard.
        if tick >= 3:
            camera_stamps.append(stamp_to_ns(stamp))
            camera_pub.publish(matrices_to_pose_array(W, "camera_color_optical_frame", stamp))
        if tick not in robot_copies_missed:
            robot_stamps.append(stamp_to_ns(stamp))
            robot_pub.publish(matrices_to_pose_array(W, "base_link", stamp))

    future, done = call(client)
    camera = probe.create_timer(0.05, perceive)
    assert done.wait(WAIT_S)
    camera.cancel()
    assert future.result().message.startswith("refused: ")
    report = reports.wait_for(lambda v: True, "a report")
    for key in ("image_to_trajectory", "trajectory_to_robot", "image_to_robot"):
        assert math.isfinite(float(report[f"{key}_ms"])), key
    assert float(report["image_to_trajectory_ms"]) >= 0
    runs = executed.items
    assert len(runs) == 1
    assert stamp_to_ns(runs[0].header.stamp) in camera_stamps
    assert stamp_to_ns(runs[0].header.stamp) in robot_stamps
    assert ms.stamp_key(runs[0].header.stamp) == report["stamp"]


def test_whole_pick_in_process_matches_the_core_judge(graph, robot):
    """Coordinator + streamer + simulated arm, with the trajectory and scene published as the
    perception nodes would: the answer carries the arm's verdict, which is the core judge's on
    the path the arm published, and every stage's latency."""
    from ptpnet_core.catalog import resolve_shoe
    from ptpnet_core.hook import load_hook
    from ptpnet_core.judge import judge_pick, load_judge_config

    node = streamer(graph, joint_state_timeout_s=IN_PROCESS_STATE_TIMEOUT_S)
    # Setpoints stalled for over a second here (the arm then judged half a pick): it waits
    # for the streamer's done instead.
    sim = arm(graph, motion_end_periods=IN_PROCESS_MOTION_END_PERIODS)
    _, client = coordinator_client(graph, execution_margin_s=IN_PROCESS_EXECUTION_MARGIN_S)
    probe = graph.probe
    reports = graph.record(DiagnosticStatus, "/pick_coordinator/report", qos.DIAGNOSTICS,
                           ms.status_values)
    results = graph.record(DiagnosticStatus, "/sim_arm/pick_result", qos.DIAGNOSTICS,
                           ms.status_values)
    states = graph.record(JointState, "/joint_states", JOINT_STATE_QOS,
                          lambda m: np.array(m.position))
    T_W_shoe = make_transform(rot_z(0.1), [0.52, 0.01, 0.0])
    scene_pub = probe.create_publisher(String, "/sim/scene", qos.LATCHED)
    scene_pub.publish(String(data=json.dumps({"shoe": "pump_000",
                                              "T_W_shoe": T_W_shoe.tolist(), "seed": 0})))
    camera_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory", qos.LATCHED)
    robot_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    W = pick_waypoints((0.52, 0.01, 0.0))

    def perceive() -> None:
        stamp = now_stamp(probe)
        camera_pub.publish(matrices_to_pose_array(W, "camera_color_optical_frame", stamp))
        robot_pub.publish(matrices_to_pose_array(W, "base_link", stamp))

    wait_joint_states(graph, node)
    deadline = time.monotonic() + WAIT_S
    while sim.scene is None:
        assert time.monotonic() < deadline, "sim_arm never loaded the scene"
        threading.Event().wait(0.01)
    camera = probe.create_timer(0.1, perceive)
    future, done = call(client)
    assert done.wait(IN_PROCESS_EXECUTION_MARGIN_S + 60.0)
    camera.cancel()
    answer = future.result()
    report = reports.wait_for(lambda v: True, "a report")
    result = results.wait_for(lambda v: True, "a pick result")
    assert result["stamp"] == report["stamp"]
    assert report["outcome"] == result["outcome"]
    assert answer.success == (result["success"] == "true")
    assert answer.message.startswith(f"{result['outcome']}: {result['message']}")
    for key, label in (("image_to_trajectory", "image → trajectory"),
                       ("trajectory_to_robot", "trajectory → robot frame"),
                       ("ik_timing", "IK + timing"), ("execution", "execution"),
                       ("judge", "judge")):
        assert math.isfinite(float(report[f"{key}_ms"])), key
        assert float(report[f"{key}_ms"]) >= 0, key
        assert label in answer.message
    # With no lag the arm's path is the streamed one: no further from the plan than the
    # setpoints are (the streamer's own figure, on its polyline within REFERENCE_SAG_M of the
    # plan, where the arm measures against the plan re-sampled at 1 mm).
    assert float(result["max_deviation_m"]) <= (float(report["planned_deviation_m"])
                                                + REFERENCE_SAG_M + 1e-6)

    # The reference: the core judge on the hook path of the joint states the arm published
    # from leaving home to the end of the motion (it then went back to home).
    q = np.array(states.items)
    away = np.flatnonzero(np.abs(q - sim.home).max(axis=1) > 1e-12)
    assert len(away) > 100 and np.allclose(q[-1], sim.home)
    path = robot.fk_batch(q[away[0] - 1:away[-1] + 1])
    verdict = judge_pick(resolve_shoe("pump_000"), T_W_shoe, path, load_hook(),
                         load_judge_config())
    assert result["outcome"] == verdict.outcome.value
    assert result["success"] == ("true" if verdict.success else "false")


def test_plan_shoe_answers_with_the_plan_and_moves_nothing(graph, robot):
    """``/plan_shoe``: a frame newer than the call, its trajectory planned by the streamer,
    the answer with the motion's duration and the stage latencies; not a single setpoint.
    It shares ``/pick_shoe``'s one-at-a-time rule."""
    node = streamer(graph, joint_state_timeout_s=IN_PROCESS_STATE_TIMEOUT_S)
    sim = arm(graph, judge=False)
    coordinator_client(graph)
    plan_client = graph.probe.create_client(Trigger, "/plan_shoe")
    assert plan_client.wait_for_service(timeout_sec=WAIT_S)
    reports = graph.record(DiagnosticStatus, "/pick_coordinator/report", qos.DIAGNOSTICS,
                           ms.status_values)
    setpoints = graph.record(Float64MultiArray, "/forward_position_controller/commands",
                             SETPOINT_QOS, lambda m: np.array(m.data))
    planned = graph.record(JointTrajectory, "/ptpnet/planned_joint_trajectory", qos.LATCHED)
    probe = graph.probe
    camera_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory", qos.LATCHED)
    robot_pub = probe.create_publisher(PoseArray, "/ptpnet/trajectory_robot", qos.LATCHED)
    W = pick_waypoints()

    def perceive() -> None:
        stamp = now_stamp(probe)
        camera_pub.publish(matrices_to_pose_array(W, "camera_color_optical_frame", stamp))
        robot_pub.publish(matrices_to_pose_array(W, "base_link", stamp))

    wait_joint_states(graph, node)
    camera = probe.create_timer(0.1, perceive)
    future, done = call(plan_client)
    assert done.wait(60.0)
    camera.cancel()
    answer = future.result()
    report = reports.wait_for(lambda v: True, "a report")
    assert answer.success, answer.message
    assert report["service"] == "/plan_shoe" and report["outcome"] == "planned"
    reference = time_joint_path(robot.solve_trajectory_ik(W, sim.home), robot.limits)
    assert float(report["duration_s"]) == pytest.approx(reference.duration_s, rel=1e-5)
    assert answer.message.startswith(f"planned: a {reference.duration_s:.2f} s motion")
    assert "nothing moved" in answer.message and "IK + timing" in answer.message
    assert planned.wait_for(lambda m: True, "the planned joint trajectory")
    threading.Event().wait(0.3)
    assert setpoints.items == [] and not node.executing


@pytest.mark.parametrize("camera_ms, robot_ms, expected", [
    (40.0, 43.0, (40.0, 3.0)),   # the usual order: the camera-frame copy is heard first
    (45.0, 43.0, (43.0, 0.0)),   # delivered late: it existed when the robot-frame one came
])
def test_stage_latencies_split_image_to_robot_frame_without_negative_stages(
        camera_ms, robot_ms, expected):
    stamp_ns = 1_000_000_000
    report: dict = {}
    PickCoordinator._stage_latencies(report, stamp_ns, stamp_ns + int(robot_ms * 1e6),
                                     (stamp_ns + int(camera_ms * 1e6), PoseArray()))
    assert report["image_to_robot_ms"] == pytest.approx(robot_ms)
    assert (report["image_to_trajectory_ms"], report["trajectory_to_robot_ms"]) == \
        pytest.approx(expected)
    report = {}
    PickCoordinator._stage_latencies(report, stamp_ns, stamp_ns + int(robot_ms * 1e6), None)
    assert report["image_to_robot_ms"] == pytest.approx(robot_ms)
    assert math.isnan(report["image_to_trajectory_ms"])
    assert math.isnan(report["trajectory_to_robot_ms"])
