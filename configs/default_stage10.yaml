# Stage 10 of the default model: the stage-9 recipe (stage 8's, bf16) from the stage-9 weights,
# 24,000 steps with a new seed, learning-rate steps at 12,000 and 18,000:
#   pacp train --config configs/default_stage10.yaml --init STAGE9.safetensors --out runs/v2s10
# where STAGE9 is runs/v2s9/model.safetensors, the output of configs/default_stage9.yaml.
# Relative data paths are resolved against this file's folder; log.out against the working directory.
model:
  N: 96
  M: 160
  hidden: 64
  lmbda_min: 0.00045   # a quarter of CompressAI's MSE quality 1
  lmbda_max: 0.18      # about twice CompressAI's MSE quality 7
data:
  train: ../../shared/data/cid22/train
  val: ../../shared/data/cid22/val
  crop: 128
optim:
  seed: 10
  batch_size: 8
  max_steps: 24000
  lr: 1.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.5, 0.75]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.18]
  lmbda_sampling: log_uniform
  precision: bf16
  quantization: mixed  # see README "Training recipe": rounding mismatch of the noise proxy at low rates
log:
  out: runs/v2s10
  log_every: 100
  val_every: 2000
  ckpt_every: 1000
  val_lmbdas: 8
