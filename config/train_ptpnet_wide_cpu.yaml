# The shipped compact PtPNet's second training run on a 2-core CPU (`ptpnet train ptpnet --config
# config/train_ptpnet_wide_cpu.yaml --out runs/ptpnet_wide`): config/train_ptpnet_cpu.yaml with
# these changes:
# - init_from the first run's weights (runs/ptpnet/model.pt, shipped as models/ptpnet_compact
#   on 2026-12-17, commit 39e0d30), so the 75 minutes refine a trained net instead of starting
#   over;
# - data/ptpnet_wide (config/dataset_wide.yaml): 150 training shoes of 72 views instead of 34
#   of 216, four times the expert trajectories in the same number of images;
# - augment_segnoise.yaml: the paper's re-capture plus the segmentation-noise augmentation;
# - lr 5e-4 (a fine-tune), x 0.3 after 4000 and again after 6000 steps (this machine ran ~1.6 steps a second at the start of the run).
kind: ptpnet

# Data: a folder made by `ptpnet dataset make`. Validation is on held-out shoes only: the
# held-out instances of the training families and the held-out family (oxford).
dataset: data/ptpnet_wide
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
# The paper's camera re-capture augmentation of every training view, drawn afresh each epoch.
augment: augment_segnoise.yaml
init_from: runs/ptpnet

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
lr_milestones: [4000, 6000]
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 75            # wall-clock budget of one invocation (`--max-minutes`)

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
