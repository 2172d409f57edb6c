# A further run of the compact PtPNet on a 2-core CPU (`ptpnet train ptpnet --config
# config/train_ptpnet_varied_cpu.yaml --out runs/ptpnet_varied`), from the shipped weights, on
# data/ptpnet_varied (config/dataset_varied.yaml): data/ptpnet_clear's shoes plus 75 varied
# training shoes whose opening and insole do not follow from their outline. The shipped network
# places its goal from the outline (an opening moved 3 cm forward moved its goal 1-4 mm), which
# puts it 15-25 mm off on the real scans, whose openings sit further forward than any family's.
# Each stream's last map is read with spatial moments (`readout: moments`, beyond the paper):
# global average pooling keeps what features fire but not where, and the goal is a place
# relative to the opening. The shipped weights are widened to it exactly (the same outputs at
# step 0). The loss is weighted towards the goal as in config/train_ptpnet_goal_cpu.yaml;
# lr 2e-4 (the varied shoes' goals are new labels), x 0.3 after 8000 and 12000 steps, 80 minutes.
# Run on 2026-12-24 (13 622 steps): its goal follows a moved opening 0.48 of the way against
# 0.03, and it picks as many held-out shoes as the shipped weights; not shipped
# (models/ptpnet_compact/card.md, docs/measurements.md session 17).
kind: ptpnet

dataset: data/ptpnet_varied
train_split: train
val_splits: [held_out_instances, held_out_family]
subset_fraction: 1.0
augment: augment_segnoise.yaml
init_from: models/ptpnet_compact/model.pt

model:
  preset: compact_crop
  readout: moments

loss:
  translation_weight: 100.0
  rotation_weight: 1.0
  waypoint_weights: [0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 4.0, 2.0]

lr: 2.0e-4
lr_milestones: [8000, 12000]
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
