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
      jump_back_s: 1.0
    # Depth-guided mask completion (ptpnet_core.mask_completion; beyond the paper): the UNet
    # picks which blob standing out of the table plane is the shoe, the depth gives its outline
    # where the UNet lost it (far shoes). enabled: false publishes the UNet's mask as it comes.
    # Keep equal to config/eval.yaml's completion: (a test checks).
    completion:
      enabled: true
      min_height_m: 0.012        # pixels at least this far above the table plane can be shoe
      max_height_m: 0.5          # ... and at most this far
      smooth_px: 5               # box filter over the depth readings before the heights
      min_valid_fraction: 0.2    # a pixel needs this fraction of its box with a reading
      plane_points: 1000         # readings the table plane is fitted to (seeded sample)
      plane_iterations: 100      # RANSAC hypotheses
      plane_threshold_m: 0.01    # inlier distance
      min_table_fraction: 0.3    # fewer readings on the plane: no table in view, no completion
      min_unet_px: 5             # UNet mask pixels a blob needs to be the shoe
      component_fraction: 1.0    # ... and this fraction of the top blob's count (1: that one only)
      close_px: 2                # closing of the shoe's blob
      table_hole_fraction: 0.5    # a hole this much table is the opening, not filled
      invalid_grow_px: 2         # pixels without a reading this close join the blob
      lost_fraction: 0.6         # a UNet mask under this fraction of the blob lost the shoe
      max_blob_fraction: 0.3     # a blob over this share of the image is no shoe: no completion
      near_px: 4                 # UNet pixels farther than this from the blob are dropped
      erode_px: 1                # the blob eroded by this is added to a UNet mask that kept it
      seed: 0                    # seed of the plane fit's sampling
    # The UNet's zoomed second pass (ptpnet_core.segment; beyond the paper): where the first
    # pass's mask stands farther than min_depth_m, the UNet runs again on a window that shows
    # the shoe as large as at reference_depth_m; where it finds no shoe, on the largest objects
    # above the table. enabled: false runs one pass. Keep equal to config/eval.yaml's zoom:.
    zoom:
      enabled: true
      reference_depth_m: 0.5     # the window shows the shoe as large as at this depth
      min_depth_m: 0.65          # a mask nearer than this gets no second pass (the rig: 0.65 m)
      min_px: 5                  # a first pass with fewer mask pixels found no shoe
      max_objects: 3             # ... then this many of the largest objects above the table
      min_object_px: 20          # an object above the table smaller than this is not looked at
