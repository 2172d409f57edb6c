# A fourth run of the compact PtPNet on a 2-core CPU (`ptpnet train ptpnet --config
# config/train_ptpnet_consistent_cpu.yaml --out runs/ptpnet_consistent`): config/train_ptpnet_clear_cpu.yaml
# continued from its shipped weights (models/ptpnet_compact, run 3 at step 4500) on the same views
# relabelled by the consistent expert (`ptpnet dataset relabel data/ptpnet_clear --out
# data/ptpnet_consistent --candidates 6 --workers 2`, ptpnet_core/consistent.py): of six plans
# per shoe, the one nearest its family's consensus. lr 5e-4 (the labels of most shoes change, as
# they did for run 3), x 0.3 after 2500 and 3600 steps, 55 minutes.
kind: ptpnet

# Data: a folder made by `ptpnet dataset make`. Validation is on held-out shoes only: the
# held-out instances of the training families and the held-out family (oxford).
dataset: data/ptpnet_consistent
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
# The paper's camera re-capture augmentation of every training view, drawn afresh each epoch.
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact   # the shipped weights: run 3, step 4500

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
lr: 5.0e-4
lr_milestones: [2500, 3600]
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 55            # wall-clock budget of one invocation (`--max-minutes`)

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
