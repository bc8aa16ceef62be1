# Stage 9 of the default model: the stage-8 recipe from the stage-8 weights,
# 36,000 steps with a new seed, learning-rate steps at 18,000 and 27,000:
#   pacp train --config configs/default_stage9.yaml --init STAGE8.safetensors --out runs/v2s9
# where STAGE8 is `git show f6ec981:pacp_codec/pretrained/mae_default.safetensors`.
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
  seed: 9
  batch_size: 8
  max_steps: 36000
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
  out: runs/v2s9
  log_every: 100
  val_every: 2000
  ckpt_every: 1000
  val_lmbdas: 8
