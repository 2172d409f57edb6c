# The arm that carries the hook (ptpnet_core.kinematics.RobotModel.from_config). Radians,
# seconds, metres.
#
# Cell layout: base_link is the robot base, z up; the table top is the plane z = 0 in base_link
# (the robot stands on the table). Shoes are placed in front of the robot, around
# x in [0.35, 0.65] m and y in [-0.25, 0.25] m. The camera calibration is in calibration.yaml.

# A UR5 from example-robot-data 6 (the wheel installs its URDFs under cmeel.prefix/share). Also
# accepted: an absolute path, or a path relative to this file.
urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
base_frame: base_link
# The tool flange; the hook mount T_flange_E (config/hook.yaml) is relative to it.
flange_frame: tool0
# The URDF's actuated joints, in its order (= the order of every joint vector and of
# /joint_states as the streamer publishes it).
joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
              wrist_1_joint, wrist_2_joint, wrist_3_joint]
# Position limits narrowing the URDF's +-2 pi: the shoulder pans within +-pi (one turn is enough
# for a workspace in front of the robot and avoids solutions a full turn apart), the upper arm
# stays above the horizontal of the shoulder (lift in [-pi, 0]: the elbow never dips toward the
# table), the elbow keeps the URDF's +-pi.
position_lower: [-3.141592653589793, -3.141592653589793, -3.141592653589793,
                 -6.283185307179586, -6.283185307179586, -6.283185307179586]
position_upper: [3.141592653589793, 0.0, 3.141592653589793,
                 6.283185307179586, 6.283185307179586, 6.283185307179586]
# Conservative motion limits for shoe picking, well inside a UR5's 3.15 rad/s: velocity (rad/s),
# acceleration (rad/s^2) and jerk (rad/s^3), per joint.
max_velocity: [1.2, 1.2, 1.2, 1.5, 1.5, 1.5]
max_acceleration: [3.0, 3.0, 3.0, 4.0, 4.0, 4.0]
max_jerk: [30.0, 30.0, 30.0, 40.0, 40.0, 40.0]
# Home: elbow up, flange pointing down, the hook's catch point E about 0.35 m above the table at
# (0.45, 0, 0.35) in base_link with the finger along +x (toward the shoes).
home: [-0.2487, -1.6708, 1.3955, -1.2955, -1.5708, -1.8195]
ik:
  max_iterations: 60              # one pose seeded near its solution
  first_waypoint_iterations: 300  # the first waypoint, seeded from the current joint state
  position_tolerance_m: 0.0005    # success bound on E's position error
  rotation_tolerance_deg: 0.2     # success bound on E's rotation error
  max_joint_step_rad: 0.5         # larger joint jump between dense path points = branch flip
  min_segment_m: 0.0005           # do not subdivide path steps below this (0.1 m per radian)
  densify_share: 0.65             # share of the path bound for joint-space lines (rest: timing)
  first_waypoint_restarts: 8      # perturbed seeds tried when the first waypoint fails from q_start
