# Offline evaluation (ptpnet_core.evaluate.EvalConfig, `ptpnet eval`). File names are relative
# to this folder; metres and pixels.

# Splits and expert trajectories: from this dataset's manifest when it exists (the plans the
# network trained on), else from dataset_config (its splits, planner and seeds). The shipped
# PtPNet was trained last on data/ptpnet_clear (config/dataset_clear.yaml): its errors are
# measured against that expert. The held-out shoes are the same in every dataset config.
dataset: data/ptpnet_clear
dataset_config: dataset_clear.yaml

# The cell: the camera (intrinsics and D435 depth model), its pose over the table (W =
# base_link, table top z = 0), the judge's tolerances and the hook.
camera: camera.yaml
calibration: calibration.yaml
judge: judge.yaml
hook: hook.yaml

# Rendered resolution (the dataset's; the camera's intrinsics are scaled to it).
width: 320
height: 240
depth_noise: true

# Placement (the paper: anywhere in the image, fully visible, 40-100 cm from the camera): the
# shoe stands upright at a random yaw where the ray through a random pixel meets the table,
# redrawn until its origin's depth is in range and every vertex is margin_px inside the image.
min_depth_m: 0.4
max_depth_m: 1.0
margin_px: 2.0
max_placement_tries: 2000

# Scene around the shoe: random material, table and light, up to this many distractors (any
# that could hide part of the shoe are left out).
max_distractors: 2
table_size_m: [2.4, 2.4]
table_resolution_m: 0.003

mask_threshold: 0.5          # UNet probability above which a pixel is shoe
max_reach_m: 3.0             # predicted waypoints beyond this from the camera are not executed
judge_expert: true           # also judge the expert trajectory at each pose, as a reference
device: cpu

# The arm (`ptpnet eval --execute`, beyond the paper): also run each executed trajectory
# through the cell's IK and ruckig timing from the robot's home and judge the path the arm
# executes, as sim_arm does. Keep path_bound_m equal to config/trajectory_streamer.yaml's
# max_deviation_m (a test checks).
execute: false
robot: robot.yaml
path_bound_m: 0.001

# Depth-guided clearance (ptpnet_core.refine; beyond the paper): before a prediction is
# executed, its approach waypoints are pushed off the shoe surface the frame shows, as the
# cell's inference node does (keep these equal to config/inference.yaml's refine: block; a test
# checks). `ptpnet eval --no-refine` (or enabled: false) executes the network's waypoints as
# they come, as the paper does.
refine:
  enabled: true
  clearance_m: 0.003       # wanted gap between the hook's surface and a visible shoe point
  max_shift_m: 0.03        # largest shift of one waypoint
  max_goal_shift_m: 0.01   # largest shift of the goal waypoint (the lift moves with it)
  restart_offsets_m: [-0.01, 0.01]  # if pushes stall: start again from the approach moved this far up
  iterations: 30           # push rounds at most
  gain: 1.5                # a waypoint moves by this times the mean push it carries
  up_bias: 0.5             # pushes are tilted to at least this cosine up the lift direction
  sample_step_m: 0.003     # largest hook motion between two checked poses
  hook_height_m: 0.12      # hook spheres up to this far above the catch point are checked
  sphere_spacing_m: 0.004  # the hook's collision spheres, thinned to this spacing
  max_points: 20000        # visible points kept at most
  min_points: 50           # fewer visible points: no refinement
  # A refined approach whose hook still passes more than this inside a visible shoe point is
  # not executed (outcome unsafe_approach; the inference node does not publish it).
  reject: true
  reject_penetration_m: 0.0
  # Where it is rejected, the training experts' routes nearest its approach are tried at its
  # goal, this many, nearest first (ptpnet_core.routes; the library is routes.npz beside the
  # model); the first not rejected is executed. 0: none.
  fallback_routes: 8

# Depth-guided mask completion (ptpnet_core.mask_completion; beyond the paper): the UNet picks
# which blob standing out of the table plane is the shoe and the depth gives its outline where
# the UNet lost it, as the cell's segmentation node does (keep these equal to
# config/segmentation.yaml's completion: block; a test checks). `ptpnet eval --no-completion`
# (or enabled: false) passes the UNet's mask on as it comes, as the paper does.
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

# The UNet's zoomed second pass (ptpnet_core.segment; beyond the paper): where the first pass's
# mask stands farther than min_depth_m, the UNet runs again on a window of the frame that shows
# the shoe as large as at reference_depth_m; where it finds no shoe, on the largest objects
# above the table. As the cell's segmentation node does (keep equal to config/segmentation.yaml's
# zoom: block; a test checks). `ptpnet eval --no-zoom` (or enabled: false): one pass.
zoom:
  enabled: true
  reference_depth_m: 0.5     # the window shows the shoe as large as at this depth
  min_depth_m: 0.65          # a mask nearer than this gets no second pass (the rig: 0.65 m)
  min_px: 5                  # a first pass with fewer mask pixels found no shoe
  max_objects: 3             # ... then this many of the largest objects above the table
  min_object_px: 20          # an object above the table smaller than this is not looked at
