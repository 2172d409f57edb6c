# trajectory_streamer (ptpnet_ros.trajectory_streamer.StreamerConfig): IK + ruckig timing of a
# hook trajectory in base_link, streamed as joint setpoints. ROS 2 parameter-file format.
trajectory_streamer:
  ros__parameters:
    control_rate_hz: 125.0        # setpoint rate, Hz (the controller's update rate)
    # Path bound for IK densification + timing, metres: the executed hook stays this close to
    # the planned path. 1 mm, not 5: of 158 reachable held-out trials whose plan picked, the
    # executed path failed 25 at 5 mm and none at 1 mm (`ptpnet eval --execute`,
    # docs/measurements.md); the hook path then takes ~7.1 s instead of ~4.9 s.
    max_deviation_m: 0.001
    joint_state_timeout_s: 0.5    # older joint states are stale: refuse / stop streaming
    base_frame: base_link         # frame the trajectories must be given in
    robot_config: ""              # robot YAML; empty: config/robot.yaml
    hook_config: ""               # hook YAML; empty: config/hook.yaml
