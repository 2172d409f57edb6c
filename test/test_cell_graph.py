"""The cell as the user runs it: every node its own process (``python -m ptpnet_ros.cell``), on
this test run's ROS domain. With random-weight networks the pick fails, which is fine: the
answer must be well-formed, the stages must have run, and every process must have shut down
cleanly; without the inference node the pick fails within its bound and says which node is
missing; a SIGINT to the runner mid-run stops every node."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
import torch
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

from ptpnet_core.checkpoint import save_checkpoint
from ptpnet_core.models import PtPNet, PtPNetConfig, UNet, UNetConfig
from ptpnet_ros.cell import CELL_NODES

# Small networks; the UNet's output is a constant "shoe" logit, so that the masked pair (the
# whole frame) reaches PtPNet and every stage runs.
SMALL_PTPNET = PtPNetConfig.compact(input_size=(48, 64), features=32, hidden=(16, 16))
SMALL_UNET = UNetConfig(input_size=(32, 48), base_channels=4, levels=3)
# One shoe whose distance field is quick to build, half-size frames: the cell's work per pick
# stays small on a shared machine.
FAST_SCENE = ["--param", "sim_camera:shoes:=[pump_000]", "--param", "sim_camera:image_scale:=0.5"]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    ptpnet = save_checkpoint(folder / "ptpnet.pt", PtPNet(SMALL_PTPNET), SMALL_PTPNET, 0, {})
    unet = UNet(SMALL_UNET)
    with torch.no_grad():
        unet.out.weight.zero_()
        unet.out.bias.fill_(5.0)
    unet_path = save_checkpoint(folder / "unet.pt", unet, SMALL_UNET, 0, {})
    return ["--ptpnet-model", str(ptpnet), "--unet-model", str(unet_path)]


def run_cell(tmp_path, domain_id: int, *args: str, timeout_s: float = 120.0):
    command = [sys.executable, "-m", "ptpnet_ros.cell", "--json", "--domain-id",
               str(domain_id), "--log-dir", str(tmp_path / "logs"), "--startup-timeout", "60",
               *args]
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
    assert result.returncode == 0, f"cell failed:\n{result.stdout}\n{result.stderr}"
    return json.loads(result.stdout), result.stderr


def assert_all_gone(shutdown: dict) -> None:
    for name, state in shutdown.items():
        assert state["returncode"] == 0, (name, state)
        assert state["signal"] == "SIGINT", (name, state)
        with pytest.raises(ProcessLookupError):
            os.kill(state["pid"], 0)


def test_one_pick_through_the_whole_cell(tmp_path, ros_domain_id, models):
    figures, stderr = run_cell(tmp_path, ros_domain_id, "--picks", "1", "--timeout", "60",
                               *models, *FAST_SCENE)
    assert figures["nodes"] == list(CELL_NODES)
    assert figures["n"] == 1
    pick = figures["picks"][0]
    assert pick["message"].startswith(f"{pick['outcome']}: ")
    assert pick["outcome"] not in ("no_trajectory", "no_report", "no_streamer", "no_answer")
    assert figures["success_rate"] == (1.0 if pick["success"] else 0.0)
    assert sum(figures["outcomes"].values()) == 1
    # The shoe is the scene's, whatever the pick's outcome; per shoe and family as eval's.
    from ptpnet_core.catalog import resolve_shoe

    family = resolve_shoe(pick["shoe"]).family
    assert pick["family"] == family
    for key, name in (("per_shoe", pick["shoe"]), ("per_family", family)):
        assert list(figures[key]) == [name]
        assert figures[key][name]["n"] == 1
        assert figures[key][name]["successes"] == int(pick["success"])
        low, high = figures[key][name]["ci95"]
        assert 0.0 <= low <= figures[key][name]["success_rate"] <= high <= 1.0
    # The frame went through perception, the robot frame and the streamer's planning.
    for stage in ("image_to_trajectory", "trajectory_to_robot", "ik_timing", "total"):
        latency = figures["latency_ms"][stage]
        assert latency["n"] == 1 and latency["p95"] == latency["median"], (stage, latency)
        assert latency["median"] >= 0, (stage, latency)
    assert (pick["image_to_trajectory_ms"] + pick["trajectory_to_robot_ms"]
            <= pick["total_ms"])
    if pick["outcome"] != "refused":
        assert figures["latency_ms"]["execution"]["n"] == 1
    # The pick was called once sim_arm had loaded the scene it judges against.
    assert pick["scene_load_s"] is not None and pick["scene_load_s"] > 0
    assert "the picks no longer wait" not in stderr
    assert "pick 1/1: " in stderr
    assert figures["shutdown_clean"] is True, figures["shutdown"]
    assert set(figures["shutdown"]) == set(CELL_NODES)
    assert_all_gone(figures["shutdown"])
    logs = {p.stem for p in (tmp_path / "logs").iterdir()}
    assert logs == set(CELL_NODES)


def test_a_missing_node_gives_a_bounded_clear_failure(tmp_path, ros_domain_id, models):
    figures, _ = run_cell(tmp_path, ros_domain_id, "--picks", "1", "--without", "inference",
                          "--param", "pick_coordinator:trajectory_timeout_s:=2.0",
                          "--timeout", "30", *models, *FAST_SCENE)
    pick = figures["picks"][0]
    assert pick["success"] is False
    assert pick["message"] == ("no_trajectory: no trajectory from /ptpnet/trajectory_robot "
                               "within 2 s: is the inference node running?")
    # Bounded: the answer came after the coordinator's wait, not after the runner's timeout.
    assert 2000 <= figures["latency_ms"]["total"]["median"] < 15000
    assert "inference" not in figures["shutdown"]
    assert figures["shutdown_clean"] is True
    assert_all_gone(figures["shutdown"])


def test_sigint_to_the_runner_stops_every_node(tmp_path, ros_domain_id):
    # Only the motion nodes: nothing here needs the networks.
    command = [sys.executable, "-m", "ptpnet_ros.cell", "--picks", "1000", "--domain-id",
               str(ros_domain_id), "--log-dir", str(tmp_path / "logs"),
               "--without", "sim_camera", "--without", "rgbd_ingest", "--without",
               "segmentation", "--without", "inference", "--without", "camera_to_robot",
               "--param", "pick_coordinator:trajectory_timeout_s:=600.0", "--timeout", "600"]
    # Started with SIGINT ignored, as a background job of a non-interactive shell (a CI script)
    # is: Python then installs no KeyboardInterrupt handler unless the runner does, and the
    # runner used to go on for good (this test failed in CI and passed in a terminal).
    # faulthandler: a runner that hangs after the SIGINT is sent SIGABRT below, and then
    # prints where each of its threads was.
    runner = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=dict(os.environ, PYTHONFAULTHANDLER="1"),
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    pids = {}
    try:
        for line in runner.stderr:
            if line.startswith("started "):
                pids = dict(item.split("=") for item in
                            line.split("(", 1)[1].split(")", 1)[0].split())
            if line.startswith("graph up"):
                break
        assert set(pids) == {"trajectory_streamer", "sim_arm", "pick_coordinator"}
        # The runner now waits on a /pick_shoe that waits for a trajectory nobody sends.
        runner.send_signal(signal.SIGINT)
        try:
            _, err = runner.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            runner.send_signal(signal.SIGABRT)
            _, err = runner.communicate(timeout=30)
            pytest.fail(f"the runner did not exit within 60 s of SIGINT; its threads at "
                        f"SIGABRT:\n{err[-6000:]}")
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
    assert runner.returncode == 130, err
    assert "interrupted; every node was stopped" in err
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid), 0)


def pick(domain_id: int, *args: str) -> tuple[int, dict]:
    """``ptpnet pick --json ARGS`` on ``domain_id`` (its client, ``python -m
    ptpnet_ros.call``): (exit status, the answer)."""
    result = subprocess.run([sys.executable, "-m", "ptpnet_ros.call", "--json",
                             "--domain-id", str(domain_id), *args],
                            capture_output=True, text=True, timeout=120)
    return result.returncode, json.loads(result.stdout)


MOTION_ONLY = ["--without", "sim_camera", "--without", "rgbd_ingest", "--without",
               "segmentation", "--without", "inference", "--without", "camera_to_robot"]


def test_a_served_graph_answers_ptpnet_pick_and_stops_cleanly(tmp_path, ros_domain_id,
                                                             ros_context):
    """``ptpnet cell --serve`` keeps the graph up for calls from elsewhere (``ptpnet pick``,
    or any rclpy client). Without the perception nodes the calls fail within the
    coordinator's bound and say why; a second cell on the same domain is refused; a SIGTERM
    to the ``ptpnet`` command itself (started from a script: SIGINT ignored) stops every node,
    exit 0, and a call still waiting is answered "shutdown" at once, not at its timeout."""
    ptpnet = os.path.join(os.path.dirname(sys.executable), "ptpnet")
    served = ["--serve", "--json", "--domain-id", str(ros_domain_id), *MOTION_ONLY]
    runner = subprocess.Popen([ptpnet, "cell", *served, "--log-dir", str(tmp_path / "logs"),
                               "--param", "pick_coordinator:trajectory_timeout_s:=2.0"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    client = executor = None
    try:
        for line in runner.stderr:
            if line.startswith("serving on"):
                break
        else:
            pytest.fail(f"the runner ended before serving: {runner.communicate()}")
        assert f"ROS domain {ros_domain_id}" in line
        for args, service in (((), "/pick_shoe"), (("--plan",), "/plan_shoe")):
            status, answer = pick(ros_domain_id, *args)
            assert status == 1, answer
            assert answer["service"] == service and answer["success"] is False
            assert answer["message"].startswith("no_trajectory: no trajectory from "
                                                "/ptpnet/trajectory_robot within 2 s")
        # A service the served graph does not have (sim_camera is left out).
        status, answer = pick(ros_domain_id, "--reset", "--service-wait", "1")
        assert status == 2 and answer["service"] == "/sim_camera/reset", answer
        assert answer["message"] == (f"no /sim_camera/reset on ROS domain {ros_domain_id} "
                                     f"within 1 s: is sim_camera running? (a real camera has "
                                     f"no reset)")
        # A second cell on this domain would answer these calls and drive its own arm.
        second = subprocess.run([sys.executable, "-m", "ptpnet_ros.cell", *served,
                                 "--log-dir", str(tmp_path / "logs2")],
                                capture_output=True, text=True, timeout=60)
        assert second.returncode == 1, second
        assert (f"ptpnet cell: error: ROS domain {ros_domain_id} already has a cell's nodes "
                f"running (") in second.stderr
        assert "stop that cell (ptpnet cell --serve?) or pass another --domain-id" in \
            second.stderr
        assert not (tmp_path / "logs2").exists() or not any((tmp_path / "logs2").iterdir())
        # A call that is still waiting (for a trajectory, up to 2 s) when the cell stops.
        client = rclpy.create_node("served_test_client", context=ros_context)
        trigger = client.create_client(Trigger, "/pick_shoe")
        assert trigger.wait_for_service(timeout_sec=20.0)
        waiting = trigger.call_async(Trigger.Request())
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(client)
        executor.spin_until_future_complete(waiting, timeout_sec=0.3)
        assert not waiting.done()
        runner.send_signal(signal.SIGTERM)
        t_stop = time.monotonic()
        executor.spin_until_future_complete(waiting, timeout_sec=20.0)
        answered_s = time.monotonic() - t_stop
        out, err = runner.communicate(timeout=60)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if client is not None:
            client.destroy_node()
    assert waiting.done(), "the waiting call was never answered"
    assert waiting.result().message == "shutdown: pick_coordinator is shutting down"
    assert answered_s < 5.0
    assert runner.returncode == 0, err
    figures = json.loads(out)
    assert figures["n"] == 0 and figures["served_s"] > 0
    assert figures["shutdown_clean"] is True, figures["shutdown"]
    assert_all_gone(figures["shutdown"])


def test_latency_bench_resends_a_command_the_streamer_never_answered():
    from ptpnet_ros import motion_status as ms
    from ptpnet_ros.latency_bench import ExecutionProbe

    probe = ExecutionProbe(accept_wait_s=2.0)
    assert not probe.due(0.0)                      # the streamer has no joint state to start from
    probe.arm_heard()
    assert probe.due(0.0)
    probe.sent(0.0)
    assert not probe.due(1.9)                      # still waiting for an answer
    assert probe.due(2.1)                          # lost: the next trajectory may go
    assert probe.counts["unanswered"] == 1
    probe.sent(2.2)
    probe.on_status({"state": ms.ACCEPTED})
    assert not probe.due(60.0)                     # accepted: executing for as long as it takes
    probe.on_status({"state": ms.DONE, "first_setpoint_latency_ms": "131.5"})
    assert probe.due(60.1) and probe.first_setpoint_ms == [131.5]
    probe.sent(61.0)
    probe.on_status({"state": ms.REFUSED, "reason": "IK failed: out of reach"})
    probe.on_status({"state": ms.REFUSED, "reason": "a status nobody asked for"})
    assert probe.due(61.1)
    assert probe.counts == {"attempts": 3, "accepted": 1, "refused": 1, "aborted": 0,
                            "stopped": 0, "unanswered": 1,
                            "first_refusal": "IK failed: out of reach"}
    assert probe.first_setpoint_ms == [131.5]      # a refusal gives no setpoint figure
    assert not probe.stop_due(1e6)                 # stop_after_s 0: executions run to their end


def test_latency_bench_stops_each_accepted_execution_once_after_its_delay():
    from ptpnet_ros import motion_status as ms
    from ptpnet_ros.latency_bench import ExecutionProbe

    probe = ExecutionProbe(stop_after_s=0.1)
    probe.arm_heard()
    probe.sent(0.0)
    assert not probe.stop_due(5.0)                 # not accepted yet: nothing to stop
    probe.on_status({"state": ms.ACCEPTED}, 1.0)
    assert not probe.stop_due(1.05)
    assert probe.stop_due(1.1)
    probe.stop_requested()
    assert not probe.stop_due(2.0)                 # once
    assert not probe.due(2.0)                      # still executing until the streamer says so
    probe.on_status({"state": ms.ABORTED, "reason": "stopped on request after 40 of 900",
                     "first_setpoint_latency_ms": "88.0"}, 2.1)
    assert probe.due(2.2) and probe.first_setpoint_ms == [88.0]
    probe.sent(3.0)
    probe.on_status({"state": ms.ACCEPTED}, 3.0)
    probe.on_status({"state": ms.ABORTED, "reason": "/joint_states went stale",
                     "first_setpoint_latency_ms": "95.0"}, 3.05)
    assert not probe.stop_due(4.0)                 # over before its stop was due
    assert probe.counts["stopped"] == 1 and probe.counts["aborted"] == 1
    assert probe.first_setpoint_ms == [88.0, 95.0]


def test_latency_bench_splits_the_chain_into_its_stages():
    from ptpnet_ros.latency_bench import _stages

    ms = 1_000_000
    stamps = [0, 100 * ms, 200 * ms]
    ingest = {s: s + 5 * ms for s in stamps}
    segmented = {0: 30 * ms, 100 * ms: 140 * ms}            # frame 200 ms never segmented
    trajectory = {0: 40 * ms, 100 * ms: 160 * ms, 200 * ms: 300 * ms}
    out = _stages(stamps, ingest, segmented, trajectory)
    assert out["frames"] == 2
    assert out["ingest"] == out["ingest_step"] == 5.0
    assert out["segmentation"] == 35.0 and out["segmentation_step"] == 30.0
    assert out["inference"] == 50.0 and out["inference_step"] == 15.0
    assert _stages(stamps, {}, segmented, trajectory) == {"frames": 0}
