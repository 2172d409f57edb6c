# rgbd_ingest (ptpnet_ros.rgbd_ingest.IngestConfig): RealSense colour + aligned depth + camera
# info -> checked grayscale, depth in metres and camera info under /ptpnet/rgbd/.
# Use: ros2 run ptpnet_ros rgbd_ingest --ros-args --params-file config/rgbd_ingest.yaml
# Every value is a declared, read-only ROS parameter; doubles need a decimal point.
rgbd_ingest:
  ros__parameters:
    depth_scale: 0.001      # metres per 16UC1 unit (D400 series: millimetres)
    log_period_s: 2.0       # at most one log line per kind of dropped frame per period
    max_in_flight: 1        # frames awaiting their trajectory (or empty mask) at most; 0 = all
    in_flight_timeout_s: 0.5  # a frame with no result after this long stops counting
    max_wait_s: 0.01        # a frame that waited longer for a free slot is dropped for the next
    sync:
      slop_s: 0.015         # colour/depth/info of one frameset within 15 ms; sets are ~33 ms apart
      queue_size: 10        # messages held per stream while waiting for partners
      jump_back_s: 1.0      # a stamp this much older than the last frameset restarts pairing
