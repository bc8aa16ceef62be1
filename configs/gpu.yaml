# GPU variant of configs/default.yaml: the same model, the shipped model's λ range,
# bigger batches and crops.
# Used by scripts/device_train.sh on the device machine, whose data is the subset that
# scripts/device_prepare.sh copies into .device_data/ (the carry limit is 64 MiB).
# max_steps is set from a timing probe by device_train.sh (--max-steps overrides it).
model:
  N: 96
  M: 160
  hidden: 64
  lmbda_min: 0.00045   # a quarter of CompressAI's MSE quality 1
  lmbda_max: 0.18      # about twice CompressAI's MSE quality 7
data:
  train: ../.device_data/train
  val: ../.device_data/val
  crop: 256
optim:
  seed: 0
  batch_size: 16
  max_steps: 40000
  lr: 3.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.8, 0.93]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.18]
  lmbda_sampling: log_uniform
  quantization: mixed
log:
  out: runs/gpu
  log_every: 100
  val_every: 2000
  ckpt_every: 2000
  val_lmbdas: 8
