# trajectory_streamer (ptpnet_ros.trajectory_streamer.StreamerConfig): IK + ruckig timing of a
# hook trajectory in base_link, streamed as joint setpoints. ROS 2 parameter-file format.
trajectory_streamer:
  ros__parameters:
    control_rate_hz: 125.0        # setpoint rate, Hz (the controller's update rate)
    max_deviation_m: 0.005        # path bound for IK densification + timing, metres
    joint_state_timeout_s: 0.5    # older joint states are stale: refuse / stop streaming
    base_frame: base_link         # frame the trajectories must be given in
    robot_config: ""              # robot YAML; empty: config/robot.yaml
    hook_config: ""               # hook YAML; empty: config/hook.yaml
