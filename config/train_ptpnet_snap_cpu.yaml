# Run 5 of the compact PtPNet: run 4 (the shipped weights since 2026-12-24) continued on the
# same data with both families it fits worst (boots, high heels) shown twice an epoch, keeping
# the weights of every 1500th step, so that the step is chosen by picks on the validation
# shoes (`ptpnet eval --shoes validation`) rather than by the validation loss, which run 4
# showed flat within its noise (6.04–6.32 over 10 659 steps).
# `ptpnet train ptpnet --config config/train_ptpnet_snap_cpu.yaml --out runs/ptpnet_snap`
# Result (2026-12-25, 60 min, 5472 steps): validation seed 0 picks 159, 160, 162, 162 of 200 at
# steps 1500, 3000, 4500, 5472 against run 4's 166; not kept (models/ptpnet_compact/card.md).
kind: ptpnet

dataset: data/ptpnet_template
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
family_repeat: {boot: 2, high_heel: 2}
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact   # run 4 (config/train_ptpnet_template_cpu.yaml)

model:
  preset: compact_crop

loss:
  translation_weight: 100.0
  rotation_weight: 1.0

lr: 1.0e-4
lr_milestones: [6000]
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 60            # wall-clock budget of one invocation (`--max-minutes`)

seed: 1
workers: 1                 # data-loader processes per training process
device: auto               # cuda when present, else cpu
threads: 1                 # torch.set_num_threads; null keeps torch's default
ddp: auto                  # DistributedDataParallel when torchrun starts more than one process
val_every_steps: 500       # validate and write latest.pt (and best.pt when it improved)
snapshot_every_steps: 1500 # keep step_NNNNNN.pt: the step is chosen by validation picks
val_max_samples: 512       # views validated on, evenly spaced over the validation splits
log_every_steps: 10        # metrics.csv rows
progress: true
