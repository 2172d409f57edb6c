"""One ament_python package, ``ptpnet_ros``, installing ``ptpnet_core`` and ``ptpnet_ros``.

colcon builds it in a sourced Jazzy workspace; pip installs it for development, with the ROS 2
Jazzy wheels from PyPI as the ``ros`` extra.
"""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "ptpnet_ros"
HERE = Path(__file__).resolve().parent

# Every executable `ros2 run ptpnet_ros <name>` resolves: one module with a main() per node.
NODES = (
    "rgbd_ingest",
    "segmentation",
    "inference",
    "camera_to_robot",
    "trajectory_streamer",
    "pick_coordinator",
    "sim_camera",
    "sim_arm",
)
CONSOLE_SCRIPTS = [
    "ptpnet = ptpnet_core.cli:main",
    *(f"{node} = ptpnet_ros.{node}:main" for node in NODES),
]


def share_files(folder: str) -> list[tuple[str, list[str]]]:
    """Map every file under ``folder`` to ``share/ptpnet_ros/<folder>/...`` keeping subfolders."""
    entries: dict[str, list[str]] = {}
    for path in sorted((HERE / folder).rglob("*")):
        if path.is_file():
            rel = path.relative_to(HERE)
            entries.setdefault(f"share/{PACKAGE}/{rel.parent}", []).append(str(rel))
    return sorted(entries.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["ptpnet_core", "ptpnet_core.*", "ptpnet_ros", "ptpnet_ros.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *share_files("config"),
        *share_files("models"),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "PyYAML>=6.0",
        "opencv-python-headless>=4.8",
        "scikit-image>=0.21",
        "numba>=0.59",
        "tqdm>=4.60",
        "torch>=2.2",
        "pin>=3.0",
        "ruckig>=0.12",
        "example-robot-data>=4.1",
    ],
    extras_require={
        # ROS 2 Jazzy from PyPI wheels. ros-wheels-bootstrapper installs a .pth hook that puts
        # the wheels' ros_*.libs folders on LD_LIBRARY_PATH by re-executing the interpreter once
        # at start-up, so every entry point and every test process finds librmw_fastrtps_cpp.so.
        "ros": [
            "ros-jazzy-rclpy",
            "ros-jazzy-common-interfaces",
            "ros-jazzy-rmw-fastrtps-cpp",
            "ros-wheels-bootstrapper",
        ],
        "dev": [
            "pytest>=7",
            "ruff>=0.5",
            "colcon-core",
            "colcon-ros",
            "colcon-python-setup-py",
        ],
    },
    zip_safe=True,
    maintainer="ptpnet developers",
    maintainer_email="ptpnet@example.com",
    description="Pixels to Plans: hook trajectories for shoe picking from one RGB-D frame.",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
