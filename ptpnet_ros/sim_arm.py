"""``sim_arm``: the simulated arm. It executes the streamed joint setpoints, publishes
``/joint_states``, records the hook path it executed and judges the pick against the simulated
scene with the core judge.

Topics (all remappable):

* in ``/forward_position_controller/commands`` (``std_msgs/Float64MultiArray``, one joint
  vector in radians per control period, in the robot's joint order); ``/sim/scene``
  (``std_msgs/String`` JSON ``{shoe, T_W_shoe, seed}`` from ``sim_camera``, latched; W is the
  table frame = ``base_link``); ``/ptpnet/execute_trajectory`` (the planned waypoints, for the
  deviation of the executed path from the plan) and ``/ptpnet/execution_status`` (which
  trajectory is executing, where its hook path starts, when streaming is done).
* out ``/joint_states`` (``sensor_msgs/JointState`` at the control rate) and
  ``/sim_arm/pick_result`` (``diagnostic_msgs/DiagnosticStatus``, see
  :mod:`ptpnet_ros.motion_status`: ``outcome``, ``success``, ``message``,
  ``max_deviation_m`` (the largest distance of any tool point of the hook, E's origin, the
  finger tip or the shaft top, from its planned path), ``stamp``, ``judge_ms``, ``shoe``);
  ``/sim_arm/scene_status`` (``diagnostic_msgs/DiagnosticStatus``, latched: ``loaded`` true or
  false, ``scene_index``, ``shoe``, ``load_s``) once a scene from ``/sim/scene`` is ready to
  judge against, or could not be used. Loading takes 0.2–0.8 s of CPU (the shoe and its cached
  distance grid), which the cell runner lets pass before it calls ``/pick_shoe``: the
  simulator's bookkeeping would otherwise share the cores with the pick it is about to judge.

The arm follows each commanded position exactly, or through a first-order lag of time constant
``lag_time_constant_s``. A motion begins with the first setpoint after rest and ends when the
streamer reports ``done``/``aborted`` or setpoints stop for ``motion_end_periods`` periods, once
the arm has settled (or ``max_settle_s`` passed). The quiet limit is a fallback for a
streamer that died; it is long (1 s at 125 Hz) because a loaded machine delays setpoints by
tenths of a second, and ending the motion there would judge half a pick and send the arm home
mid-trajectory (it did, at 80 ms, in a loaded test). The executed path (FK of the hook frame E at
every control period) is then judged, and the arm is put back at home for the next pick.
NaN or wrong-length setpoints are logged and dropped.

Like a real arm's controller (a UR's protective stop), the arm refuses a setpoint outside the
robot's position limits, or one that moves a joint farther from the last command than its
velocity limit allows in one setpoint period (plus ``velocity_margin``): it holds the last
command, refuses the rest of the motion's setpoints, logs which joint broke which limit, and
reports the motion as ``arm_fault`` (never judged as a pick). The period is the one the
streamer announces with the motion (``control_rate_hz`` of its ``accepted`` status), else
1 / ``setpoint_rate_hz``. The check is on the setpoints as a sequence at that rate, the
contract of a forward position controller; setpoints published faster than that are not
caught. ``enforce_limits: false`` turns the check off.

A motion is judged against the scene that was loaded when it began: a reset during a pick
changes the scene for the next one, not under the arm.
"""

from __future__ import annotations

import collections
import itertools
import json
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.timing import LIMIT_TOLERANCE
from ptpnet_ros import motion_status as ms
from ptpnet_ros import qos
from ptpnet_ros.conversions import ConversionError, pose_array_to_matrices
from ptpnet_ros.params import declare_config
from ptpnet_ros.spin import run_node
from ptpnet_ros.trajectory_streamer import COMMAND_QOS, SETPOINT_QOS

NODE_NAME = "sim_arm"
#: Joint states: reliable keep-last 10, as ros2_control's joint_state_broadcaster publishes.
JOINT_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: Longest wait of the first judgement for a scene on /sim/scene, seconds.
SCENE_WAIT_S = 10.0
#: Planned trajectories remembered for the deviation of the executed path (by image stamp).
PLANS_KEPT = 8


