# The shipped PtPNet continued on the template expert's boots (beyond the paper;
# ptpnet_core/route_template.py): `ptpnet dataset template data/ptpnet_clear --out
# data/ptpnet_template --families boot --workers 2` relabels the boots of data/ptpnet_clear
# with two shared routes (each moved to the boot's own goal and pushed off its surface) in
# place of 29 different RRT routes; every other shoe keeps its trajectory. Boot views are shown
# twice an epoch so that the old routes are unlearnt within one session.
# `ptpnet train ptpnet --config config/train_ptpnet_template_cpu.yaml --out runs/ptpnet_template`
kind: ptpnet

dataset: data/ptpnet_template
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
family_repeat: {boot: 2}
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact   # the shipped weights

model:
  preset: compact_crop

loss:
  translation_weight: 100.0
  rotation_weight: 1.0

lr: 1.5e-4
lr_milestones: [5000]
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 80            # wall-clock budget of one invocation (`--max-minutes`)

seed: 0
workers: 1                 # data-loader processes per training process
device: auto               # cuda when present, else cpu
threads: 1                 # torch.set_num_threads; null keeps torch's default
ddp: auto                  # DistributedDataParallel when torchrun starts more than one process
val_every_steps: 500       # validate and write latest.pt (and best.pt when it improved)
val_max_samples: 512       # views validated on, evenly spaced over the validation splits
log_every_steps: 10        # metrics.csv rows
progress: true
# Run on 2026-12-24 (10 659 steps in 80 min): training shoes 78 / 100 against 72, held out
# 76 + 82 of 200 against 80 + 82; not shipped (models/ptpnet_compact/card.md, docs/measurements.md
# session 19).
