# Run 4 of the shipped PtPNet: run 3 continued on the template expert's boots (beyond the paper;
# ptpnet_core/route_template.py): `ptpnet dataset template data/ptpnet_clear --out
# data/ptpnet_template --families boot --workers 2` relabels the boots of data/ptpnet_clear
# with three shared routes (each moved to the boot's own goal and pushed off its surface) in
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
init_from: runs/ptpnet_clear   # run 3 (config/train_ptpnet_clear_cpu.yaml), shipped until 2026-12-24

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
# Run on 2026-12-24 (10 659 steps in 80 min; model.pt is step 2500, the lowest validation loss).
# Its weights are the shipped PtPNet since session 20 (models/ptpnet_compact/card.md): chosen
# on picks on validation shoes, 325 / 400 against 309 for run 3; held out 328 / 400 against 323.
