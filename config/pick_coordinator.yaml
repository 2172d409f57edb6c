# pick_coordinator (ptpnet_ros.pick_coordinator.CoordinatorConfig): the /pick_shoe service.
# Every wait is bounded. ROS 2 parameter-file format.
pick_coordinator:
  ros__parameters:
    trajectory_timeout_s: 5.0     # wait for a trajectory from a frame newer than the call, s
    rejections_to_refuse: 5       # fail as unsafe_approach after this many rejected frames
    drops_to_refuse: 5            # fail as frame_dropped after this many dropped frames
    n_waypoints: 9                # poses a trajectory must have; others are refused
    accept_timeout_s: 2.0         # wait for trajectory_streamer to accept or refuse, s
    execution_margin_s: 5.0       # allowed overrun of the planned execution time, s
    judge_timeout_s: 30.0         # wait for /sim_arm/pick_result after the execution, s
    expect_judge: true            # wait for the simulated arm's verdict (false on a real cell)
