# camera_to_robot (ptpnet_ros.camera_to_robot.CameraToRobotConfig): /ptpnet/trajectory in the
# camera optical frame -> /ptpnet/trajectory_robot in base_link through T_base_camera.
camera_to_robot:
  ros__parameters:
    calibration_path: ""    # empty: config/calibration.yaml of the installed package
    camera_frame: camera_color_optical_frame
    base_frame: base_link
    log_period_s: 2.0
