# Run 6 of the compact PtPNet: run 4 (the shipped weights since 2026-12-24) continued on the
# dataset relabelled after the judge's cavity test lost its ray toward the toe (2026-12-25,
# docs/judge.md): the goal search now finds tolerant goals in every high heel, so their expert
# goals moved. High heels and boots are shown twice an epoch; the weights of every 1500th step
# are kept, and the step is chosen by picks on the validation shoes
# (`ptpnet eval --shoes validation`), as for run 5.
# `ptpnet dataset make --config config/dataset_clear.yaml --out data/ptpnet_clear --workers 2`
# `ptpnet dataset template data/ptpnet_clear --out data/ptpnet_template --families boot --workers 2`
# `ptpnet train ptpnet --config config/train_ptpnet_cavity_cpu.yaml --out runs/ptpnet_cavity`
# Result (2026-12-25, 55 min, 4983 steps): validation seed 0 picks 172, 171, 168 of 200 at
# steps 1500, 3000, 4500 (run 4 169 under the same judge); step 1500 is shipped
# (models/ptpnet_compact/card.md).

kind: ptpnet

dataset: data/ptpnet_template
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
family_repeat: {boot: 2, high_heel: 2}
augment: augment_segnoise.yaml
init_from: runs/ptpnet_template     # run 4's output (config/train_ptpnet_template_cpu.yaml);
                                   # it was models/ptpnet_compact when this ran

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
max_minutes: 55            # wall-clock budget of one invocation (`--max-minutes`)

seed: 2
workers: 1                 # data-loader processes per training process
device: auto               # cuda when present, else cpu
threads: 1                 # torch.set_num_threads; null keeps torch's default
ddp: auto                  # DistributedDataParallel when torchrun starts more than one process
val_every_steps: 500       # validate and write latest.pt (and best.pt when it improved)
snapshot_every_steps: 1500 # keep step_NNNNNN.pt: the step is chosen by validation picks
val_max_samples: 512       # views validated on, evenly spaced over the validation splits
log_every_steps: 10        # metrics.csv rows
progress: true
