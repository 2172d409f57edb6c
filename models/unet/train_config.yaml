kind: unet
model:
  input_size:
  - 120
  - 160
  base_channels: 8
  levels: 4
  gray_divisor: 255.0
  depth_divisor_m: 1.0
dataset: data/ptpnet_wide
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
    margin_px: -40.0
    max_attempts: 20
    image_model: paper
  segmentation:
    enabled: false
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
  dice_weight: 1.0
subset_fraction: 0.5
init_from: models/unet
lr: 0.0002
lr_milestones:
- 700
lr_gamma: 0.5
weight_decay: 0.0001
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 35
seed: 2
workers: 1
device: auto
threads: 1
ddp: auto
val_every_steps: 150
val_max_samples: 256
log_every_steps: 10
progress: true
