kind: ptpnet
model:
  backbone: compact
  input_size:
  - 96
  - 96
  features: 256
  hidden:
  - 256
  - 256
  n_waypoints: 9
  gray_divisor: 255.0
  depth_divisor_m: 1.0
  input_mode: shoe_crop
  crop_m: 0.36
  depth_range_m: 0.25
  readout: avg
dataset: data/ptpnet_template
train_split: train
val_splits:
- held_out_instances
- held_out_family
augment:
  view:
    enabled: true
    max_theta_deg: 15.0
    max_phi_deg: 20.0
    dz_min_m: -0.2
    dz_max_m: 0.4
    z_min_m: 0.4
    z_max_m: 1.0
    margin_px: 2.0
    max_attempts: 20
    image_model: paper
  segmentation:
    enabled: true
    morph_prob: 0.5
    max_morph_px: 3
    jitter_prob: 0.5
    jitter_px: 3.0
    jitter_scale_px: 12.0
    blob_prob: 0.3
    max_blobs: 3
    blob_radius_px:
    - 2.0
    - 8.0
loss:
  translation_weight: 100.0
  rotation_weight: 1.0
  waypoint_weights: null
subset_fraction: 1.0
family_repeat:
  boot: 2
  high_heel: 2
init_from: runs/ptpnet_template
lr: 0.0001
lr_milestones:
- 6000
lr_gamma: 0.3
weight_decay: 0.0001
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 55
seed: 2
workers: 1
device: auto
threads: 1
ddp: auto
val_every_steps: 500
snapshot_every_steps: 1500
val_max_samples: 512
log_every_steps: 10
progress: true
