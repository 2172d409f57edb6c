"""The ROS 2 environment works with nothing exported: a fresh interpreter of this environment,
started with no LD_LIBRARY_PATH, finds the wheels' shared libraries through the bootstrapper's
.pth hook, creates a node and imports ptpnet_ros."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

CHILD = textwrap.dedent("""
    import os
    import sys

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    import ptpnet_ros
    import ptpnet_ros.image_conversion

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(sys.argv[1]))
    node = rclpy.create_node("ptpnet_env_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.spin_once(timeout_sec=0.01)
    print("node", node.get_fully_qualified_name())
    print("ld", os.environ.get("LD_LIBRARY_PATH", ""))
    executor.shutdown()
    node.destroy_node()
    context.shutdown()
""")


def clean_env() -> dict[str, str]:
    """What a fresh login shell would have: no library path, no ROS or Python variables, and
    none of the bootstrapper's own marker that this test process inherited."""
    return {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp"), "LANG": "C.UTF-8"}


def test_clean_interpreter_finds_ros_libraries_and_creates_a_node(tmp_path, ros_domain_id):
    python = Path(sys.prefix) / "bin" / "python"
    result = subprocess.run(
        [str(python), "-c", CHILD, str(ros_domain_id)], env=clean_env(), cwd=tmp_path,
        capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, f"child failed:\n{result.stdout}\n{result.stderr}"
    lines = dict(line.split(" ", 1) for line in result.stdout.splitlines() if " " in line)
    assert lines["node"] == "/ptpnet_env_probe"
    # The library path the child ran with came from the hook, pointing into this environment.
    ld_parts = lines["ld"].split(os.pathsep)
    assert any(part.endswith(".libs") and Path(part).name.startswith("ros_")
               for part in ld_parts), lines["ld"]
    prefix = Path(sys.prefix).resolve()
    assert all(Path(part).resolve().is_relative_to(prefix) for part in ld_parts), lines["ld"]


def test_clean_environment_runs_the_ptpnet_entry_point(tmp_path):
    result = subprocess.run(
        [str(Path(sys.prefix) / "bin" / "ptpnet"), "--help"], env=clean_env(), cwd=tmp_path,
        capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "usage: ptpnet" in result.stdout
