# The shipped UNet's training run on a 2-core CPU (`ptpnet train unet --config
# config/train_unet_cpu.yaml`): config/train_unet.yaml with a smaller, faster net (8 channels at
# the top, 120x160 input: ~7 ms a frame), a batch of 32, lr 1e-3, one loader process and one
# torch thread (the two share the two cores), and a 30-minute wall-clock budget.
# UNet shoe-segmenter training (ptpnet_core.train.TrainConfig, `ptpnet train unet`). File names
# are relative to this folder; the dataset folder is relative to the current directory.
kind: unet

# The paper trained its UNet on roughly 15 % of the trajectory dataset: the same rig views
# (gray + depth in, the shoe mask as target, random distractors already in the renders), a
# seeded random subset fixed for the run. The shipped run read data/ptpnet, the renders of
# data/ptpnet_v2 (`ptpnet dataset make --out data/ptpnet_v2`) with the expert-less shoes kept,
# which the mask does not need an expert for.
dataset: data/ptpnet_v2
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 0.15
# The camera re-capture moves and scales the whole view, so the UNet sees shoes anywhere in the
# image at 40-100 cm as the cell does. Segmentation noise must stay off (it would corrupt the
# targets).
augment: augment.yaml

# The network: 4 levels, 8 channels at the top, at 120x160.
model:
  input_size: [120, 160]
  base_channels: 8
  levels: 4

# BCE + dice_weight * (1 - soft Dice).
loss:
  dice_weight: 1.0

# As PtPNet: Adam, lr 1e-4, weight decay 1e-4, batch 64.
lr: 1.0e-3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 30

seed: 0
workers: 1
device: auto
threads: 1
ddp: auto
val_every_steps: 150
val_max_samples: 256
log_every_steps: 10
progress: true
