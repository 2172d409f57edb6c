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
clearance_margin_m: 0.002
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
