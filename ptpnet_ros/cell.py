"""The simulated cell, run from one command: ``python -m ptpnet_ros.cell --picks N --seed S``
(also ``ptpnet cell``).

Every node is its own process, ``python -m ptpnet_ros.<node> --ros-args --params-file
config/<node>.yaml ...``, on a ROS domain of this run's own (so that runs and tests going on at
the same time do not meet), with its log in ``--log-dir``. The runner waits (bounded) until the
graph is up, then for each pick calls ``/sim_camera/reset`` (a new scene), waits until
``sim_arm`` has loaded that scene to judge against (``/sim_arm/scene_status``, bounded by
``SCENE_WAIT_S``: the loading is the simulator's work, and done during the pick it took the
cores from the perception chain, whose latency then rose with it), calls ``/pick_shoe``, and
reads the coordinator's report. It prints the success rate (also per shoe family, from the
scene each reset drew) and a latency table (median and p95 per stage), or with ``--json`` the
figures (``per_shoe`` and ``per_family`` as ``ptpnet eval`` gives them). With ``--serve`` it
makes no picks and keeps the graph up, on ``ROS_DOMAIN_ID`` unless ``--domain-id`` says
otherwise, until Ctrl-C or SIGTERM, for ``ptpnet pick`` (:mod:`ptpnet_ros.call`) or any
other program to call its services; a node that dies ends it. Shutdown is always
clean: SIGINT to every node, a bounded wait, then SIGTERM and SIGKILL for any that is left;
children also get SIGTERM from the kernel should this process die without a chance to clean
up.

Environment: the children inherit this interpreter's environment, including what the ROS
wheels' bootstrapper (``ros_wheels_bootstrapper``) set up when this process started
(``LD_LIBRARY_PATH`` and its completion marker), so they find the same ROS libraries and do not
re-execute themselves; in a sourced colcon workspace they inherit the workspace's paths.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ptpnet_core.cli.cell import CELL_NODES, add_arguments
from ptpnet_core.cli.options import MAX_DOMAIN_ID
from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_core.paths import config_dir

#: What each node offers once it is up: (kind, name) of one entity it creates last-ish.
READY = {
    "sim_camera": ("service", "/sim_camera/reset"),
    "rgbd_ingest": ("publisher", "/ptpnet/rgbd/depth"),
    "segmentation": ("publisher", "/ptpnet/mask"),
    "inference": ("publisher", "/ptpnet/trajectory"),
    "camera_to_robot": ("publisher", "/ptpnet/trajectory_robot"),
    "trajectory_streamer": ("publisher", "/ptpnet/execution_status"),
    "sim_arm": ("publisher", "/joint_states"),
    "pick_coordinator": ("service", "/pick_shoe"),
}
#: How long a run watches its ROS domain for another cell's nodes before starting its own,
#: seconds: a new participant here learned the node names of a running graph after 2.2–2.5 s
#: in five tries (at 1.5 s a second served cell once went ahead on a taken domain).
DISCOVERY_WAIT_S = 3.5
#: Domains a run that chose its own tries before it gives up.
DOMAIN_TRIES = 10
#: While a call waits, how often its server is looked for, seconds, and after how many
#: looks in a row without it the call gives up.
SERVER_CHECK_S = 1.0
SERVER_GONE_CHECKS = 2
#: Longest wait, after a reset, for sim_arm to have loaded the new scene, seconds. Past it the
#: pick goes ahead (sim_arm judges against the scene once loaded) and later picks do not wait.
SCENE_WAIT_S = 15.0
#: Stages of the latency table, in order: (report key, label).
STAGES = (("image_to_trajectory_ms", "image → trajectory"),
          ("trajectory_to_robot_ms", "trajectory → robot frame"),
          ("ik_timing_ms", "IK + timing"),
          ("first_setpoint_ms", "image → first setpoint"),
          ("execution_ms", "execution"),
          ("judge_ms", "judge"),
          ("total_ms", "call → answer"))
SIGINT_WAIT_S = 10.0
SIGTERM_WAIT_S = 3.0
_PR_SET_PDEATHSIG = 1


class CellError(PtpnetError, RuntimeError):
    """The cell could not be started or driven: a node died, did not come up in time, or a
    service did not answer."""


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM when the runner dies (Linux), so that not even a
    SIGKILL of the runner leaves nodes behind."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def parse_param(spec: str) -> tuple[str, str]:
    """``NODE:NAME:=VALUE`` → ``(NODE, "NAME:=VALUE")``.

    :raises ConfigError: naming the malformed spec.
    """
    node, sep, assignment = spec.partition(":")
    if not sep or node not in CELL_NODES or ":=" not in assignment or assignment.startswith(":="):
        raise ConfigError(f"--param must look like NODE:NAME:=VALUE with NODE one of "
                          f"{', '.join(CELL_NODES)}, got {spec!r}")
    return node, assignment


def stats(values: list[float]) -> dict:
    """``{median, p95, n}`` of the finite values (None figures when there are none)."""
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return {"median": None, "p95": None, "n": 0}
    return {"median": float(np.median(finite)), "p95": float(np.percentile(finite, 95)),
            "n": len(finite)}


@dataclass
class NodeProcesses:
    """The cell's node processes and their logs."""

    log_dir: Path
    env: dict[str, str]
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)

    def start(self, name: str, params: list[str]) -> None:
        log = self.log_dir / f"{name}.log"
        command = [sys.executable, "-m", f"ptpnet_ros.{name}", "--ros-args",
                   "--params-file", str(config_dir() / f"{name}.yaml")]
        for assignment in params:
            command += ["-p", assignment]
        with open(log, "w") as out:
            out.write(" ".join(command) + "\n")
            out.flush()
            # Own session: a Ctrl-C in the terminal reaches only the runner, which then stops
            # the nodes in order instead of all of them dying mid-callback at once.
            self.procs[name] = subprocess.Popen(
                command, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                env=self.env, start_new_session=True, preexec_fn=_die_with_parent)
        self.logs[name] = log

    def check_alive(self) -> None:
        """:raises CellError: naming the first node that has exited, with its log's tail."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                raise CellError(f"node {name} exited with status {code} (log {self.logs[name]}):"
                                f"\n{self.tail(name)}")

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = self.logs[name].read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def stop(self) -> dict[str, dict]:
        """SIGINT every node, wait up to ``SIGINT_WAIT_S``, then SIGTERM and SIGKILL whatever
        is left. Returns ``{node: {pid, returncode, signal}}`` with the last signal that was
        needed."""
        needed = {}
        for name, proc in self.procs.items():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                needed[name] = "SIGINT"
        for sig, wait_s in ((signal.SIGTERM, SIGINT_WAIT_S), (signal.SIGKILL, SIGTERM_WAIT_S)):
            deadline = time.monotonic() + wait_s
            for proc in self.procs.values():
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            for name, proc in self.procs.items():
                if proc.poll() is None:
                    proc.send_signal(sig)
                    needed[name] = sig.name
        for proc in self.procs.values():
            proc.wait()
        return {name: {"pid": proc.pid, "returncode": proc.returncode,
                       "signal": needed.get(name)} for name, proc in self.procs.items()}


class CellClient:
    """The runner's own ROS node: waits for the graph, calls the services, reads the reports."""

    def __init__(self, domain_id: int, namespace: str = "") -> None:
        """:param namespace: the graph's namespace ("" for the root), prefixed to the names
        this client uses."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_srvs.srv import Trigger

        from ptpnet_ros import motion_status as ms
        from ptpnet_ros import qos

        self._rclpy = rclpy
        self._trigger = Trigger
        self.context = rclpy.Context()
        # No rclpy signal handlers: Ctrl-C must reach this program as KeyboardInterrupt, so
        # that its finally-clauses stop the nodes.
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("ptpnet_cell", context=self.context)
        # One thread: the runner only waits on one future at a time.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.reports: list[dict] = []
        self.scene_statuses: list[dict] = []
        self.node.create_subscription(
            DiagnosticStatus, f"{namespace}/pick_coordinator/report",
            lambda msg: self.reports.append(ms.status_values(msg)), qos.DIAGNOSTICS)
        self.node.create_subscription(
            DiagnosticStatus, f"{namespace}/sim_arm/scene_status",
            lambda msg: self.scene_statuses.append(ms.status_values(msg)), qos.LATCHED)
        self.clients = {f"{namespace}{name}": self.node.create_client(Trigger,
                                                                     f"{namespace}{name}")
                        for name in ("/sim_camera/reset", "/pick_shoe")}

    def spin_for(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def cell_nodes_on_domain(self, wait_s: float) -> list[str]:
        """The cell's nodes (``CELL_NODES``, in any namespace) discovered on this domain
        within ``wait_s`` seconds (returns as soon as one is), sorted."""
        deadline = time.monotonic() + wait_s
        while True:
            found = sorted({name for name, _ in self.node.get_node_names_and_namespaces()
                            if name in CELL_NODES})
            if found or time.monotonic() > deadline:
                return found
            self.spin_for(0.1)

    def missing(self, expected: dict[str, tuple[str, str]]) -> list[str]:
        """The nodes of ``expected`` whose entity is not discovered yet."""
        services = {name for name, _ in self.node.get_service_names_and_types()}
        out = []
        for node, (kind, name) in expected.items():
            up = name in services if kind == "service" else self.node.count_publishers(name) > 0
            if not up:
                out.append(node)
        return out

    def call(self, service: str, timeout_s: float, check=None):
        """Call a ``Trigger`` service; its response, or None when it did not answer (see
        :meth:`call_trigger`; the service is waited for up to 5 s of ``timeout_s``)."""
        return self.call_trigger(service, timeout_s, check, min(timeout_s, 5.0))[0]

    def call_trigger(self, service: str, timeout_s: float, check=None,
                     service_wait_s: float = 5.0) -> tuple[Any, str]:
        """Call a ``Trigger`` service: ``(response, "")``, or ``(None, why)`` with why
        ``"no_service"`` (not there within ``service_wait_s``), ``"timeout"`` (no answer
        within ``timeout_s``) or ``"gone"`` (its server went away mid-call, as when the graph
        is stopped: it will never answer, so the call does not wait out the timeout).

        :param check: called between short waits (e.g. to notice a node that died).
        """
        client = self.clients.get(service)
        if client is None:
            client = self.clients[service] = self.node.create_client(self._trigger, service)
        if not client.wait_for_service(timeout_sec=service_wait_s):
            return None, "no_service"
        future = client.call_async(self._trigger.Request())
        deadline = time.monotonic() + timeout_s
        gone, next_check = 0, time.monotonic() + SERVER_CHECK_S
        # Short waits, so that a Ctrl-C (delivered between them) and a dead node are noticed.
        while not future.done():
            now = time.monotonic()
            if now > deadline or gone >= SERVER_GONE_CHECKS:
                client.remove_pending_request(future)
                return None, "timeout" if now > deadline else "gone"
            if now >= next_check:
                gone = 0 if client.service_is_ready() else gone + 1
                next_check = now + SERVER_CHECK_S
            self.executor.spin_once(timeout_sec=0.1)
            if check is not None:
                check()
        return future.result(), ""

    def scene_loaded(self, scene_index: object, timeout_s: float, check=None) -> dict | None:
        """``sim_arm``'s status for scene ``scene_index`` (loaded or not), or None on timeout.

        :param check: called between short waits (e.g. to notice a node that died).
        """
        return self._wait_for(self.scene_statuses, "scene_index", scene_index, timeout_s,
                              0.02, check)

    def report_for(self, call_index: int, timeout_s: float) -> dict | None:
        return self._wait_for(self.reports, "call", call_index, timeout_s, 0.05)

    def _wait_for(self, statuses: list[dict], key: str, value: object, timeout_s: float,
                  poll_s: float, check=None) -> dict | None:
        """The first of ``statuses`` (filled by a subscription) whose ``key`` is ``value``,
        spinning ``poll_s`` at a time until ``timeout_s``; None on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            for status in statuses:
                if status.get(key) == str(value):
                    return status
            if time.monotonic() > deadline:
                return None
            self.spin_for(poll_s)
            if check is not None:
                check()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            self.context.shutdown()


