"""ptpnet ROS 2 side: thin rclpy adapters over :mod:`ptpnet_core`.

Each node in this package reads its parameters, creates its publishers, subscriptions and
services, converts messages with :mod:`ptpnet_ros.image_conversion` (our cv_bridge for
``sensor_msgs/msg/Image``) and calls one core function per callback. Nothing here holds the
method itself; ``ptpnet_core`` never imports rclpy, so everything below the message layer is
testable without ROS.

How the ROS 2 libraries get found: in the development environment (``make setup``), ROS 2 Jazzy
comes from PyPI wheels whose shared libraries live in ``site-packages/ros_*.libs``. The
``ros-wheels-bootstrapper`` package installs a ``.pth`` hook that, on the first start of every
interpreter of that environment, re-executes it once with those folders on ``LD_LIBRARY_PATH``;
so ``import rclpy``, the console scripts and test subprocesses work without anyone exporting
anything. Built with colcon in a sourced Jazzy workspace, the package needs none of this: the
workspace's setup script puts the system ROS libraries on the path, and ``ros2 run ptpnet_ros
<executable>`` finds the executables under ``lib/ptpnet_ros``.
"""
