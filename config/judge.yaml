# The success judge (ptpnet_core/judge.py, docs/judge.md) and the paper's Experiment 1 in
# simulation (ptpnet_core/experiment1.py). Metres and degrees.
judge:
  # No hook point moves more than this between judged poses (the judge re-densifies the path).
  max_step_m: 0.002
  # Allowed penetration of the shoe on the approach: the upper is soft, and the mesh and the
  # signed-distance grid are samples of the true surface.
  shoe_tolerance_m: 0.002
  # Allowed reach below the table top on the approach (the table is hard).
  table_tolerance_m: 0.001
  # The expert's lift (the paper: 20 cm straight up from the goal). The final lift must raise
  # the catch point by at least lift_min_fraction of it, each step within lift_max_tilt_deg
  # of vertical.
  nominal_lift_m: 0.20
  lift_min_fraction: 0.5
  lift_max_tilt_deg: 30.0
  # A bend or finger sphere touches the shoe when its clearance is at most this ...
  contact_tolerance_m: 0.001
  # ... and it engages when the surface there faces down: unit SDF gradient z (in W) below this.
  engage_normal_z: -0.3
  # Captured: at least capture_length_m of the finger has shoe material within
  # capture_height_m above it once the shoe hangs (a shoe held by the finger's last few
  # millimetres comes off as it swings).
  capture_height_m: 0.04
  capture_length_m: 0.015
  # The hanging shoe must end at least this far above the table.
  table_clearance_m: 0.005
  # A finger pointing further down than this lets the shoe slide off unless blocked ahead.
  slide_angle_deg: 25.0
  # Voxel size of the shoe's signed-distance grid when the caller does not pass one.
  sdf_voxel_m: 0.002

experiment1:
  # The paper's four shoes; each one's expert trajectory is executed on every one of them.
  shoes: [oxford_000, high_heel_000, pump_000, sneaker_000]
  # The known, fixed placement of the shoe on the table: S's origin at (x, y) in W, yawed.
  pose_xy_m: [0.55, 0.0]
  pose_yaw_deg: 90.0
  # Per trial the shoe is placed with a uniform error of up to this much in x and y and in yaw,
  # so that success rates are not only 0 or 100 %.
  position_error_m: 0.005
  yaw_error_deg: 3.0
  trials: 10
  # Seed of each shoe's one expert plan (the paper plans each trajectory once).
  plan_seed: 0
