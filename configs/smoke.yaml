# A tiny model on the embedded sample images: trains in seconds (tests, quick checks).
model:
  N: 16
  M: 24
  hidden: 16
  lmbda_min: 0.0018
  lmbda_max: 0.0932
data:
  train: ../samples
  val: ../samples
  crop: 64
  val_max_images: 2
  val_crop: 128
optim:
  seed: 0
  batch_size: 4
  max_steps: 60
  lr: 1.0e-3
  lmbdas: [0.0018, 0.0932]
log:
  out: runs/smoke
  log_every: 10
  val_every: 30
  ckpt_every: 20
  val_lmbdas: 3
