# The shipped compact PtPNet's training run on a 2-core CPU (`ptpnet train ptpnet --config
# config/train_ptpnet_cpu.yaml`): config/train_ptpnet.yaml with these changes, each because a
# CPU hour is not 1000 GPU epochs:
# - lr 1e-3 instead of 1e-4, to get somewhere in tens of epochs;
# - translation_weight 100: with positions in metres the paper's lambda = 1 makes a 1 cm error
#   (1e-4) count as little as a 0.3 degree rotation error; 100 is the same loss with positions
#   in decimetres, so 1 cm weighs about as much as 3 degrees;
# - the shoe-centred input (`preset: compact_crop`, beyond the paper; see
#   ptpnet_core/preprocess.py): the network regresses positions relative to the shoe's own
#   depth points instead of reading the shoe's place off a 5x down-sampled frame, which left the
#   first CPU model (full-frame input) about 5 cm off;
# - batch 32 (twice the updates for the same CPU time) and a step schedule: lr x 0.3 after
#   2800 and again after 3700 steps, for the last millimetres;
# - a 75-minute wall-clock budget, one loader process and one torch thread sharing the 2 cores.
# PtPNet training (ptpnet_core.train.TrainConfig, `ptpnet train ptpnet`). File names are
# relative to this folder; the dataset folder is relative to the current directory.
kind: ptpnet

# Data: a folder made by `ptpnet dataset make`. Validation is on held-out shoes only: the
# held-out instances of the training families and the held-out family (oxford).
dataset: data/ptpnet_v2
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
# The paper's camera re-capture augmentation of every training view, drawn afresh each epoch.
augment: augment.yaml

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
lr: 1.0e-3
lr_milestones: [2800, 3700]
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
