"""The ``main()`` every ptpnet node shares: init, build the node, spin, exit quietly on Ctrl-C or
external shutdown, always destroy the node, and turn a ``PtpnetError`` raised while building
it (bad parameters, missing model file) into one fatal log line and exit status 1.

Jazzy's ``rclpy.init()`` returns None, so this is the try/finally form of
ros2/demos ``demo_nodes_py`` (jazzy branch), not rolling's ``with rclpy.init():``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node

from ptpnet_core.errors import PtpnetError


def run_node(make_node: Callable[[], Node], logger_name: str,
             args: Sequence[str] | None = None, threads: int = 1) -> int:
    """Run one node until shutdown.

    :param make_node: builds the node (its class, usually) on the default context.
    :param logger_name: the node's name, for the fatal line when it cannot be built.
    :param args: command-line arguments for ``rclpy.init`` (None: ``sys.argv``).
    :param threads: 1 spins every callback in this thread (``SingleThreadedExecutor``); more
        lets callbacks of different callback groups run at once (``MultiThreadedExecutor``).
    :returns: the process exit status: 0 after a clean shutdown, 1 if the node refused to start.
    """
    rclpy.init(args=args)
    node: Node | None = None
    executor: Executor | None = None
    try:
        node = make_node()
        executor = SingleThreadedExecutor() if threads <= 1 else MultiThreadedExecutor(threads)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # A callback that was publishing when Ctrl-C shut the context down raises rclpy's
        # RCLError ("publisher's context is invalid"): that is the shutdown, not a failure.
        if rclpy.ok():
            raise
    except PtpnetError as exc:
        rclpy.logging.get_logger(logger_name).fatal(f"cannot start: {exc}")
        return 1
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
