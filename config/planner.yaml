# The RRT expert planner (ptpnet_core.expert.ExpertConfig). Shoe frame S: metres, seconds;
# x heel->toe, z up, the table at z = table_z_m.

# Fixed start of the hook frame E: this high above the table, this far behind the heel (the
# mesh's smallest x), at the goal's y; finger along +x, shaft vertical.
start_height_m: 0.25
start_behind_heel_m: 0.15
# Translations are sampled in the box around the shoe and the start, grown by this margin
# sideways, cut at the table below and reaching sampling_headroom_m above the higher of the
# shoe's top and the start (room to pass over a tall collar).
sampling_margin_m: 0.05
sampling_headroom_m: 0.12
# Rotations: "uniform" over SO(3) (Kuffner, as in the paper) or "near_goal", uniform within
# max_rotation_deg of the goal rotation.
rotation_sampling: uniform
max_rotation_deg: 45.0
# Kuffner's metric for nearest neighbours: |dt| + rotation_weight_m * (1 - |q.q'|).
rotation_weight_m: 0.5
# One RRT step moves no hook point more than this (|dt| + r_max * dtheta).
step_m: 0.05
# Probability that a sample is the other tree's root.
goal_bias: 0.1
# A pose is free when its clearance (metres to shoe and table) is at least the margin. Edges are
# checked at poses between which no hook point moves more than 2 (margin + tolerance) / L (L the
# clearance's Lipschitz constant, from the shoe's grid), which guarantees clearance >=
# -penetration_tolerance_m all along every planned edge.
# 4 mm rather than the judge's 2 mm tolerance: the shoe is placed with errors of a few millimetres
# (placement_error_m below), and an approach that grazes the collar at 2 mm then scrapes it.
clearance_margin_m: 0.004
# A shoe whose opening leaves no goal pose at clearance_margin_m (a tight football-boot collar) is
# planned at this margin instead.
narrow_clearance_margin_m: 0.002
# More clearance on the way in (0 = off): a pose whose catch point is farther than
# approach_zone_radius_m from the goal's needs approach_clearance_m instead of the margin.
# Shortcut smoothing pulls the path taut, so without it the approach skims the heel's rim at
# the margin. A shoe no plan reaches with it is planned at the margin alone. Off here (the
# paper's expert and Experiment 1); config/dataset_clear.yaml turns it on for training data.
approach_clearance_m: 0.0
# Smaller clearances to try, largest first, for a shoe no plan reaches with approach_clearance_m
# (before the margin alone).
approach_clearance_fallbacks_m: []
approach_zone_radius_m: 0.05
penetration_tolerance_m: 0.001
# Budgets of one plan.
max_iterations: 20000
time_limit_s: 2.0
# Shortcut smoothing iterations after the RRT.
shortcut_iterations: 100
# The last waypoint lifts the hook this far straight up from the goal.
lift_height_m: 0.20
# Waypoints of the trajectory (the last is the lift, the one before it the goal).
n_waypoints: 9
# Voxel size of the shoe's signed-distance grid.
sdf_voxel_m: 0.002
table_z_m: 0.0

# Goal search (ptpnet_core/goal_search.py): the goal pose of the hook is derived from the shoe's
# annotation by a deterministic search. The catch point moves along the annotated finger
# direction and up, the finger pitches down and the hook turns about the vertical, over these
# grids; each candidate is judged as "goal, then the straight lift" with the judge's criteria,
# at the nominal placement and with the shoe moved by +-placement_error_m in x and y and
# +-placement_yaw_error_deg in yaw (Experiment 1's placement errors). A candidate scores its
# worst captured finger length over those placements minus the judge's capture_length_m, capped
# at goal_capture_slack_m; ties go to the candidate nearest the annotation, so the annotated goal
# is kept whenever it already holds with the full slack. false: plan to the annotation as is.
goal_search: true
goal_along_finger_m: [-0.01, 0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
goal_height_m: [-0.015, -0.0075, 0.0, 0.0075, 0.015]
goal_pitch_down_deg: [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0]
goal_yaw_deg: [-6.0, 0.0, 6.0]
placement_error_m: 0.005
placement_yaw_error_deg: 3.0
goal_capture_slack_m: 0.01
# Each plan is judged (ptpnet_core/judge.py) with the shoe where it is; one that does not pick
# gives way to a plan to the next-best goal, up to this many goals.
goal_tries: 3
# A free approach that would penetrate the shoe by more than the judge allows once the shoe is
# moved by the placement errors is replanned, up to this many times, within time_limit_s;
# failing that the most robust of them is kept (and its reason says it is not robust).
robust_replans: 4
