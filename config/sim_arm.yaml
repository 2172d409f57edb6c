# sim_arm (ptpnet_ros.sim_arm.SimArmConfig): the simulated arm that executes the streamed
# setpoints, publishes /joint_states and judges each pick. ROS 2 parameter-file format.
sim_arm:
  ros__parameters:
    control_rate_hz: 125.0        # integration and /joint_states rate, Hz
    lag_time_constant_s: 0.0      # first-order lag of the joints behind the command, s (0: none)
    motion_end_periods: 125       # control periods without a setpoint that end a motion (1 s)
    settle_tolerance_rad: 0.0001  # a motion ends once the joints are this close to the command
    max_settle_s: 2.0             # longest wait for them to settle, s
    enforce_limits: true          # refuse setpoints beyond the position or velocity limits
    setpoint_rate_hz: 125.0       # the streamer's setpoint rate, Hz (for the velocity check)
    velocity_margin: 0.05         # allowance over the velocity limits in that check
    judge: true                   # judge every motion and publish /sim_arm/pick_result
    home: []                      # joint positions to start at and return to; empty: robot.yaml
    robot_config: ""              # robot YAML; empty: config/robot.yaml
    hook_config: ""               # hook YAML; empty: config/hook.yaml
    judge_config: ""              # judge YAML; empty: config/judge.yaml