@dataclass(frozen=True)
class SimArmConfig:
    """Parameters of ``sim_arm`` (defaults in ``config/sim_arm.yaml``).

    :raises ConfigError: naming the field that is out of range.
    """

    control_rate_hz: float = field(default=125.0, metadata={
        "description": "integration and /joint_states rate, Hz", "range": (1.0, 1000.0)})
    lag_time_constant_s: float = field(default=0.0, metadata={
        "description": "time constant of the first-order lag with which the joints follow "
                       "the commanded positions, seconds (0: exactly)", "range": (0.0, 1.0)})
    motion_end_periods: int = field(default=125, metadata={
        "description": "control periods without a setpoint after which a motion has ended "
                       "(a fallback for a streamer that stopped without saying so)",
        "range": (1, 10000)})
    settle_tolerance_rad: float = field(default=1e-4, metadata={
        "description": "a motion ends once every joint is this close to its last command, "
                       "radians", "range": (1e-9, 0.1)})
    max_settle_s: float = field(default=2.0, metadata={
        "description": "longest wait for the joints to settle after the last setpoint, "
                       "seconds", "range": (0.0, 60.0)})
    enforce_limits: bool = field(default=True, metadata={
        "description": "refuse setpoints outside the position limits or beyond the velocity "
                       "limits (a protective stop: the motion is reported as arm_fault)"})
    setpoint_rate_hz: float = field(default=125.0, metadata={
        "description": "rate the setpoints are streamed at (trajectory_streamer's "
                       "control_rate_hz), Hz: the step between two setpoints may move each "
                       "joint at most its velocity limit over 1 / this", "range": (1.0, 10000.0)})
    velocity_margin: float = field(default=0.05, metadata={
        "description": "relative allowance over the velocity limit in that step check",
        "range": (0.0, 10.0)})
    judge: bool = field(default=True, metadata={
        "description": "judge every motion against /sim/scene and publish "
                       "/sim_arm/pick_result"})
    home: tuple[float, ...] = field(default=(), metadata={
        "description": "joint positions, radians, the arm starts at and returns to after "
                       "every motion; empty: the robot YAML's home"})
    robot_config: str = field(default="", metadata={
        "description": "robot YAML (ptpnet_core.kinematics); empty: config/robot.yaml"})
    hook_config: str = field(default="", metadata={
        "description": "hook YAML (ptpnet_core.hook); empty: config/hook.yaml"})
    judge_config: str = field(default="", metadata={
        "description": "judge YAML (ptpnet_core.judge); empty: config/judge.yaml"})

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in self.home):
            raise ConfigError(f"sim_arm home must be finite joint positions, got "
                              f"{list(self.home)}")


@dataclass(frozen=True, eq=False)
class Motion:
    """One executed motion, handed from the control loop to the judge.

    :param q: (K, 6) joint positions at every control period, radians.
    :param setpoint_index: (K,) index of the setpoint commanded at each row.
    :param stamp: image stamp of the trajectory (``motion_status.stamp_key``), "" if unknown.
    :param path_start_index: first setpoint of the hook path proper (after the transfer move).
    :param ended_by: why the motion was deemed over.
    :param plan: (N, 4, 4) the planned waypoints T_base_E, None if they were not heard.
    :param fault: why the arm refused a setpoint of this motion (a protective stop), "" if
        it did not.
    :param scene: the scene loaded when the motion began (None: none was yet; the judge
        then waits for one).
    """

    q: np.ndarray
    setpoint_index: np.ndarray
    stamp: str
    path_start_index: int
    ended_by: str
    plan: np.ndarray | None
    fault: str = ""
    scene: dict | None = None


#: Step of the planned path's re-sampling for the deviation figure, metres (of any tool point).
PLAN_STEP_M = 0.001


def planned_tool_paths(plan: np.ndarray, tool_points_E: np.ndarray,
                       step_m: float = PLAN_STEP_M) -> np.ndarray:
    """(M, P, 3) the paths in base_link of the tool points (P, 3) in E along the planned
    waypoints ``plan`` (N, 4, 4) T_base_E, interpolated as the streamer executes them
    (translation linear, rotation slerp: :func:`ptpnet_core.se3.interpolate_poses`) at steps of
    at most ``step_m`` for every point, so that the polyline through them is the planned path
    to a fraction of a micrometre."""
    from ptpnet_core import se3

    reach = float(np.linalg.norm(tool_points_E, axis=1).max())
    poses = [plan[:1]]
    for T_a, T_b in itertools.pairwise(plan):
        R_rel = T_a[:3, :3].T @ T_b[:3, :3]
        angle = math.acos(max(-1.0, min(1.0, (float(np.trace(R_rel)) - 1.0) / 2.0)))
        travel = float(np.linalg.norm(T_b[:3, 3] - T_a[:3, 3])) + angle * reach
        n = max(1, math.ceil(travel / step_m))
        poses.append(se3.interpolate_poses(T_a, T_b, np.arange(1, n + 1) / n))
    P = np.concatenate(poses)
    return np.einsum("mij,pj->mpi", P[:, :3, :3], tool_points_E) + P[:, None, :3, 3]


def distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(K,) distance of each of ``points`` (K, 3) to the polyline through ``vertices`` (N, 3),
    N ≥ 1 (a point for N = 1), in the points' unit."""
    a, b = vertices[:-1], vertices[1:]
    if len(vertices) == 1:
        return np.linalg.norm(points - vertices[0], axis=1)
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    rel = points[:, None, :] - a[None]
    s = np.where(dd > 0, np.einsum("kij,ij->ki", rel, d) / np.where(dd > 0, dd, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = a[None] + s[..., None] * d[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


class _Judge:
    """The judge's thread: loads scenes (seconds for a new shoe's distance field) and judges
    finished motions, so that the control loop keeps its rate meanwhile. A plain worker thread
    with a queue rather than a second callback group under rclpy's MultiThreadedExecutor:
    that executor, serving a 125 Hz timer and 125 Hz subscriptions, stalls the whole process
    for tenths of a second at a time (measured), and the streamer counts that as the arm
    dying."""

    def __init__(self, node: SimArm, robot_config: str | None) -> None:
        from ptpnet_core.kinematics import RobotModel

        self._node = node
        # This thread's own model: RobotModel is not thread-safe.
        self._robot = RobotModel.from_config(robot_config, hook=node.hook)
        self.scene: dict | None = None
        self._jobs: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="sim_arm_judge", daemon=True)
        self._thread.start()

    def submit_scene(self, text: str) -> None:
        self._jobs.put(("scene", text))

    def submit_motion(self, motion: Motion) -> None:
        self._jobs.put(("motion", motion))

    def stop(self, timeout_s: float = 5.0) -> None:
        self._jobs.put(None)
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            kind, data = job
            try:
                if kind == "scene":
                    self._load_scene(data)
                else:
                    if self.scene is None:
                        self._await_scene()
                    self._node.result_pub.publish(self._judge(data))
            # Whatever one job raises, the thread must live on to judge the next pick.
            except Exception as exc:
                self._node.get_logger().error(f"sim_arm judge failed on a {kind}: {exc!r}")

    def _await_scene(self) -> None:
        """Before the first scene: wait (up to ``SCENE_WAIT_S``) for one to arrive and load it.
        Right after start-up the latched /sim/scene can be matched after the first motion
        already ended (the cell's first pick was once judged against no scene)."""
        deadline = time.monotonic() + SCENE_WAIT_S
        while self.scene is None and (remaining := deadline - time.monotonic()) > 0:
            try:
                job = self._jobs.get(timeout=remaining)
            except queue.Empty:
                return
            if job is None or job[0] != "scene":
                # Stop, or another motion: keep it for after this one (order is kept, as
                # nothing else takes from the queue).
                self._requeue_front(job)
                return
            self._load_scene(job[1])

    def _requeue_front(self, job) -> None:
        with self._jobs.mutex:
            self._jobs.queue.appendleft(job)
            self._jobs.not_empty.notify()

    def _load_scene(self, text: str) -> None:
        from ptpnet_core.catalog import resolve_shoe
        from ptpnet_core.expert import shoe_sdf

        config = self._node.judge_config
        scene = None
        try:
            scene = json.loads(text)
            name = str(scene["shoe"])
            T_W_shoe = np.array(scene["T_W_shoe"], dtype=np.float64)
            if T_W_shoe.shape != (4, 4) or not np.isfinite(T_W_shoe).all():
                raise ValueError(f"T_W_shoe must be 4x4 finite numbers, got {scene['T_W_shoe']}")
            t0 = time.perf_counter()
            shoe = resolve_shoe(name)
            sdf = shoe_sdf(shoe, config.sdf_voxel_m)
        except (ValueError, KeyError, TypeError, PtpnetError) as exc:
            self.scene = None
            message = f"cannot use the scene on /sim/scene ({text[:200]!r}): {exc}"
            self._node.get_logger().error(message)
            index = scene.get("scene_index", "") if isinstance(scene, dict) else ""
            self._node.scene_status_pub.publish(ms.make_status(
                NODE_NAME, ms.ERROR, message, {"loaded": False, "scene_index": index}))
            return
        self.scene = {"name": name, "shoe": shoe, "T_W_shoe": T_W_shoe, "sdf": sdf,
                      "seed": scene.get("seed")}
        load_s = time.perf_counter() - t0
        self._node.get_logger().info(
            f"scene: {name} at ({T_W_shoe[0, 3]:.3f}, {T_W_shoe[1, 3]:.3f}) m, loaded in "
            f"{load_s:.2f} s")
        self._node.scene_status_pub.publish(ms.make_status(
            NODE_NAME, ms.OK, f"scene {name} loaded in {load_s:.2f} s",
            {"loaded": True, "scene_index": scene.get("scene_index", ""), "shoe": name,
             "load_s": load_s}))

    def _judge(self, motion: Motion) -> DiagnosticStatus:
        from ptpnet_core.judge import judge_pick

        t0 = time.perf_counter()
        path_W = self._robot.fk_batch(motion.q)
        deviation = math.nan
        on_path = motion.setpoint_index >= motion.path_start_index
        if motion.plan is not None and on_path.any():
            # Every tool point (E's origin, the finger tip, the shaft top) against its own
            # planned path: the streamer bounds them all.
            executed = self._robot.fk_tool_points(motion.q[on_path])
            planned = planned_tool_paths(motion.plan, self._robot.tool_points_E)
            deviation = max(float(distance_to_polyline(executed[:, k], planned[:, k]).max())
                            for k in range(planned.shape[1]))
        values = {"stamp": motion.stamp, "samples": len(motion.q), "ended_by": motion.ended_by,
                  "max_deviation_m": deviation}
        scene = motion.scene if motion.scene is not None else self.scene
        logger = self._node.get_logger()
        if motion.fault:
            message = f"protective stop: {motion.fault}"
            values.update(outcome="arm_fault", success=False,
                          shoe="" if scene is None else scene["name"])
            logger.error(f"pick {motion.stamp or '(unknown trajectory)'}: {message}")
            return ms.make_status(NODE_NAME, ms.ERROR, message, {"message": message, **values})
        if scene is None:
            message = "no scene from /sim/scene to judge against: is sim_camera running?"
            values.update(outcome="no_scene", success=False, shoe="")
            logger.error(message)
            return ms.make_status(NODE_NAME, ms.ERROR, message, {"message": message, **values})
        verdict = judge_pick(scene["shoe"], scene["T_W_shoe"], path_W, self._node.hook,
                             self._node.judge_config, sdf=scene["sdf"])
        judge_ms = (time.perf_counter() - t0) * 1e3
        values.update(outcome=verdict.outcome.value, success=verdict.success,
                      message=verdict.message, shoe=scene["name"], judge_ms=judge_ms)
        logger.info(f"pick {motion.stamp or '(unknown trajectory)'} on {scene['name']}: "
                    f"{verdict.outcome.value}: {verdict.message} (judged in {judge_ms:.0f} ms)")
        return ms.make_status(NODE_NAME, ms.OK if verdict.success else ms.WARN,
                              f"{verdict.outcome.value}: {verdict.message}", values)


class SimArm(Node):
    """See the module docstring."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.config = declare_config(self, SimArmConfig)
        from ptpnet_core.hook import load_hook
        from ptpnet_core.judge import load_judge_config
        from ptpnet_core.kinematics import RobotModel

        self.hook = load_hook(self.config.hook_config or None)
        self.judge_config = load_judge_config(self.config.judge_config or None)
        robot = RobotModel.from_config(self.config.robot_config or None, hook=self.hook)
        self.joint_names = robot.joint_names
        limits = robot.limits
        # The position limits with the timing's own slack (it meets them to rounding), and the
        # largest step a joint may make between two setpoints.
        slack = 1e-9 + LIMIT_TOLERANCE * (limits.upper - limits.lower)
        self._lower, self._upper = limits.lower - slack, limits.upper + slack
        self._velocity = limits.velocity
        self._set_setpoint_rate(self.config.setpoint_rate_hz)
        home = np.array(self.config.home if self.config.home else robot.home)
        if home.shape != (len(self.joint_names),):
            raise ConfigError(f"sim_arm home must have {len(self.joint_names)} joint positions, "
                              f"got {home.tolist()}")
        self.home = home
        self._period = 1.0 / self.config.control_rate_hz
        self._alpha = (1.0 if self.config.lag_time_constant_s == 0.0
                       else 1.0 - math.exp(-self._period / self.config.lag_time_constant_s))

        # Control state. Every callback below runs in main()'s single-threaded executor.
        self._q = home.copy()
        self._q_cmd = home.copy()
        self._rows: list[np.ndarray] | None = None
        self._row_index: list[int] = []
        self._setpoints = 0
        self._last_setpoint = -math.inf
        self._fault = ""
        self._motion_scene: dict | None = None
        self._streamer_sent: int | None = None
        self._plan = {"stamp": "", "path_start_index": 0}
        self._plans: collections.OrderedDict[str, np.ndarray] = collections.OrderedDict()
        self.result_pub = qos.create_publisher(self, DiagnosticStatus, "sim_arm/pick_result",
                                               qos.DIAGNOSTICS)
        self.scene_status_pub = qos.create_publisher(self, DiagnosticStatus,
                                                     "sim_arm/scene_status", qos.LATCHED)
        self._judge = (_Judge(self, self.config.robot_config or None) if self.config.judge
                       else None)

        self.joint_state_pub = self.create_publisher(JointState, "joint_states",
                                                     JOINT_STATE_QOS)
        self.create_subscription(Float64MultiArray, "forward_position_controller/commands",
                                 self._on_setpoint, SETPOINT_QOS)
        qos.create_subscription(self, DiagnosticStatus, "ptpnet/execution_status",
                                self._on_status, qos.DIAGNOSTICS)
        qos.create_subscription(self, PoseArray, "ptpnet/execute_trajectory", self._on_plan,
                                COMMAND_QOS)
        qos.create_subscription(self, String, "sim/scene", self._on_scene, qos.LATCHED)
        self.timer = self.create_timer(self._period, self._on_tick)
        self.get_logger().info(
            f"ready: {len(self.joint_names)} joints at home, {self.config.control_rate_hz:g} Hz, "
            f"lag {self.config.lag_time_constant_s:g} s, limits "
            f"{'enforced' if self.config.enforce_limits else 'not checked'}, judge "
            f"{'on' if self.config.judge else 'off'}")

    @property
    def scene(self) -> dict | None:
        """The scene the next motion is judged against (None before one arrived)."""
        return None if self._judge is None else self._judge.scene

    def destroy_node(self) -> None:
        if self._judge is not None:
            self._judge.stop()
        super().destroy_node()

    # -- inputs -----------------------------------------------------------------------------

    def _on_setpoint(self, msg: Float64MultiArray) -> None:
        q = np.asarray(msg.data, dtype=np.float64)
        if q.shape != (len(self.joint_names),) or not np.isfinite(q).all():
            self.get_logger().error(
                f"dropped a setpoint: expected {len(self.joint_names)} finite joint positions "
                f"({', '.join(self.joint_names)}), got {q.tolist()}", throttle_duration_sec=2.0)
            return
        if self._rows is None:
            self._rows, self._row_index, self._setpoints, self._fault = [], [], 0, ""
            self._motion_scene = None if self._judge is None else self._judge.scene
        # Counted even when refused: the motion ends once the streamer's setpoints are in.
        self._setpoints += 1
        self._last_setpoint = time.monotonic()
        if self._fault:
            return
        if self.config.enforce_limits:
            self._fault = self._limit_fault(q)
            if self._fault:
                self.get_logger().error(f"protective stop, holding the arm: {self._fault}")
                return
        self._q_cmd = q

    def _set_setpoint_rate(self, rate_hz: float) -> None:
        """Check the steps between setpoints as ``rate_hz`` apart: the largest step of each
        joint (``_max_step``) and the period named in a fault (``_step_ms``)."""
        self._max_step = self._velocity / rate_hz * (1.0 + self.config.velocity_margin) + 1e-9
        self._step_ms = 1e3 / rate_hz

    def _limit_fault(self, q: np.ndarray) -> str:
        """Why the setpoint ``q`` breaks a limit ("" if it does not): the first joint outside
        its position limits, or moved farther from the last command than its velocity
        limit allows in one setpoint period."""
        for j, name in enumerate(self.joint_names):
            if not self._lower[j] <= q[j] <= self._upper[j]:
                return (f"setpoint {self._setpoints} puts {name} at {q[j]:.6g} rad, outside "
                        f"its limits [{self._lower[j]:.6g}, {self._upper[j]:.6g}] rad")
        step = np.abs(q - self._q_cmd)
        j = int(np.argmax(step - self._max_step))
        if step[j] > self._max_step[j]:
            return (f"setpoint {self._setpoints} moves {self.joint_names[j]} by "
                    f"{step[j]:.6g} rad from the last command, beyond its velocity limit over "
                    f"one {self._step_ms:.3g} ms setpoint period "
                    f"({self._max_step[j]:.6g} rad with the {self.config.velocity_margin:g} "
                    f"margin)")
        return ""

    def _on_status(self, msg: DiagnosticStatus) -> None:
        values = ms.status_values(msg)
        state = values.get("state")
        if state == ms.ACCEPTED:
            self._streamer_sent = None
            # The motion's own setpoint rate, where the streamer announces it.
            rate = ms.float_value(values, "control_rate_hz")
            if math.isfinite(rate) and rate > 0.0:
                self._set_setpoint_rate(rate)
            start = ms.float_value(values, "path_start_index")
            self._plan = {"stamp": values.get("stamp", ""),
                          "path_start_index": int(start) if math.isfinite(start) else 0}
        elif state in (ms.DONE, ms.ABORTED) and values.get("stamp") == self._plan["stamp"]:
            # Setpoints and status travel on different topics: the motion is over once the
            # setpoints the streamer says it sent have all arrived.
            sent = ms.float_value(values, "sent")
            self._streamer_sent = int(sent) if math.isfinite(sent) else 0

    def _on_plan(self, msg: PoseArray) -> None:
        try:
            waypoints = pose_array_to_matrices(msg)
        except ConversionError:
            return  # the streamer refuses it and says why; there will be no motion to judge
        self._plans[ms.stamp_key(msg.header.stamp)] = waypoints
        while len(self._plans) > PLANS_KEPT:
            self._plans.popitem(last=False)

    def _on_scene(self, msg: String) -> None:
        if self._judge is not None:
            self._judge.submit_scene(msg.data)

    # -- control loop -----------------------------------------------------------------------

    def _on_tick(self) -> None:
        self._q = self._q + self._alpha * (self._q_cmd - self._q)
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(self.joint_names)
        msg.position = self._q.tolist()
        self.joint_state_pub.publish(msg)
        if self._rows is None:
            return
        self._rows.append(self._q.copy())
        self._row_index.append(self._setpoints - 1)
        quiet = time.monotonic() - self._last_setpoint
        streamer_done = self._streamer_sent is not None and self._setpoints >= self._streamer_sent
        if not (streamer_done or quiet > self.config.motion_end_periods * self._period):
            return
        settled = np.abs(self._q - self._q_cmd).max() <= self.config.settle_tolerance_rad
        if not settled and quiet <= self.config.max_settle_s:
            return
        ended_by = "streamer done" if streamer_done else f"no setpoint for {quiet:.2f} s"
        stamp = self._plan["stamp"]
        motion = Motion(np.array(self._rows), np.array(self._row_index), stamp,
                        self._plan["path_start_index"], ended_by, self._plans.get(stamp),
                        self._fault, self._motion_scene)
        self._rows, self._streamer_sent, self._fault = None, None, ""
        self._set_setpoint_rate(self.config.setpoint_rate_hz)
        self._plan = {"stamp": "", "path_start_index": 0}
        # Back to home for the next pick (a simulated reset: the next trajectory is planned
        # from the joint states, so it starts here).
        self._q, self._q_cmd = self.home.copy(), self.home.copy()
        if self._judge is not None:
            self._judge.submit_motion(motion)


def main(args: list[str] | None = None) -> int:
    return run_node(SimArm, NODE_NAME, args=args)


if __name__ == "__main__":
    sys.exit(main())
