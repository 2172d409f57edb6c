# segmentation (ptpnet_ros.segmentation.SegmentationConfig): UNet shoe mask and the
# foreground-masked pair under /ptpnet/masked/.
segmentation:
  ros__parameters:
    model_path: ""          # empty: models/unet/model.pt of the installed package
    device: cpu             # cpu | cuda
    threads: 1              # torch.set_num_threads (process-wide)
    threshold: 0.5          # shoe probability above which a pixel is in the mask
    log_period_s: 2.0
    sync:
      slop_s: 0.0           # rgbd_ingest gives its three outputs one stamp
      queue_size: 10
