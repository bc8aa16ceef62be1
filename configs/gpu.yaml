# GPU continuation of the shipped model: the stage-15 recipe (N = 128, 256x256 crops, Adam
# 1e-4 with steps at half and three quarters of the run) with λ log-uniform over the shipped
# model's range [0.00045, 0.5] and batch 16, in fp32, on the subset of CID22 that
# scripts/device_prepare.sh copies into .device_data/ (the device machine's carry limit is
# 64 MiB).
# scripts/device_train.sh runs it on the device machine from the shipped weights
# (--init pacp_codec/pretrained/mae_default.safetensors) and sets max_steps from a timing
# probe (--max-steps overrides it): minutes of a GPU would train a new model to far below
# the shipped one's 531.5k steps, but continue that one by tens of thousands.
# Only what differs from default_stage15.yaml is given here.
extends: default_stage15.yaml
model:
  lmbda_max: 0.5
data:
  train: ../.device_data/train
  val: ../.device_data/val
optim:
  seed: 100
  lmbdas: [0.00045, 0.5]
  batch_size: 16
  max_steps: 40000
  precision: fp32
log:
  out: runs/gpu
  ckpt_every: 2000
