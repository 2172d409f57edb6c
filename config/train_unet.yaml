# UNet shoe-segmenter training (ptpnet_core.train.TrainConfig, `ptpnet train unet`). File names
# are relative to this folder; the dataset folder is relative to the current directory.
kind: unet

# The paper trained its UNet on roughly 15 % of the trajectory dataset: the same rig views
# (gray + depth in, the shoe mask as target, random distractors already in the renders), a
# seeded random subset fixed for the run.
dataset: data/ptpnet
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 0.15
# The camera re-capture moves and scales the whole view, so the UNet sees shoes anywhere in the
# image at 40-100 cm as the cell does. Segmentation noise must stay off (it would corrupt the
# targets).
augment: augment.yaml

# The network: 4 levels, 16 channels at the top, at 240x320.
model:
  input_size: [240, 320]
  base_channels: 16
  levels: 4

# BCE + dice_weight * (1 - soft Dice).
loss:
  dice_weight: 1.0

# As PtPNet: Adam, lr 1e-4, weight decay 1e-4, batch 64.
lr: 1.0e-4
weight_decay: 1.0e-4
batch_size: 64
epochs: 200
max_steps: null
max_minutes: null

seed: 0
workers: 2
device: auto
threads: null
ddp: auto
val_every_steps: 200
val_max_samples: 512
log_every_steps: 10
progress: true
