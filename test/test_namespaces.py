"""Every node's topics and services are relative names: in the root namespace they resolve to
DESIGN.md's table (``/ptpnet/trajectory``, ``/pick_shoe``, ``/joint_states`` …), and started
with ``--ros-args -r __ns:=/cell2`` a node moves all of them under ``/cell2``, so two cells (or
two arms) can share one ROS domain. Only ``/diagnostics`` stays absolute, where the
diagnostic aggregator listens, with rclpy's own ``/rosout`` and ``/parameter_events``."""

from __future__ import annotations

import importlib
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray

from ptpnet_core.se3 import make_transform
from ptpnet_ros import qos
from ptpnet_ros.conversions import matrices_to_pose_array, ns_to_stamp

#: Names a node may keep absolute in any namespace.
GLOBAL_NAMES = {"/diagnostics", "/rosout", "/parameter_events"}

NODES = {
    "rgbd_ingest": "RgbdIngestNode",
    "segmentation": "SegmentationNode",
    "inference": "InferenceNode",
    "camera_to_robot": "CameraToRobotNode",
    "trajectory_streamer": "TrajectoryStreamer",
    "pick_coordinator": "PickCoordinator",
    "sim_camera": "SimCameraNode",
    "sim_arm": "SimArm",
}


def resolved_names(node) -> dict[str, set[str]]:
    """The fully qualified names a node uses (rclpy gives topics resolved and services as
    written)."""
    return {"publishes": {p.topic_name for p in node.publishers},
            "subscribes": {s.topic_name for s in node.subscriptions},
            "serves": {node.resolve_service_name(s.srv_name) for s in node.services},
            "calls": {node.resolve_service_name(c.srv_name) for c in node.clients}}


@pytest.mark.parametrize("module", sorted(NODES))
def test_a_node_started_in_a_namespace_keeps_every_topic_and_service_inside_it(module,
                                                                               ros_context):
    cls = getattr(importlib.import_module(f"ptpnet_ros.{module}"), NODES[module])
    root = cls(context=ros_context)
    try:
        in_root = resolved_names(root)
    finally:
        root.destroy_node()
    moved = cls(context=ros_context, namespace="/cell2")
    try:
        in_cell2 = resolved_names(moved)
    finally:
        moved.destroy_node()
    assert in_root["publishes"] - GLOBAL_NAMES, f"{module} publishes nothing of its own"
    for kind in in_root:
        own = in_root[kind] - GLOBAL_NAMES
        # The same names, one namespace down.
        assert in_cell2[kind] - GLOBAL_NAMES == {f"/cell2{name}" for name in own}, (module, kind)
        assert in_cell2[kind] & GLOBAL_NAMES == in_root[kind] & GLOBAL_NAMES


def test_the_design_tables_names_in_the_root_namespace(ros_context):
    """The table's contract, checked where a user reads it: the names of the root namespace."""
    from ptpnet_ros.inference import InferenceNode
    from ptpnet_ros.pick_coordinator import PickCoordinator
    from ptpnet_ros.rgbd_ingest import RgbdIngestNode

    ingest = RgbdIngestNode(context=ros_context)
    inference = InferenceNode(context=ros_context)
    coordinator = PickCoordinator(context=ros_context)
    try:
        assert {"/camera/camera/color/image_raw",
                "/camera/camera/aligned_depth_to_color/image_raw",
                "/camera/camera/color/camera_info"} <= resolved_names(ingest)["subscribes"]
        assert "/ptpnet/trajectory" in resolved_names(inference)["publishes"]
        assert "/pick_shoe" in resolved_names(coordinator)["serves"]
    finally:
        for node in (ingest, inference, coordinator):
            node.destroy_node()


def test_two_namespaced_cells_on_one_domain_do_not_hear_each_other(ros_context, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ptpnet_ros.camera_to_robot import CameraToRobotNode

    cells = [CameraToRobotNode(context=ros_context, namespace=ns) for ns in ("/cell1", "/cell2")]
    probe = rclpy.create_node("namespace_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (*cells, probe):
        executor.add_node(node)
    received: dict[str, list] = {"/cell1": [], "/cell2": []}
    try:
        pub = probe.create_publisher(PoseArray, "/cell1/ptpnet/trajectory", qos.LATCHED)
        subs = [probe.create_subscription(PoseArray, f"{ns}/ptpnet/trajectory_robot",
                                          received[ns].append, qos.LATCHED)
                for ns in received]
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() < 1 or any(s.get_publisher_count() < 1 for s in subs):
            assert time.monotonic() < deadline, "the namespaced nodes never matched the probe"
            executor.spin_once(timeout_sec=0.02)
        assert pub.get_subscription_count() == 1  # /cell2's node does not listen on /cell1
        waypoints = np.stack([make_transform(np.eye(3), [0.0, 0.0, 0.5])] * 9)
        pub.publish(matrices_to_pose_array(waypoints, "camera_color_optical_frame",
                                           ns_to_stamp(1_000_000_000)))
        deadline = time.monotonic() + 20.0
        while not received["/cell1"]:
            assert time.monotonic() < deadline, "/cell1 never moved its trajectory"
            executor.spin_once(timeout_sec=0.02)
        for _ in range(25):  # give a wrongly wired /cell2 the chance to answer too
            executor.spin_once(timeout_sec=0.02)
        assert len(received["/cell1"]) == 1 and received["/cell2"] == []
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in (*cells, probe):
            node.destroy_node()


def test_a_namespaced_coordinator_names_its_own_topics_in_its_answers(ros_context):
    """The answers a user reads name the topics of the cell they called, not the root's."""
    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from std_srvs.srv import Trigger

    from ptpnet_ros.params import as_overrides
    from ptpnet_ros.pick_coordinator import PickCoordinator

    coordinator = PickCoordinator(context=ros_context, namespace="/cell2",
                                  parameter_overrides=as_overrides({"trajectory_timeout_s": 0.5}))
    caller = rclpy.create_node("namespace_caller", context=ros_context)
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    for node in (coordinator, caller):
        executor.add_node(node)
    try:
        client = caller.create_client(Trigger, "/cell2/pick_shoe")
        deadline = time.monotonic() + 20.0
        while not client.service_is_ready():
            assert time.monotonic() < deadline, "/cell2/pick_shoe never appeared"
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=20.0)
        assert future.done()
        assert future.result().message == ("no_trajectory: no trajectory from "
                                           "/cell2/ptpnet/trajectory_robot within 0.5 s: is "
                                           "the inference node running?")
    finally:
        executor.shutdown(timeout_sec=1.0)
        for node in (coordinator, caller):
            node.destroy_node()