def node_params(args: argparse.Namespace) -> dict[str, list[str]]:
    """Parameter assignments per node from the command line."""
    params: dict[str, list[str]] = {name: [] for name in CELL_NODES}
    params["sim_camera"].append(f"seed:={args.seed}")
    if args.ptpnet_model:
        params["inference"].append(f"model_path:={Path(args.ptpnet_model).resolve()}")
    if args.unet_model:
        params["segmentation"].append(f"model_path:={Path(args.unet_model).resolve()}")
    if "sim_arm" in args.without:
        params["pick_coordinator"].append("expect_judge:=false")
    for spec in args.param:
        node, assignment = parse_param(spec)
        params[node].append(assignment)
    return params


def run_cell(args: argparse.Namespace, progress=None) -> dict:
    """Start the cell, make the picks, stop the cell; the figures (see the module docstring).

    :param progress: called with one line per event for people (None: quiet).
    :raises CellError: if the cell cannot be started or driven (the nodes are stopped first).
    :raises ConfigError: on bad arguments.
    """
    say = progress or (lambda line: None)
    if args.picks < 0:
        raise ConfigError(f"--picks must be >= 0, got {args.picks}")
    params = node_params(args)
    nodes = [name for name in CELL_NODES if name not in args.without]
    if args.domain_id is not None:
        domain_id = args.domain_id
    elif args.serve:
        # Served, the graph is for other programs to reach: the domain they default to.
        try:
            domain_id = default_domain_id()
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    else:
        domain_id = 1 + os.getpid() % 100
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    # Only a domain this run chose itself may be traded for the next free one.
    client, domain_id = _claim_domain(domain_id, args.domain_id is None and not args.serve)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
               RCUTILS_COLORIZED_OUTPUT="0")
    procs = NodeProcesses(log_dir, env)
    figures: dict = {"n": 0, "picks": [], "domain_id": domain_id, "log_dir": str(log_dir),
                     "nodes": nodes}
    try:
        for name in nodes:
            procs.start(name, params[name])
        pids = " ".join(f"{name}={proc.pid}" for name, proc in procs.procs.items())
        say(f"started {len(nodes)} nodes on ROS domain {domain_id} ({pids}); logs in {log_dir}")
        t0 = time.monotonic()
        expected = {name: READY[name] for name in nodes}
        while missing := client.missing(expected):
            procs.check_alive()
            if time.monotonic() - t0 > args.startup_timeout:
                raise CellError(f"nodes not up within {args.startup_timeout:g} s: "
                                f"{', '.join(missing)} (logs in {log_dir})")
            client.spin_for(0.1)
        figures["startup_s"] = time.monotonic() - t0
        say(f"graph up in {figures['startup_s']:.1f} s")
        if args.serve:
            _serve(procs, client, domain_id, figures, say)
        wait_for_scene = "sim_arm" in nodes and "sim_camera" in nodes
        for i in range(1, 0 if args.serve else args.picks + 1):
            procs.check_alive()
            scene: dict = {}
            if "sim_camera" in nodes:
                reset = client.call("/sim_camera/reset", 30.0, procs.check_alive)
                if reset is None or not reset.success:
                    why = "no answer within 30 s" if reset is None else reset.message
                    raise CellError(f"/sim_camera/reset failed: {why}")
                scene = _scene_of(reset.message)
            scene_load_s = None
            if wait_for_scene and "scene_index" in scene:
                status = client.scene_loaded(scene["scene_index"], SCENE_WAIT_S,
                                             procs.check_alive)
                if status is None:
                    wait_for_scene = False
                    say(f"sim_arm reported no load of scene {scene['scene_index']} within "
                        f"{SCENE_WAIT_S:g} s (is its judge off?); the picks no longer wait")
                else:
                    scene_load_s = _number(status.get("load_s"))
            t_call = time.monotonic()
            answer = client.call("/pick_shoe", args.timeout, procs.check_alive)
            if answer is None:
                procs.check_alive()
                raise CellError(f"no answer from /pick_shoe within {args.timeout:g} s")
            pick = {"success": bool(answer.success), "message": answer.message,
                    "total_ms": (time.monotonic() - t_call) * 1e3, "scene_load_s": scene_load_s}
            report = client.report_for(i, 5.0)
            if report is not None:
                pick["outcome"] = report.get("outcome", "unknown")
                pick["shoe"] = report.get("shoe", "")
                for key, _ in STAGES[:-1]:
                    pick[key] = _number(report.get(key))
                pick["max_deviation_m"] = _number(report.get("max_deviation_m"))
            else:
                pick["outcome"] = "no_report"
            # The scene's shoe, also for a pick that never reached the judge.
            if scene.get("shoe"):
                pick["shoe"], pick["family"] = scene["shoe"], scene.get("family", "")
            figures["picks"].append(pick)
            say(f"pick {i}/{args.picks}: {answer.message}")
    finally:
        client.close()
        figures["shutdown"] = procs.stop()
    picks = figures["picks"]
    figures["n"] = len(picks)
    figures["successes"] = sum(p["success"] for p in picks)
    figures["success_rate"] = figures["successes"] / len(picks) if picks else None
    outcomes: dict[str, int] = {}
    for p in picks:
        outcomes[p["outcome"]] = outcomes.get(p["outcome"], 0) + 1
    figures["outcomes"] = outcomes
    from ptpnet_core.evaluate import rate_figures

    for key, field_name in (("per_shoe", "shoe"), ("per_family", "family")):
        groups: dict[str, list[bool]] = {}
        for p in picks:
            if p.get(field_name):
                groups.setdefault(p[field_name], []).append(p["success"])
        figures[key] = {name: rate_figures(sum(runs), len(runs))
                        for name, runs in sorted(groups.items())}
    figures["latency_ms"] = {key[:-3]: stats([p.get(key) for p in picks]) for key, _ in STAGES}
    deviations = [p.get("max_deviation_m") for p in picks]
    deviations = [d for d in deviations if d is not None and math.isfinite(d)]
    figures["max_deviation_m"] = max(deviations) if deviations else None
    figures["shutdown_clean"] = all(s["returncode"] == 0 and s["signal"] in (None, "SIGINT")
                                    for s in figures["shutdown"].values())
    return figures


