"""``ptpnet bench latency`` (``python -m ptpnet_ros.latency_bench``): the perception chain's
latency at camera rate, with every node its own process as in the cell.

Started: ``sim_camera`` (``--fps``, default 30), ``rgbd_ingest``, ``segmentation``,
``inference``, ``camera_to_robot``, ``trajectory_streamer`` and ``sim_arm`` (judge off, it only
provides ``/joint_states``). Over ``--frames`` camera frames (default 150, after a warm-up) the
bench measures, from each frame's stamp (its ``camera_info`` carries it) to the arrival here:

* ``image_to_trajectory_ms``: to ``/ptpnet/trajectory``; ``image_to_robot_ms``: to
  ``/ptpnet/trajectory_robot`` (median, p95);
* whether inference keeps up: output rate, frames that got no trajectory (dropped by design
  while the chain is busy: the newest frame replaces the waiting one, in ``rgbd_ingest`` with
  its flow control, in ``inference`` without), and the latency trend
  (median of the first third of the frames against the last third; a growing backlog shows as
  a growing latency);
* ``stages_ms``: where the time goes, for the frames that got a trajectory: the median time
  from the stamp to ``rgbd_ingest``'s output (``/ptpnet/rgbd/camera_info``), to
  ``segmentation``'s (``/ptpnet/masked/camera_info``) and to ``/ptpnet/trajectory``, and the
  median of each stage's own share (``*_step``);
* ``first_setpoint_ms``: image stamp to the streamer's first setpoint. Standing in for the
  coordinator, the bench sends the next robot-frame trajectory that arrives to
  ``/ptpnet/execute_trajectory`` whenever the streamer is idle (as ``pick_coordinator`` sends
  the first one newer than its call); only accepted (reachable) trajectories give a figure, and
  the refusals are counted with the first reason (an untrained network's trajectories are
  mostly out of reach). ``--stop-after-s`` after the streamer accepted, the bench calls
  ``/trajectory_streamer/stop``: the figure is made at the first setpoint, and a pick's seconds
  of arm motion would allow one sample every 8 s. So the bench goes on past ``--frames`` until
  ``--executions`` executions have given one (bounded: it reports what it has). Each execution
  costs the streamer its IK and timing, two or three a second beside the chain. A command
  the streamer does not answer within ``ACCEPT_WAIT_S`` (lost while the middleware was still
  matching the two ends: seen once, on a first run whose streamer spent 12 s compiling its
  kernels) is counted ``unanswered`` and the next trajectory is sent.
  Nothing is sent before ``/joint_states`` has reached the bench: the graph is up once
  ``sim_arm`` has a publisher, which can be before its first message, and a command sent then
  was refused for want of a joint state and counted as a refusal.

``params`` repeats the ``--param`` overrides the nodes ran with.

Arrival times are taken by this process's clock, which on one machine is the clock that stamped
the frames.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ptpnet_core.cli.options import (
    domain_id,
    non_negative_int,
    non_negative_number,
    positive_int,
    positive_number,
)
from ptpnet_ros.cell import (
    READY,
    CellError,
    NodeProcesses,
    parse_param,
    run_graph_command,
    stats,
)

BENCH_NODES = ("sim_camera", "rgbd_ingest", "segmentation", "inference", "camera_to_robot",
               "trajectory_streamer", "sim_arm")
WARMUP_FRAMES = 10
# Longest wait, after the measured frames, for the execution in flight to report its first
# setpoint latency (a pick trajectory takes a few seconds of arm motion).
EXECUTION_WAIT_S = 30.0
# A command the streamer has neither accepted nor refused after this long is taken as lost (as
# pick_coordinator's accept_timeout_s, 2 s by default, fails a pick).
ACCEPT_WAIT_S = 2.0
# Bound on the time one execution sample may take when going on past --frames for
# --executions (a stopped execution takes about half a second).
EXECUTION_SAMPLE_BOUND_S = 3.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=positive_int, default=150,
                        help="camera frames to measure over, after the warm-up (default 150)")
    parser.add_argument("--fps", type=positive_number, default=30.0,
                        help="camera rate (default 30)")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="seed of the simulated scene")
    parser.add_argument("--executions", type=non_negative_int, default=100,
                        help="first-setpoint samples to collect, going on past --frames until "
                             "there are as many (default 100; 0: only during the frames)")
    parser.add_argument("--stop-after-s", type=non_negative_number, default=0.1,
                        help="stop each execution this long after the streamer accepted it "
                             "(default 0.1; 0: let each run to its end)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--ptpnet-model", default="", help="PtPNet checkpoint")
    parser.add_argument("--unet-model", default="", help="UNet checkpoint")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="override a node parameter (repeatable)")
    parser.add_argument("--log-dir", default="out/bench/latency/logs", help="node logs")
    parser.add_argument("--startup-timeout", type=positive_number, default=120.0)
    parser.add_argument("--domain-id", type=domain_id, default=None)


def _trend(latencies: list[float]) -> dict:
    """Median latency of the first and the last third (in frame order) and their ratio."""
    if len(latencies) < 6:
        return {"first_third_ms": None, "last_third_ms": None, "ratio": None}
    third = len(latencies) // 3
    first, last = float(np.median(latencies[:third])), float(np.median(latencies[-third:]))
    return {"first_third_ms": first, "last_third_ms": last,
            "ratio": last / first if first > 0 else None}


class ExecutionProbe:
    """The bench's stand-in for the coordinator: when to send the streamer a trajectory, and
    what came back. One command at a time; the next one once the streamer has finished with
    it (refused, done or aborted) or has not answered within ``accept_wait_s``; none before
    the arm has been heard (``arm_heard``), which the streamer needs to start from. With
    ``stop_after_s`` > 0 an accepted execution is to be stopped that long after its acceptance
    (``stop_due``), once."""

    def __init__(self, accept_wait_s: float = ACCEPT_WAIT_S, stop_after_s: float = 0.0) -> None:
        self.accept_wait_s = accept_wait_s
        self.stop_after_s = stop_after_s
        self.counts = {"attempts": 0, "accepted": 0, "refused": 0, "aborted": 0,
                       "stopped": 0, "unanswered": 0, "first_refusal": ""}
        self.first_setpoint_ms: list[float] = []
        self._sent_at: float | None = None   # while a command is out
        self._answered = False
        self._accepted_at: float | None = None
        self._stop_requested = False
        self._arm_heard = False

    def arm_heard(self) -> None:
        """A ``/joint_states`` message arrived: commands may go out from now on."""
        self._arm_heard = True

    @property
    def heard(self) -> bool:
        """Whether ``/joint_states`` has been heard."""
        return self._arm_heard

    def due(self, now_s: float) -> bool:
        """Whether to send a command now: the arm has been heard, and none is out or the one
        out went unanswered."""
        if not self._arm_heard:
            return False
        if self._sent_at is not None and not self._answered \
                and now_s - self._sent_at > self.accept_wait_s:
            self.counts["unanswered"] += 1
            self._sent_at = None
        return self._sent_at is None

    def sent(self, now_s: float) -> None:
        self.counts["attempts"] += 1
        self._sent_at, self._answered = now_s, False
        self._accepted_at, self._stop_requested = None, False

    def stop_due(self, now_s: float) -> bool:
        """Whether to ask the streamer to stop the accepted execution now."""
        return (self.stop_after_s > 0 and self._sent_at is not None
                and self._accepted_at is not None and not self._stop_requested
                and now_s - self._accepted_at >= self.stop_after_s)

    def stop_requested(self) -> None:
        self._stop_requested = True

    def on_status(self, values: dict[str, str], now_s: float = 0.0) -> None:
        """One ``/ptpnet/execution_status`` (``motion_status.status_values``), heard at
        ``now_s``."""
        from ptpnet_ros import motion_status as ms

        if self._sent_at is None:
            return
        state = values.get("state")
        if state == ms.ACCEPTED:
            self.counts["accepted"] += 1
            self._answered = True
            self._accepted_at = now_s
        elif state in ms.FINAL_STATES:
            self._sent_at = self._accepted_at = None
            if state == ms.REFUSED:
                self.counts["refused"] += 1
                self.counts["first_refusal"] = (self.counts["first_refusal"]
                                                or values.get("reason", ""))
            elif state == ms.ABORTED:
                self.counts["stopped" if self._stop_requested
                            and values.get("reason", "").startswith("stopped on request")
                            else "aborted"] += 1
            value = ms.float_value(values, "first_setpoint_latency_ms")
            if state != ms.REFUSED and math.isfinite(value):
                self.first_setpoint_ms.append(value)


def run_bench(args: argparse.Namespace, progress=None) -> dict:
    """Start the nodes, measure, stop them; the figures (see the module docstring).

    :raises CellError: if the nodes cannot be started or nothing comes out in time.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PoseArray
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import CameraInfo, JointState
    from std_srvs.srv import Trigger

    from ptpnet_ros import motion_status as ms
    from ptpnet_ros import qos
    from ptpnet_ros.conversions import stamp_to_ns
    from ptpnet_ros.spin import make_executor
    from ptpnet_ros.trajectory_streamer import COMMAND_QOS, JOINT_STATE_QOS

    say = progress or (lambda line: None)
    params: dict[str, list[str]] = {name: [] for name in BENCH_NODES}
    params["sim_camera"] += [f"fps:={float(args.fps)}", f"seed:={args.seed}"]
    params["sim_arm"].append("judge:=false")
    if args.ptpnet_model:
        params["inference"].append(f"model_path:={Path(args.ptpnet_model).resolve()}")
    if args.unet_model:
        params["segmentation"].append(f"model_path:={Path(args.unet_model).resolve()}")
    for spec in args.param:
        node, assignment = parse_param(spec)
        if node in params:
            params[node].append(assignment)
    domain_id = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    procs = NodeProcesses(log_dir, dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                                        PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0"))
    context = rclpy.Context()
    node = executor = None
    frames: dict[int, int] = {}
    trajectory_at: dict[int, int] = {}
    robot_at: dict[int, int] = {}
    ingest_at: dict[int, int] = {}
    segmented_at: dict[int, int] = {}
    probe = ExecutionProbe(stop_after_s=max(float(args.stop_after_s), 0.0))
    measured: list[int] = []
    try:
        for name in BENCH_NODES:
            procs.start(name, params[name])
        rclpy.init(context=context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("ptpnet_latency_bench", context=context)
        # One thread: every callback only notes an arrival time. The nodes' own executor: on two
        # cores the bench's CPU is taken from the graph it measures, and the
        # SingleThreadedExecutor's wait-set bookkeeping took a quarter of a core here.
        executor = make_executor(1, context=context)
        executor.add_node(node)
        now = lambda: node.get_clock().now().nanoseconds  # noqa: E731

        def on_frame(msg) -> None:
            frames.setdefault(stamp_to_ns(msg.header.stamp), now())

        def on_trajectory(msg) -> None:
            trajectory_at.setdefault(stamp_to_ns(msg.header.stamp), now())

        def on_ingest(msg) -> None:
            ingest_at.setdefault(stamp_to_ns(msg.header.stamp), now())

        def on_segmented(msg) -> None:
            segmented_at.setdefault(stamp_to_ns(msg.header.stamp), now())

        def on_robot(msg) -> None:
            robot_at.setdefault(stamp_to_ns(msg.header.stamp), now())
            # As the coordinator does: the first trajectory to arrive once a command is due.
            if execute.get_subscription_count() > 0 and probe.due(time.monotonic()):
                probe.sent(time.monotonic())
                execute.publish(msg)

        def on_status(msg) -> None:
            probe.on_status(ms.status_values(msg), time.monotonic())

        node.create_subscription(CameraInfo, "/camera/camera/color/camera_info", on_frame,
                                 qos.CAMERA_SUBSCRIPTION)
        node.create_subscription(CameraInfo, "/ptpnet/rgbd/camera_info", on_ingest,
                                 qos.CAMERA_SUBSCRIPTION)
        node.create_subscription(CameraInfo, "/ptpnet/masked/camera_info", on_segmented,
                                 qos.CAMERA_SUBSCRIPTION)
        node.create_subscription(PoseArray, "/ptpnet/trajectory", on_trajectory, qos.LATCHED)
        node.create_subscription(PoseArray, "/ptpnet/trajectory_robot", on_robot, qos.LATCHED)
        node.create_subscription(DiagnosticStatus, "/ptpnet/execution_status", on_status,
                                 qos.DIAGNOSTICS)
        # Only to learn that the arm is up (``ExecutionProbe``): dropped once it is heard, so
        # that 125 messages a second do not load the cores the graph runs on.
        arm_sub = node.create_subscription(JointState, "/joint_states",
                                           lambda _msg: probe.arm_heard(), JOINT_STATE_QOS)
        execute = node.create_publisher(PoseArray, "/ptpnet/execute_trajectory", COMMAND_QOS)
        stop_client = node.create_client(Trigger, "/trajectory_streamer/stop")

        def stop_if_due() -> None:
            if probe.stop_due(time.monotonic()) and stop_client.service_is_ready():
                probe.stop_requested()
                stop_client.call_async(Trigger.Request())

        t0 = time.monotonic()
        expected = {name: READY[name] for name in BENCH_NODES}
        while True:
            services = {n for n, _ in node.get_service_names_and_types()}
            missing = [n for n, (kind, topic) in expected.items()
                       if (topic not in services if kind == "service"
                           else node.count_publishers(topic) == 0)]
            if not missing:
                break
            procs.check_alive()
            if time.monotonic() - t0 > args.startup_timeout:
                raise CellError(f"nodes not up within {args.startup_timeout:g} s: "
                                f"{', '.join(missing)} (logs in {log_dir})")
            executor.spin_once(timeout_sec=0.1)
        say(f"graph up in {time.monotonic() - t0:.1f} s; measuring {args.frames} frames and "
            f"{args.executions} executions")
        frames.clear()
        need = WARMUP_FRAMES + args.frames
        deadline = time.monotonic() + need / args.fps * 4 + 60.0
        sampling_until = math.inf  # once the frames are in: the bound on the executions
        while len(frames) < need or len(probe.first_setpoint_ms) < args.executions:
            if arm_sub is not None and probe.heard:
                node.destroy_subscription(arm_sub)
                arm_sub = None
            if len(frames) < need and time.monotonic() > deadline:
                procs.check_alive()
                raise CellError(f"only {len(frames)} of {need} camera frames arrived in time")
            if len(frames) >= need and sampling_until == math.inf:
                missing = args.executions - len(probe.first_setpoint_ms)
                sampling_until = time.monotonic() + missing * EXECUTION_SAMPLE_BOUND_S + 10.0
            if time.monotonic() > sampling_until:
                say(f"only {len(probe.first_setpoint_ms)} of {args.executions} executions "
                    f"gave a first setpoint in time ({probe.counts})")
                break
            stop_if_due()
            executor.spin_once(timeout_sec=0.02)
        measured = sorted(frames)
        # Let the last frames through the chain (bounded) before counting what came out.
        settle = time.monotonic() + 2.0
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        # The streamer reports the first setpoint's latency when an execution ends, and one
        # execution outlasts the measured frames (seconds of arm motion): let the one in flight
        # finish (bounded), or the figure would never have a sample.
        settle = time.monotonic() + EXECUTION_WAIT_S
        while not probe.due(time.monotonic()) and time.monotonic() < settle:
            stop_if_due()
            executor.spin_once(timeout_sec=0.05)
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        if context.ok():
            context.shutdown()
        shutdown = procs.stop()

    stamps = measured[WARMUP_FRAMES:]
    out = [s for s in stamps if s in trajectory_at]
    image_to_trajectory = [(trajectory_at[s] - s) / 1e6 for s in out]
    image_to_robot = [(robot_at[s] - s) / 1e6 for s in stamps if s in robot_at]
    span_s = (stamps[-1] - stamps[0]) / 1e9 if len(stamps) > 1 else math.nan
    return {
        "frames": len(stamps),
        "params": list(args.param),
        "camera_rate_hz": (len(stamps) - 1) / span_s if span_s > 0 else None,
        "trajectories": len(out),
        "output_rate_hz": len(out) / span_s if span_s > 0 else None,
        "dropped_frames": len(stamps) - len(out),
        "drop_fraction": 1.0 - len(out) / len(stamps) if stamps else None,
        "image_to_trajectory_ms": stats(image_to_trajectory),
        "image_to_robot_ms": stats(image_to_robot),
        "latency_trend": _trend(image_to_trajectory),
        "stages_ms": _stages(out, ingest_at, segmented_at, trajectory_at),
        "first_setpoint_ms": stats(probe.first_setpoint_ms),
        "executions": probe.counts,
        "shutdown": shutdown,
        "shutdown_clean": all(s["returncode"] == 0 and s["signal"] in (None, "SIGINT")
                              for s in shutdown.values()),
        "load_average_1min": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
    }


def _stages(stamps: list[int], ingest_at: dict[int, int], segmented_at: dict[int, int],
            trajectory_at: dict[int, int]) -> dict:
    """Median cumulative latency at each stage's output and median of each stage's share, ms,
    over the frames seen at all three outputs."""
    full = [s for s in stamps if s in ingest_at and s in segmented_at and s in trajectory_at]
    if not full:
        return {"frames": 0}
    at = {"ingest": ingest_at, "segmentation": segmented_at, "inference": trajectory_at}
    out: dict = {"frames": len(full)}
    before = {s: s for s in full}
    for name, arrivals in at.items():
        out[name] = float(np.median([(arrivals[s] - s) / 1e6 for s in full]))
        out[f"{name}_step"] = float(np.median([(arrivals[s] - before[s]) / 1e6 for s in full]))
        before = {s: arrivals[s] for s in full}
    return out


def print_figures(figures: dict) -> None:
    from ptpnet_core.cli.output import print_table

    print_table([{"figure": k, "value": v} for k, v in figures.items()
                 if not isinstance(v, (dict, list))])
    for key in ("image_to_trajectory_ms", "image_to_robot_ms", "stages_ms",
                "first_setpoint_ms", "latency_trend", "executions"):
        print(f"{key}: {figures[key]}")


def main(argv: list[str] | None = None) -> int:
    return run_graph_command("python -m ptpnet_ros.latency_bench", "latency bench", __doc__,
                             add_arguments, run_bench, print_figures, argv)


if __name__ == "__main__":
    sys.exit(main())
