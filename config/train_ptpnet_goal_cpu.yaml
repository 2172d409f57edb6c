# A fifth run of the shipped compact PtPNet on a 2-core CPU (`ptpnet train ptpnet --config
# config/train_ptpnet_goal_cpu.yaml --out runs/ptpnet_goal`): config/train_ptpnet_clear_cpu.yaml
# continued with the loss weighted towards the goal. The shipped network underfits (its training
# loss is as high as its validation loss) and spends most of its loss on the rotations of the
# intermediate waypoints (3.7 of 4.3 at the end of the fourth run), which follow the RRT's
# choice of route; a pick is decided by the goal (waypoint 8) and the lift above it (waypoint
# 9, the goal raised 20 cm along the table normal). Changes:
# - init_from the shipped weights (models/ptpnet_compact/model.pt, run 3's step 4500);
# - waypoint weights (the paper's alpha_i) 0.5 on waypoints 1-5, 1 on 6-7, 4 on the goal and
#   2 on the lift, instead of all ones;
# - lr 1e-4, x 0.3 after 4000 steps; 50 minutes.
kind: ptpnet

dataset: data/ptpnet_clear
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact/model.pt

model:
  preset: compact_crop

loss:
  translation_weight: 100.0
  rotation_weight: 1.0
  waypoint_weights: [0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 4.0, 2.0]

lr: 1.0e-4
lr_milestones: [4000]
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 50            # wall-clock budget of one invocation (`--max-minutes`)

seed: 0
workers: 1                 # data-loader processes per training process
device: auto               # cuda when present, else cpu
threads: 1                 # torch.set_num_threads; null keeps torch's default
ddp: auto                  # DistributedDataParallel when torchrun starts more than one process
val_every_steps: 500       # validate and write latest.pt (and best.pt when it improved)
val_max_samples: 512       # views validated on, evenly spaced over the validation splits
log_every_steps: 10        # metrics.csv rows
progress: true
