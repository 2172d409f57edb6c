"""The ``main()`` every ptpnet node shares: init, build the node, spin, exit quietly on Ctrl-C or
external shutdown, always destroy the node, and turn a ``PtpnetError`` raised while building
it (bad parameters, missing model file) into one fatal log line and exit status 1. An
exception a callback raises once the node serves is logged and its input dropped
(``CallbackFailures``): the node keeps serving.

Jazzy's ``rclpy.init()`` returns None, so this is the try/finally form of
ros2/demos ``demo_nodes_py`` (jazzy branch), not rolling's ``with rclpy.init():``.

Signals are handled here, not by rclpy. rclpy's own handler shuts the context down the moment
SIGINT arrives, while a node's worker thread may be publishing on it: the inference node then
died of SIGSEGV at shutdown about once in three cell runs. Here SIGINT and SIGTERM only ask the
spin loop to stop (a second signal raises ``KeyboardInterrupt``); the node is destroyed (which
stops its workers) and only then is the context shut down. The handlers are installed even
when the process inherited SIGINT ignored, as one started in the background by a
non-interactive shell does.

Executor. A node spun by one thread gets rclpy's ``EventsExecutor`` (experimental in Jazzy,
backported in rclpy 7.1.4): callbacks are queued by the middleware's events in C++ instead of a
wait set being rebuilt in Python on every wake-up. In the cell most of the CPU that is not the
networks went to that bookkeeping: ``sim_arm`` and ``trajectory_streamer`` took a quarter of a
core each just to pass ``/joint_states`` at 125 Hz. With it, image → trajectory fell from 84
and 94 ms to 67 and 75 ms median (``ptpnet bench latency``, alternating, 2026-12-19).
``PTPNET_EXECUTOR=single`` in the environment brings back the ``SingleThreadedExecutor``, and
an rclpy without the events executor gets it too. Nodes with ``threads`` > 1 (callback groups
that run at once) keep the ``MultiThreadedExecutor``.
"""

from __future__ import annotations

import os
import signal
import traceback
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ptpnet_core.errors import ConfigError, PtpnetError
from ptpnet_ros.log_throttle import ThrottledLog

#: Longest wait inside the executor, so that Ctrl-C is acted on within it.
SPIN_WAIT_S = 0.1
#: Shortest time between two error lines of one kind of callback failure, seconds.
CALLBACK_FAILURE_LOG_S = 2.0
#: Environment variable that picks the executor of single-threaded nodes: "events" (default)
#: or "single".
EXECUTOR_ENV = "PTPNET_EXECUTOR"
EXECUTORS = ("events", "single")


def make_executor(threads: int = 1, context=None) -> Executor:
    """The executor ``run_node`` spins a node with (module docstring).

    :param context: the rclpy context it serves (None: the default one), for a program with
        its own context such as the latency bench.
    :raises ConfigError: when ``PTPNET_EXECUTOR`` names no executor.
    """
    if threads > 1:
        return MultiThreadedExecutor(threads, context=context)
    choice = os.environ.get(EXECUTOR_ENV, "events") or "events"
    if choice not in EXECUTORS:
        raise ConfigError(f"{EXECUTOR_ENV}={choice!r}: expected one of {list(EXECUTORS)}")
    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class _StopRequest:
    """Set by SIGINT/SIGTERM. The first signal only asks the spin loop to stop (an exception
    raised at an arbitrary point lands inside rclpy's C++ → Python conversions, where pybind11
    turns it into a RuntimeError that killed the streamer at shutdown); a second one raises
    ``KeyboardInterrupt``, for a callback that does not return."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt(signal.Signals(signum).name)
        self.requested = True

    def install(self, *signals: signal.Signals) -> None:
        for signum in signals:
            signal.signal(signum, self)


class CallbackFailures:
    """What ``run_node`` does with an exception a callback raised while the node serves: the
    input it was handling is dropped, the node goes on. One error line per kind of failure
    every ``CALLBACK_FAILURE_LOG_S`` (with how many since), the traceback with the first line
    of a kind that is not a ``PtpnetError`` (that one is a bug, and the line should say
    where). Before this, a core check raising inside a callback (a depth image with negative
    values reaching ``segmentation``, an overflowing pose reaching ``camera_to_robot``) ended
    the node with "cannot start"."""

    def __init__(self, logger) -> None:
        self._log = ThrottledLog(logger, CALLBACK_FAILURE_LOG_S)
        self._traced: set[str] = set()

    def report(self, exc: BaseException) -> None:
        kind = type(exc).__name__
        text = f"a callback failed and its input was dropped; still serving: {kind}: {exc}"
        if not isinstance(exc, PtpnetError) and kind not in self._traced:
            self._traced.add(kind)
            text += "\n" + "".join(traceback.format_exception(exc)).rstrip()
        self._log.report(kind, text, level="error")


def run_node(make_node: Callable[[], Node], logger_name: str,
             args: Sequence[str] | None = None, threads: int = 1) -> int:
    """Run one node until shutdown.

    :param make_node: builds the node (its class, usually) on the default context.
    :param logger_name: the node's name, for the fatal line when it cannot be built.
    :param args: command-line arguments for ``rclpy.init`` (None: ``sys.argv``).
    :param threads: 1 spins every callback in this thread (``EventsExecutor``, see the module
        docstring); more lets callbacks of different callback groups run at once
        (``MultiThreadedExecutor``).
    :returns: the process exit status: 0 after a clean shutdown, 1 if the node refused to start
        (a ``PtpnetError`` while building it).
    """
    stop = _StopRequest()
    stop.install(signal.SIGINT, signal.SIGTERM)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    executor: Executor | None = None
    try:
        try:
            # The executor first: a bad PTPNET_EXECUTOR is refused before the node loads
            # models.
            executor = make_executor(threads)
            node = make_node()
            executor.add_node(node)
        except PtpnetError as exc:
            rclpy.logging.get_logger(logger_name).fatal(f"cannot start: {exc}")
            return 1
        failures = CallbackFailures(node.get_logger())
        # Bounded waits, so that a stop request is seen within SPIN_WAIT_S.
        while rclpy.ok() and not stop.requested:
            try:
                executor.spin_once(timeout_sec=SPIN_WAIT_S)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:
                # A callback that was publishing when Ctrl-C shut the context down raises
                # rclpy's RCLError ("publisher's context is invalid"): that is the shutdown.
                if not rclpy.ok() or stop.requested:
                    break
                failures.report(exc)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A second Ctrl-C or a SIGTERM during the teardown ends the process at once.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, signal.SIG_DFL)
        # A node whose service callbacks wait (pick_coordinator) wakes them here, while
        # their services can still send the answer; destroyed first, the answer was lost and
        # the caller waited out its own timeout.
        prepare = getattr(node, "prepare_shutdown", None)
        if prepare is not None:
            prepare()
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
