"""The core/ROS boundary: ``ptpnet_core`` never imports rclpy or a ROS message package, neither
when every one of its modules is imported (checked in a fresh interpreter) nor anywhere in its
source, lazy imports inside functions included (checked statically)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import ptpnet_core

CORE_DIR = Path(ptpnet_core.__file__).resolve().parent

# Top-level names of ROS 2 Python packages: the client library, its C-binding helpers, the
# message packages (DESIGN.md's list plus what they pull in) and the ament index.
ROS_PACKAGES = frozenset({
    "rclpy", "rpyutils", "rosidl_runtime_py", "rosidl_parser", "rosidl_pycommon",
    "rcl_interfaces", "builtin_interfaces", "unique_identifier_msgs", "action_msgs",
    "service_msgs", "type_description_interfaces", "rosgraph_msgs", "lifecycle_msgs",
    "sensor_msgs", "geometry_msgs", "trajectory_msgs", "std_msgs", "std_srvs",
    "visualization_msgs", "diagnostic_msgs", "nav_msgs", "shape_msgs", "stereo_msgs",
    "actionlib_msgs", "ament_index_python", "launch", "launch_ros", "ptpnet_ros",
})

CHILD = textwrap.dedent("""
    import importlib
    import json
    import pkgutil
    import sys

    import ptpnet_core

    imported, failed = [], {}
    for info in pkgutil.walk_packages(ptpnet_core.__path__, "ptpnet_core."):
        if info.name.rsplit(".", 1)[-1] == "__main__":
            continue  # importing a __main__ runs it
        try:
            importlib.import_module(info.name)
        except Exception as exc:
            failed[info.name] = f"{type(exc).__name__}: {exc}"
        else:
            imported.append(info.name)
    tops = sorted({name.split(".")[0] for name in sys.modules})
    print(json.dumps({"imported": imported, "failed": failed, "top_level": tops}))
""")


def _offending_names(node: ast.AST) -> list[str]:
    """Modules that one AST node imports: import statements and literal dynamic imports."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        return [node.module]
    if isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
        if name in ("import_module", "__import__") and isinstance(node.args[0].value, str):
            return [node.args[0].value]
    return []


def ros_imports(source: str, filename: str = "<source>") -> list[tuple[int, str]]:
    """(line, module) for every import of a ROS package in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source, filename=filename)):
        for module in _offending_names(node):
            if module.split(".")[0] in ROS_PACKAGES:
                found.append((node.lineno, module))
    return sorted(found)


def test_importing_every_core_module_loads_no_ros(tmp_path):
    result = subprocess.run([sys.executable, "-c", CHILD], cwd=tmp_path, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert not report["failed"], f"core modules failed to import: {report['failed']}"
    # The walk really reached the package, its subpackages and their modules.
    for module in ("ptpnet_core.se3", "ptpnet_core.camera", "ptpnet_core.mesh",
                   "ptpnet_core.cli", "ptpnet_core.cli.bench"):
        assert module in report["imported"]
    expected = {p.relative_to(CORE_DIR.parent).with_suffix("").as_posix().replace("/", ".")
                for p in CORE_DIR.rglob("*.py") if p.stem not in ("__init__", "__main__")}
    unreached = sorted(expected - set(report["imported"]))
    assert not unreached, f"not reached by the package walk (a folder without __init__.py is " \
                          f"not installed either): {unreached}"
    loaded = sorted(set(report["top_level"]) & ROS_PACKAGES)
    assert not loaded, f"importing ptpnet_core loaded ROS packages: {loaded}"


def test_no_core_source_imports_ros():
    offences = []
    sources = sorted(CORE_DIR.rglob("*.py"))
    assert len(sources) >= 5
    for path in sources:
        for line, module in ros_imports(path.read_text(), str(path)):
            offences.append(f"{path.relative_to(CORE_DIR.parent)}:{line}: {module}")
    assert not offences, "ptpnet_core must not import ROS:\n" + "\n".join(offences)


@pytest.mark.parametrize(("source", "expected"), [
    ("import rclpy", [(1, "rclpy")]),
    ("import numpy, rclpy.node as rn", [(1, "rclpy.node")]),
    ("from sensor_msgs.msg import Image", [(1, "sensor_msgs.msg")]),
    ("def f():\n    from geometry_msgs.msg import Pose\n    return Pose",
     [(2, "geometry_msgs.msg")]),
    ("import importlib\nimportlib.import_module('std_msgs.msg')", [(2, "std_msgs.msg")]),
    ("__import__('rclpy')", [(1, "rclpy")]),
    ("from . import rclpy_free\nimport rclpyx\nimport numpy as rclpy", []),
    ("s = 'import rclpy'", []),
])
def test_static_check_finds_ros_imports(source, expected):
    assert ros_imports(source) == expected
