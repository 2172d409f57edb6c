# The session-17 run continued (`ptpnet train ptpnet --config config/train_ptpnet_varied2_cpu.yaml
# --out runs/ptpnet_varied2`, after config/train_ptpnet_varied_cpu.yaml's run): its goal's
# follow of a moved opening was still rising (0.45 -> 0.48 over its last 4000 steps at
# lr 1.8e-5), and with 40 trials a seed it picked 17 of 80 real-scan trials against 13 for the
# shipped weights. The same data and loss from its last step, lr 1e-4 again, x 0.3 after 7000
# steps, 80 minutes.
# Run on 2026-12-24 (8103 steps beside the session's evaluations): the opening followed 0.57,
# the held-out picks stayed (80 + 81 of 200), the scans 15 of 80; not shipped
# (models/ptpnet_compact/card.md, docs/measurements.md session 18).
kind: ptpnet

dataset: data/ptpnet_varied
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
augment: augment_segnoise.yaml
init_from: runs/ptpnet_varied/latest.pt

model:
  preset: compact_crop
  readout: moments

loss:
  translation_weight: 100.0
  rotation_weight: 1.0
  waypoint_weights: [0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 4.0, 2.0]

lr: 1.0e-4
lr_milestones: [7000]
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
