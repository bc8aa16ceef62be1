# GPU continuation of the shipped model: the settings of phase 15 of configs/default.yaml (N = 128,
# 256x256 crops, Adam 1e-4 with steps at half and three quarters of the run) with λ log-uniform
# over the shipped model's range [0.00045, 0.5] and batch 16, in fp32, on the subset of CID22 that
# scripts/device_prepare.sh copies into .device_data/ (the device machine's carry limit is 64 MiB).
# scripts/device_train.sh runs it on the device machine from the shipped weights
# (--init pacp_codec/pretrained/mae_default.safetensors) and sets max_steps from a timing
# probe (--max-steps overrides it): minutes of a GPU would train a new model to far below
# the shipped one's 531.5k steps, but continue that one by tens of thousands.
model:
  N: 128
  M: 160
  hidden: 64
  lmbda_min: 0.00045
  lmbda_max: 0.5
data:
  train: ../.device_data/train
  val: ../.device_data/val
  crop: 256
optim:
  seed: 100
  batch_size: 16
  max_steps: 40000
  lr: 1.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.5, 0.75]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.5]
  lmbda_sampling: log_uniform
  quantization: mixed
  precision: fp32
log:
  out: runs/gpu
  log_every: 100
  val_every: 2000
  ckpt_every: 2000
  val_lmbdas: 8
