"""``run_node``, the ``main()`` of every node, in its own process as ``ros2 run`` starts one:
on SIGINT or SIGTERM the node is destroyed (its worker threads stopped) while the context is
still valid, and the process exits 0. rclpy's own SIGINT handler shut the context down under a
publishing worker thread, and the inference node died of SIGSEGV at about one cell shutdown in
three."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A node with a worker thread that publishes as fast as it can, as the inference node's does;
# it prints what it saw when it is destroyed.
NODE = textwrap.dedent("""
    import sys, threading
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import String
    import ptpnet_ros.spin as spin
    from ptpnet_ros.spin import run_node

    make_executor = spin.make_executor

    def announced(threads):
        executor = make_executor(threads)
        print(f"executor {type(executor).__name__}", flush=True)
        return executor

    spin.make_executor = announced

    class Busy(Node):
        def __init__(self):
            super().__init__("busy")
            self.pub = self.create_publisher(String, "/ptpnet_test/busy", 10)
            self.stop = threading.Event()
            self.errors = []
            self.sent = 0
            self.worker = threading.Thread(target=self.work, daemon=True)
            self.worker.start()
            self.create_timer(0.05, lambda: print("spinning", flush=True))

        def work(self):
            while not self.stop.is_set():
                try:
                    self.pub.publish(String(data="x"))
                    self.sent += 1
                except Exception as exc:
                    self.errors.append(f"{type(exc).__name__}: {exc}")
                    return

        def destroy_node(self):
            ok = rclpy.ok()
            self.stop.set()
            self.worker.join(5.0)
            print(f"destroyed context_ok={ok} sent={self.sent} errors={self.errors}",
                  flush=True)
            super().destroy_node()

    sys.exit(run_node(Busy, "busy"))
""")


def start(tmp_path, ignore_sigint: bool = False, executor: str = "") -> subprocess.Popen:
    script = tmp_path / "busy_node.py"
    script.write_text(NODE)
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50), PYTHONUNBUFFERED="1",
               PTPNET_EXECUTOR=executor)
    # A process started in the background by a non-interactive shell inherits SIGINT ignored.
    preexec = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, preexec_fn=preexec)
    deadline = time.monotonic() + 60.0
    proc.executor = None
    while True:
        line = proc.stdout.readline()
        assert line, f"the node ended before spinning:\n{proc.stderr.read()}"
        if line.startswith("executor"):
            proc.executor = line.split()[1]
        if line.startswith("spinning"):
            return proc
        assert time.monotonic() < deadline, "the node did not start spinning within 60 s"


@pytest.mark.parametrize("signum, ignore_sigint, executor", [
    (signal.SIGINT, False, ""), (signal.SIGINT, True, ""), (signal.SIGTERM, False, ""),
    (signal.SIGINT, False, "single"), (signal.SIGTERM, False, "single")])
def test_a_signal_destroys_the_node_before_the_context_goes(tmp_path, signum, ignore_sigint,
                                                            executor):
    proc = start(tmp_path, ignore_sigint, executor)
    # The timer's lines came through it: the events executor by default, the wait-set one
    # when asked for.
    assert proc.executor == ("SingleThreadedExecutor" if executor else "EventsExecutor")
    time.sleep(0.3)
    proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=20.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the node did not stop within 20 s of the signal") from None
    assert proc.returncode == 0, (proc.returncode, err)
    destroyed = [line for line in out.splitlines() if line.startswith("destroyed")]
    assert len(destroyed) == 1, out
    assert "context_ok=True" in destroyed[0], destroyed[0]
    assert "errors=[]" in destroyed[0], destroyed[0]
    assert "sent=0" not in destroyed[0], destroyed[0]
    assert "Traceback" not in err, err


def test_an_unknown_executor_is_a_fatal_line_and_exit_status_1(tmp_path):
    script = tmp_path / "busy_node.py"
    script.write_text(NODE)
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50), PTPNET_EXECUTOR="fast")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env=env, timeout=60.0)
    assert done.returncode == 1, (done.returncode, done.stderr)
    assert "PTPNET_EXECUTOR='fast': expected one of ['events', 'single']" in done.stderr
    assert "Traceback" not in done.stderr


def test_make_executor_serves_a_node_of_its_own_context(ros_context, monkeypatch):
    """The latency bench spins its node on a private context with the nodes' executor: the
    executor must deliver that node's messages, and it is the events executor by default."""
    import rclpy
    from std_msgs.msg import String

    from ptpnet_ros.spin import make_executor

    monkeypatch.delenv("PTPNET_EXECUTOR", raising=False)
    executor = make_executor(1, context=ros_context)
    assert type(executor).__name__ == "EventsExecutor"
    node = rclpy.create_node("executor_under_test", context=ros_context)
    heard = []
    try:
        executor.add_node(node)
        node.create_subscription(String, "/ptpnet_test/private", lambda m: heard.append(m.data),
                                 10)
        pub = node.create_publisher(String, "/ptpnet_test/private", 10)
        deadline = time.monotonic() + 10.0
        while not heard and time.monotonic() < deadline:
            pub.publish(String(data="here"))
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert heard and heard[0] == "here"


# A node whose timer fails on its first ticks, as a callback fails on a garbage message: a
# core check (a PtpnetError) twice, a bug (a ValueError) once, then it serves.
FAILING = textwrap.dedent("""
    import sys
    from rclpy.node import Node
    from ptpnet_core.errors import GeometryError
    from ptpnet_ros.spin import run_node

    class Failing(Node):
        def __init__(self):
            super().__init__("failing")
            self.ticks = 0
            self.create_timer(0.05, self.tick)

        def tick(self):
            self.ticks += 1
            if self.ticks <= 2:
                raise GeometryError(f"transform {self.ticks} holds NaN or inf")
            if self.ticks == 3:
                raise ValueError("a bug in a callback")
            print(f"served tick {self.ticks}", flush=True)

    sys.exit(run_node(Failing, "failing"))
""")


def test_a_callback_that_raises_is_logged_and_the_node_keeps_serving(tmp_path):
    script = tmp_path / "failing_node.py"
    script.write_text(FAILING)
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 50), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        assert line.startswith("served tick 4"), (line, proc.poll())
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, (proc.returncode, err)
    assert "cannot start" not in err
    assert ("a callback failed and its input was dropped; still serving: GeometryError: "
            "transform 1 holds NaN or inf") in err
    # The second one of a kind within the throttle period is counted, not logged.
    assert err.count("still serving: GeometryError") == 1, err
    # A failure that is not a PtpnetError is a bug: its line carries the traceback.
    bug = err[err.index("ValueError: a bug in a callback"):]
    assert "Traceback (most recent call last)" in bug and "in tick" in bug