def default_domain_id() -> int:
    """``ROS_DOMAIN_ID`` as rclpy reads it (0 when unset or empty).

    :raises ValueError: naming the variable when it is not a domain id."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    if not text.isdigit() or int(text) > MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID must be an integer in [0, {MAX_DOMAIN_ID}], got "
                         f"{text!r}")
    return int(text)


def _claim_domain(domain_id: int, may_move: bool) -> tuple[CellClient, int]:
    """A client on a ROS domain where no node of a cell runs yet, and that domain.

    Another cell on the same domain would answer this one's calls and drive its arm (two
    streamers streaming one plan into two arms gave ``arm_fault``), and its nodes would make
    this one's look up at once. So the domain is watched for ``DISCOVERY_WAIT_S`` first; where
    a cell's nodes show, the run moves to the next domain when it chose the domain itself
    (``may_move``, at most ``DOMAIN_TRIES`` times), and is refused otherwise.

    :raises CellError: naming the domain and the nodes found on it.
    """
    for _ in range(DOMAIN_TRIES):
        client = CellClient(domain_id)
        found = client.cell_nodes_on_domain(DISCOVERY_WAIT_S)
        if not found:
            return client, domain_id
        client.close()
        if not may_move:
            raise CellError(f"ROS domain {domain_id} already has a cell's nodes running "
                            f"({', '.join(found)}): stop that cell (ptpnet cell --serve?) or "
                            f"pass another --domain-id")
        domain_id = 1 + domain_id % 100
    raise CellError(f"no ROS domain free of other cells' nodes after {DOMAIN_TRIES} tries: "
                    f"pass a --domain-id")


def _serve(procs: NodeProcesses, client: CellClient, domain_id: int, figures: dict,
           say: Callable[[str], None]) -> None:
    """``--serve``: keep the graph up until Ctrl-C or SIGTERM (the normal end: the nodes are
    then stopped as after the picks), or until a node dies (:class:`CellError`)."""
    if "pick_coordinator" in procs.procs:
        calls = (f"call /pick_shoe or /plan_shoe (`ptpnet pick [--plan] [--reset] --domain-id "
                 f"{domain_id}`), /sim_camera/reset for a new scene")
    else:
        calls = "pick_coordinator is left out, so nothing serves /pick_shoe"
    say(f"serving on ROS domain {domain_id}: {calls}; Ctrl-C stops every node")
    t0 = time.monotonic()
    try:
        while True:
            procs.check_alive()
            client.spin_for(0.5)
    except KeyboardInterrupt:
        say("stopping every node")
    figures["served_s"] = time.monotonic() - t0


def _scene_of(message: str) -> dict:
    """The scene ``/sim_camera/reset`` answered with (JSON: shoe, family, …); {} when the
    answer is not that."""
    with contextlib.suppress(ValueError):
        scene = json.loads(message)
        if isinstance(scene, dict):
            return scene
    return {}


def _number(text: str | None) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def print_figures(figures: dict) -> None:
    from ptpnet_core.cli.output import print_table

    if "served_s" in figures:
        print(f"served for {figures['served_s']:.1f} s; shutdown "
              f"{'clean' if figures['shutdown_clean'] else 'NOT clean'}: "
              + ", ".join(f"{k} {v['returncode']}" for k, v in figures["shutdown"].items()))
        return
    rate = figures["success_rate"]
    print(f"{figures['successes']}/{figures['n']} picks succeeded"
          + (f" ({rate:.0%})" if rate is not None else ""))
    print("outcomes: " + (", ".join(f"{k} {v}" for k, v in figures["outcomes"].items())
                          or "none"))
    if figures.get("per_family"):
        print("by family: " + ", ".join(f"{name} {r['successes']}/{r['n']}"
                                        for name, r in figures["per_family"].items()))
    rows = []
    for key, label in STAGES:
        s = figures["latency_ms"][key[:-3]]
        rows.append({"stage": label, "median_ms": "-" if s["median"] is None else s["median"],
                     "p95_ms": "-" if s["p95"] is None else s["p95"], "n": s["n"]})
    print_table(rows)
    dev = figures["max_deviation_m"]
    print(f"max deviation of the executed path from the plan: "
          f"{'-' if dev is None else f'{dev * 1000:.2f} mm'}")
    print(f"shutdown {'clean' if figures['shutdown_clean'] else 'NOT clean'}: "
          + ", ".join(f"{k} {v['returncode']}" for k, v in figures["shutdown"].items()))


def run_graph_command(prog: str, name: str, doc: str, add_args: Callable, run: Callable,
                      show: Callable, argv: list[str] | None = None) -> int:
    """The ``main()`` of a command that runs node processes (the cell, the latency benchmark):
    parse ``argv``, make SIGTERM stop it like Ctrl-C (every node is stopped either way), run,
    then print the figures as JSON with ``--json`` or with ``show``.

    :returns: 0, 1 on a ``PtpnetError`` (one line on stderr), 130 when interrupted.
    """
    parser = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    add_args(parser)
    args = parser.parse_args(argv)

    def terminate(signum, frame):
        raise KeyboardInterrupt

    # A SIGTERM (from `ptpnet cell`, a test or a supervisor) stops the run like a Ctrl-C.
    signal.signal(signal.SIGTERM, terminate)
    # And SIGINT always is a Ctrl-C: a process started in the background by a non-interactive
    # shell (CI scripts, `cmd &`, nohup) inherits SIGINT ignored, and Python then installs no
    # KeyboardInterrupt handler, so the runner went on as if nothing had been sent.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        figures = run(args, progress=lambda line: print(line, file=sys.stderr, flush=True))
    except PtpnetError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{name}: interrupted; every node was stopped", file=sys.stderr)
        return 130
    if args.json:
        from ptpnet_core.cli.output import print_json

        print_json(figures)
    else:
        show(figures)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_graph_command("python -m ptpnet_ros.cell", "ptpnet cell", __doc__, add_arguments,
                             run_cell, print_figures, argv)


if __name__ == "__main__":
    sys.exit(main())
