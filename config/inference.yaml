# inference (ptpnet_ros.inference.InferenceConfig): PtPNet on the newest masked frame ->
# /ptpnet/trajectory (PoseArray of the hook frame E in the camera optical frame).
inference:
  ros__parameters:
    model_path: ""          # empty: models/ptpnet_compact/model.pt of the installed package
    device: cpu             # cpu | cuda
    threads: 1              # torch.set_num_threads (process-wide)
    diagnostics_period_s: 1.0
    intrinsics_tolerance: 0.05   # warn when K differs from config/camera.yaml by more than 5 %
    marker_axis_length_m: 0.03
    log_period_s: 2.0
    sync:
      slop_s: 0.0           # segmentation gives its outputs one stamp
      queue_size: 10
      jump_back_s: 1.0
    hook_config: ""         # empty: config/hook.yaml (the hook the refinement checks)
    # Depth-guided clearance (ptpnet_core.refine; beyond the paper): the predicted approach
    # waypoints are pushed off the shoe surface this frame's masked depth shows before the
    # trajectory is published (the goal by at most 1 cm, the lift with it). enabled: false
    # publishes the network's waypoints as they come. Keep equal to config/eval.yaml's refine: (a test checks).
    refine:
      enabled: true
      clearance_m: 0.003
      max_shift_m: 0.03
      max_goal_shift_m: 0.01
      restart_offsets_m: [-0.01, 0.01]
      iterations: 30
      gain: 1.5
      up_bias: 0.5
      sample_step_m: 0.003
      hook_height_m: 0.12
      sphere_spacing_m: 0.004
      max_points: 20000
      min_points: 50
      # Not published (logged, counted, and reported on /ptpnet/trajectory_rejected): a
      # refined approach whose hook still passes more than this inside a visible shoe point.
      reject: true
      reject_penetration_m: 0.0
      # Where it is rejected, the training experts' routes nearest its approach are tried at
      # its goal, this many, nearest first (ptpnet_core.routes; the library is routes.npz beside
      # the model); the first not rejected is published. 0: none.
      fallback_routes: 8
