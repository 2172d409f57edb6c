"""ptpnet core: all that is not ROS (geometry, camera, shoes, rendering, planning, learning).

This package never imports rclpy or ROS message packages.
"""

__version__ = "0.1.0"
