# Fine-tuning the shipped UNet on the 2-core CPU (`ptpnet train unet --config
# config/train_unet_finetune_cpu.yaml --out runs/unet_ft`): config/train_unet_cpu.yaml's network
# and loss, started from the weights of its run (`init_from`) instead of from scratch, because
# that run ended with its validation IoU still rising. Changes against that file:
# - init_from: the first run's best step (runs/unet/model.pt; it was shipped as models/unet
#   at the time, so that is where this run started from);
# - the current dataset (data/ptpnet_v2: same renders, expert-less shoes left out) and half of
#   its training views instead of 15 %, so that the longer training does not just memorise;
# - augment_unet.yaml: shoes may be cut by the image border, as in the cell;
# - lr 3e-4 (a fine-tune), halved after 900 steps.
kind: unet
dataset: data/ptpnet_v2
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 0.5
init_from: runs/unet
augment: augment_unet.yaml
model:
  input_size: [120, 160]
  base_channels: 8
  levels: 4
loss:
  dice_weight: 1.0
lr: 3.0e-4
lr_milestones: [900]
lr_gamma: 0.5
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 30
seed: 1
workers: 1
device: auto
threads: 1
ddp: auto
val_every_steps: 150
val_max_samples: 256
log_every_steps: 10
progress: true
