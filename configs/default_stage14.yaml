# Stage 14 of the default model: the stage-11 recipe with 256x256 crops instead of 128x128
# (batch 8, so 4x the pixels per step), from the stage-13 weights (N = 128), seed 14,
# 16,000 steps, learning-rate steps at 8,000 and 12,000:
#   pacp train --config configs/default_stage14.yaml --init STAGE13 --out runs/v2s14
# where STAGE13 is the stage-13 model as shipped in commit 79956d3
# (git show 79956d3:pacp_codec/pretrained/mae_default.safetensors > STAGE13).
# Relative data paths are resolved against this file's folder; log.out against the working directory.
model:
  N: 128
  M: 160
  hidden: 64
  lmbda_min: 0.00045   # a quarter of CompressAI's MSE quality 1
  lmbda_max: 0.18      # about twice CompressAI's MSE quality 7
data:
  train: ../../shared/data/cid22/train
  val: ../../shared/data/cid22/val
  crop: 256
optim:
  seed: 14
  batch_size: 8
  max_steps: 16000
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
  out: runs/v2s14
  log_every: 100
  val_every: 2000
  ckpt_every: 1000
  val_lmbdas: 8
