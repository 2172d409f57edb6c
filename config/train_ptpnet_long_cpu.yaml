# A fourth run of the shipped compact PtPNet on a 2-core CPU (`ptpnet train ptpnet --config
# config/train_ptpnet_long_cpu.yaml --out runs/ptpnet_long`): config/train_ptpnet_clear_cpu.yaml
# continued at its last learning rate, because its validation error was still falling when its
# 60 minutes ran out (17.9 mm at the shipped step 4500, 16.9 mm at 5500 after the rate fell to
# 4.5e-5 at 4800). Changes:
# - init_from the shipped weights (models/ptpnet_compact/model.pt, run 3's step 4500);
# - lr 4.5e-5 (run 3's from step 4800 on), constant;
# - 30 minutes.
# Tried before it on 2026-12-24: the same from lr 1.5e-4 (x 0.3 after 6000 steps), stopped after
# 28 minutes and 4000 steps: validation 17.9-19.3 mm / 27.2-27.7 deg every 500 steps, no better
# than its start (17.9 mm / 27.3 deg).
kind: ptpnet

# Data: a folder made by `ptpnet dataset make`. Validation is on held-out shoes only: the
# held-out instances of the training families and the held-out family (oxford).
dataset: data/ptpnet_clear
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
# The paper's camera re-capture augmentation of every training view, drawn afresh each epoch.
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact/model.pt

# The network. `preset: compact_crop` is the compact DenseNet (256 features a stream, hidden
# layers 256, 256) on a 96x96 crop of 0.36 m around the shoe, ~5 ms a frame on 2 CPU cores;
# `preset: compact` is the same backbone on the whole frame at 96x128 (the paper's input);
# `preset: paper` the paper's two DenseNet-169 streams at 224x224 with 1000 features each.
model:
  preset: compact_crop

# The paper's loss: sum over waypoints of ||t_hat - t||^2 + ||R_hat R^T - I||^2 (lambda = gamma
# = alpha_i = 1).
loss:
  translation_weight: 100.0
  rotation_weight: 1.0

# The paper's optimiser and schedule: Adam, lr 1e-4, weight decay 1e-4, batch 64, 1000 epochs
# (on 4 GPUs; batch_size is the total over all processes under torchrun).
lr: 4.5e-5
lr_milestones: []
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 30            # wall-clock budget of one invocation (`--max-minutes`)

# Runtime.
seed: 0
workers: 1                 # data-loader processes per training process
device: auto               # cuda when present, else cpu
threads: 1                 # torch.set_num_threads; null keeps torch's default
ddp: auto                  # DistributedDataParallel when torchrun starts more than one process
val_every_steps: 500       # validate and write latest.pt (and best.pt when it improved)
val_max_samples: 512       # views validated on, evenly spaced over the validation splits
log_every_steps: 10        # metrics.csv rows
progress: true
