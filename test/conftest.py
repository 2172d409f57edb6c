"""Fixtures shared by the test suites: a private ROS 2 context on a domain of this test run's own.

rclpy is imported inside the fixtures, so core tests never load it.
"""

from __future__ import annotations

import os

import pytest


def pytest_configure(config) -> None:
    """Stop at once, naming what is missing, when the real scans are not there: many suites
    (shoe import, the grids, the catalogue, evaluation on scans, the cell's scenes) use them,
    and without them each would fail on its own with a bare ``None``."""
    from ptpnet_core.paths import scans_dir

    if scans_dir() is None:
        raise pytest.UsageError(
            "the real scanned shoes are missing: the tests need the project's shared folder "
            "beside the checkout (../shared/shoes), or PTPNET_SCANS_DIR naming a folder of "
            "scans")


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    """A ROS_DOMAIN_ID for this pytest process (1..100), so that test runs going on at the same
    time on one machine do not discover each other's nodes. Graph tests pass it to the node
    processes they start through ``ROS_DOMAIN_ID``."""
    return 1 + os.getpid() % 100


@pytest.fixture
def ros_context(ros_domain_id):
    """An initialised private ``rclpy.Context`` on :func:`ros_domain_id`; shut down afterwards.

    Create nodes with ``rclpy.create_node(name, context=ros_context)`` and executors with
    ``SingleThreadedExecutor(context=ros_context)``; destroy the nodes before the test ends.
    """
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        if context.ok():
            context.shutdown()
