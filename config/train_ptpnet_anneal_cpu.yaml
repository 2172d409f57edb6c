# Run 7 of the compact PtPNet: the shipped weights (run 6, step 1500) continued on the same data
# at a falling learning rate (3e-5, then 9e-6 after 2500 steps). Runs 4-6 trained at a constant
# 1e-4 and their validation loss was flat; annealing asks whether the goal tightens when the
# steps get small. Weights of every 1500th step are kept, and the step is chosen by picks on the
# validation shoes (`ptpnet eval --shoes validation`), as for runs 5 and 6.
# `ptpnet dataset make --config config/dataset_clear.yaml --out data/ptpnet_clear --workers 2`
# `ptpnet dataset template data/ptpnet_clear --out data/ptpnet_template --families boot --workers 2`
# `ptpnet train ptpnet --config config/train_ptpnet_anneal_cpu.yaml --out runs/ptpnet_anneal`
# Result (2026-12-25, stopped by hand at 57 min, 3570 steps, beside evaluations): validation
# loss 5.71-5.83 every 500 steps (5.77 at its start); validation seed 0 picks 166 and 168 of
# 200 at steps 1500 and 3000, against 172 for the shipped weights: not kept.

kind: ptpnet

dataset: data/ptpnet_template
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
family_repeat: {boot: 2, high_heel: 2}
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact   # run 6, step 1500 (config/train_ptpnet_cavity_cpu.yaml)

model:
  preset: compact_crop

loss:
  translation_weight: 100.0
  rotation_weight: 1.0

lr: 3.0e-5
lr_milestones: [2500]
lr_gamma: 0.3
weight_decay: 1.0e-4
batch_size: 32
epochs: 1000
max_steps: null
max_minutes: 80            # wall-clock budget of one invocation (`--max-minutes`)

seed: 3
workers: 1                 # data-loader processes per training process
device: auto               # cuda when present, else cpu
threads: 1                 # torch.set_num_threads; null keeps torch's default
ddp: auto                  # DistributedDataParallel when torchrun starts more than one process
val_every_steps: 500       # validate and write latest.pt (and best.pt when it improved)
snapshot_every_steps: 1500 # keep step_NNNNNN.pt: the step is chosen by validation picks
val_max_samples: 512       # views validated on, evenly spaced over the validation splits
log_every_steps: 10        # metrics.csv rows
progress: true
