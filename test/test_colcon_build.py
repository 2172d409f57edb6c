"""The package builds with colcon and installs the layout ``ros2 run`` expects.

A copy of the source tree is built into a temporary workspace (the checkout stays clean), the
install's own ``setup.sh`` is sourced the way a user would, and every console script that
setup.py declares is resolved through ``ament_index_python`` exactly as ``ros2 run`` does
(``<get_package_prefix>/lib/ptpnet_ros/<exe>``, executable). ``ptpnet --help`` then runs from
there.
"""

from __future__ import annotations

import os
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import setuptools

PACKAGE = "ptpnet_ros"
REPO = Path(__file__).resolve().parents[1]
# Never copied into the workspace: environments, VCS data, build outputs, run outputs and caches
# (the top-level entries of .gitignore), only at the top so that a subpackage named "data" or
# "log" still travels.
TOP_LEVEL_SKIP = frozenset({".venv", ".git", "build", "install", "log", "out", "data", "runs",
                            ".pytest_cache", ".ruff_cache"})
ANYWHERE_SKIP = ("__pycache__", ".egg-info")
BUILD_OUTPUTS = ("build", "install", "log")


def _ignore(directory: str, names: list[str]) -> set[str]:
    skip = {n for n in names if n.endswith(ANYWHERE_SKIP)}
    if Path(directory).resolve() == REPO:
        skip |= TOP_LEVEL_SKIP & set(names)
    return skip


def setup_kwargs(setup_py: Path) -> dict:
    """The keyword arguments setup.py passes to ``setuptools.setup`` (so the test follows
    whatever setup.py declares, new nodes included)."""
    captured: dict = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
        mp.chdir(setup_py.parent)
        runpy.run_path(str(setup_py), run_name="__main__")
    assert captured, f"{setup_py} did not call setuptools.setup"
    return captured


def console_scripts(kwargs: dict) -> list[str]:
    entries = kwargs.get("entry_points", {}).get("console_scripts", [])
    return [entry.split("=", 1)[0].strip() for entry in entries]


def clean_env() -> dict[str, str]:
    """A fresh shell: no ROS, Python or library-path variables inherited from this process."""
    return {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/tmp"), "LANG": "C.UTF-8"}


def colcon_executable() -> str:
    beside_python = Path(sys.executable).parent / "colcon"
    found = str(beside_python) if beside_python.exists() else shutil.which("colcon")
    assert found, "colcon is not installed (it comes with the 'dev' extra of setup.py)"
    return found


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """Build the package once; yields (workspace root, source copy, sourced environment)."""
    outputs_before = {name for name in BUILD_OUTPUTS if (REPO / name).exists()}
    root = tmp_path_factory.mktemp("colcon_ws")
    src = root / "src" / "ptpnet"
    shutil.copytree(REPO, src, ignore=_ignore, symlinks=True)
    env = dict(os.environ)
    for var in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        env.pop(var, None)
    env["COLCON_HOME"] = str(root / "colcon_home")  # no user defaults (e.g. symlink-install)
    result = subprocess.run(
        [colcon_executable(), "--log-base", str(root / "log"), "build",
         "--base-paths", str(root / "src"), "--build-base", str(root / "build"),
         "--install-base", str(root / "install"),
         "--event-handlers", "console_direct-", "console_start_end-"],
        cwd=root, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, (
        f"colcon build failed:\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}\n"
        f"logs in {root / 'log'}")
    sourced = subprocess.run(
        ["sh", "-c", f'. "{root / "install" / "setup.sh"}" && env -0'],
        env=clean_env(), capture_output=True, check=True, timeout=60)
    sourced_env = dict(item.split("=", 1) for item in sourced.stdout.decode().split("\0")
                       if "=" in item)
    yield root, src, sourced_env
    # Building must not have written next to the checkout's sources.
    created = {name for name in BUILD_OUTPUTS if (REPO / name).exists()} - outputs_before
    assert not created, f"the colcon test left {sorted(created)} in {REPO}"


def package_prefix(sourced_env: dict[str, str]) -> Path:
    """The prefix ``ros2 run`` would use: ``get_package_prefix`` under the sourced
    AMENT_PREFIX_PATH."""
    from ament_index_python.packages import get_package_prefix

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AMENT_PREFIX_PATH", sourced_env["AMENT_PREFIX_PATH"])
        return Path(get_package_prefix(PACKAGE))


def test_sourcing_the_install_finds_the_package(workspace):
    root, _, sourced_env = workspace
    prefix = package_prefix(sourced_env)
    assert prefix == root / "install" / PACKAGE
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file()


def test_share_files_are_installed(workspace):
    _, src, sourced_env = workspace
    prefix = package_prefix(sourced_env)
    share = prefix / "share" / PACKAGE
    assert (share / "package.xml").read_text() == (src / "package.xml").read_text()
    assert (share / "config" / "camera.yaml").read_text() == \
        (src / "config" / "camera.yaml").read_text()
    missing = [f"{dest}/{Path(f).name}" for dest, files in setup_kwargs(src / "setup.py")
               ["data_files"] for f in files if not (prefix / dest / Path(f).name).is_file()]
    assert not missing, f"data_files not installed: {missing}"


def test_every_console_script_resolves_like_ros2_run(workspace):
    _, src, sourced_env = workspace
    names = console_scripts(setup_kwargs(src / "setup.py"))
    assert "ptpnet" in names
    lib = package_prefix(sourced_env) / "lib" / PACKAGE
    for name in names:
        exe = lib / name
        assert exe.is_file(), f"{name} is not installed in {lib}"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"


def test_ptpnet_help_runs_from_the_install(workspace):
    _, _, sourced_env = workspace
    exe = package_prefix(sourced_env) / "lib" / PACKAGE / "ptpnet"
    result = subprocess.run([str(exe), "--help"], env=sourced_env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "usage: ptpnet" in result.stdout


def test_sourced_python_imports_the_installed_packages(workspace):
    _, _, sourced_env = workspace
    prefix = package_prefix(sourced_env)
    code = "import ptpnet_core, ptpnet_ros\nprint(ptpnet_core.__file__, ptpnet_ros.__file__)"
    result = subprocess.run([sys.executable, "-c", code], env=sourced_env, capture_output=True,
                            text=True, timeout=60, cwd=prefix)
    assert result.returncode == 0, result.stderr
    for path in result.stdout.split():
        assert Path(path).resolve().is_relative_to(prefix), f"{path} is not from {prefix}"


def test_build_writes_nothing_next_to_the_sources(workspace):
    _, src, _ = workspace
    written = sorted(p.name for p in src.iterdir()
                     if p.name in BUILD_OUTPUTS or p.name.endswith(".egg-info"))
    assert not written, f"colcon wrote {written} into the source tree"
