# The shipped UNet's third run on the 2-core CPU (`ptpnet train unet --config
# config/train_unet_wide_cpu.yaml --out runs/unet_wide`): config/train_unet_finetune_cpu.yaml
# with these changes:
# - init_from that fine-tune's best step (runs/unet_ft/model.pt, shipped as models/unet at
#   the time);
# - data/ptpnet_wide (config/dataset_wide.yaml): 150 generated training shoes at 72 views
#   instead of 34 at 216, the same held-out shoes; half of its training views;
# - lr 2e-4, halved after 700 steps; 35 minutes.
kind: unet
dataset: data/ptpnet_wide
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 0.5
init_from: runs/unet_ft
augment: augment_unet.yaml
model:
  input_size: [120, 160]
  base_channels: 8
  levels: 4
loss:
  dice_weight: 1.0
lr: 2.0e-4
lr_milestones: [700]
lr_gamma: 0.5
weight_decay: 1.0e-4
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
