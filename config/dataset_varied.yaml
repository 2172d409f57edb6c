# config/dataset_clear.yaml with 75 varied training shoes added (beyond the paper): the training
# families' outlines with the opening moved along the shoe, resized, and the insole raised or
# lowered (shoegen.make_shoe varied=True, names <family>_v<seed>). Within a family the opening
# and insole sit at nearly the same place, and the shipped network learnt to place its goal
# from the outline: it moved its goal 1-4 mm for an opening moved 3 cm forward. The held-out
# shoes and every plain training shoe are those of dataset_clear.yaml.
# `ptpnet dataset make --config config/dataset_varied.yaml --out data/ptpnet_varied --workers 2`
# dataset_clear.yaml is config/dataset_wide.yaml with an expert that keeps more clearance on its way in (beyond the
# paper): 10 mm from the shoe and table until the catch point is within 5 cm of the goal, the
# usual 4 mm margin after that (planner approach_clearance_m, ptpnet_core/expert.py). The
# shipped network's held-out failures were mostly approach penetrations of 4-9 mm at the heel's
# rim: it imitated paths that skim the rim at 4 mm, a few millimetres off. A shoe no plan
# reaches with the clearance is planned without it.
# Dataset generation (ptpnet_core.dataset.DatasetConfig, `ptpnet dataset make`). File names are
# relative to this folder; rig and planner may also be mappings of their fields, with an
# optional `file` whose fields they override.
seed: 0
# Stored resolution: the camera's intrinsics are scaled to it (camera.resized). 640x480 for
# ~46 shoes x 216 views would take about four times the disk of 320x240.
width: 320
height: 240
camera: camera.yaml          # intrinsics; its depth_noise block is the D435 model applied
# 3 cameras x 24 turntable stops of 15 degrees = 72 views per shoe
rig: {file: rig.yaml, stops: 24, step_deg: 15.0}
# The RRT expert, one trajectory per shoe. Its wall-clock limit is lifted so that the iteration
# budget alone decides: a plan must not depend on how busy the machine is.
planner: {file: planner.yaml, time_limit_s: 120.0, approach_clearance_m: 0.010}
# Each view draws its scene (shoe material, table, distractors) from a per-shoe pool of this
# many random scenes, and its own random light and depth noise.
scenes_per_shoe: 12
max_distractors: 2
table_resolution_m: 0.003    # table texture texel (a 320x240 pixel covers ~2 mm at 0.6 m)
min_mask_px: 50              # views where less of the shoe is visible are not stored
png_compression: 3

# Split by instance, as the paper: 34 training shoes of five families, 8 held-out instances of
# the same families, and the whole oxford family held out (oxford_000 is the paper's Oxford).
# Real scans are an evaluation-only split; they are never trained on.
splits:
  held_out_family: oxford
  train_families: [high_heel, pump, sneaker, boot, loafer]
  n_train: 150
  n_held_out_instances: 8
  held_out_first_seed: 100
  n_held_out_family: 4
  n_train_varied: 75
  include_scans: true

# Beyond the paper, off by default: extra views of each shoe rolled about its heel-toe axis by
# up to max_deg (the paper's Experiment 4), the trajectory rotated with the shoe and its lift
# kept straight up in the table frame.
roll:
  enabled: false
  max_deg: 35.0
  views_per_shoe: 72
