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
