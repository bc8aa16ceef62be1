# Stage 12 of the default model: the stage-11 recipe from the stage-11 weights (N = 128
# already), seed 12, 30,000 steps, learning-rate steps at 15,000 and 22,500:
#   pacp train --config configs/default_stage12.yaml --init STAGE11.safetensors --out runs/v2s12
# where STAGE11 is `git show 04c063f:pacp_codec/pretrained/mae_default.safetensors`.
# Not shipped on its own: stage 13 went on from runs/v2s12/model.safetensors.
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
  crop: 128
optim:
  seed: 12
  batch_size: 8
  max_steps: 30000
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
  out: runs/v2s12
  log_every: 100
  val_every: 2000
  ckpt_every: 1000
  val_lmbdas: 8
