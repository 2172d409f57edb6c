# The UNet's fourth run on the 2-core CPU (`ptpnet train unet --config
# config/train_unet_far_cpu.yaml --out runs/unet_far`): config/train_unet_wide_cpu.yaml from
# the shipped (third run's) weights, with the far-biased augmentation of
# config/augment_unet_far.yaml; lr 1.5e-4, halved after 600 steps; 30 minutes.
kind: unet
dataset: data/ptpnet_wide
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 0.5
init_from: models/unet
augment: augment_unet_far.yaml
model:
  input_size: [120, 160]
  base_channels: 8
  levels: 4
loss:
  dice_weight: 1.0
lr: 1.5e-4
lr_milestones: [600]
lr_gamma: 0.5
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 30
seed: 3
workers: 1
device: auto
threads: 1
ddp: auto
val_every_steps: 150
val_max_samples: 256
log_every_steps: 10
progress: true
