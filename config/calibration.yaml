# Hand-eye calibration of the cell (ptpnet_core.kinematics.load_calibration).
#
# Cell layout: base_link is the robot base, z up; the table top is the plane z = 0 in base_link
# (the robot stands on the table); shoes are placed in front of the robot, around
# x in [0.35, 0.65] m and y in [-0.25, 0.25] m.
#
# T_base_camera maps points in camera_color_optical_frame (x right, y down, z forward) to
# base_link. Given as a translation in metres plus a unit quaternion in ROS order
# [x, y, z, w] (as tf2 and easy_handeye write it); a 4x4 row-major `matrix:` is accepted
# instead of both.
#
# Nominal set-up: a RealSense D435 at (0.50, -0.45, 0.50) m, to the robot's right, looking
# down at the middle of the workspace (0.50, 0.00, 0.00) from 0.67 m, image x along base +x.
parent_frame: base_link
child_frame: camera_color_optical_frame
T_base_camera:
  translation: [0.50, -0.45, 0.50]
  rotation_xyzw: [-0.9336204116896669, 0.0, 0.0, 0.3582637671833657]
