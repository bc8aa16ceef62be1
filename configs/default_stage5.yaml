# Stage 5 of the default model: more steps from the stage-4 weights at the same λ range, with
# half of them at lower learning rates (stages 2 and 4 gained little at lr 1e-4 after about
# 10,000 steps and most at the learning-rate steps):
#   pacp train --config configs/default_stage5.yaml --init STAGE4.safetensors --out runs/v2s5
# where STAGE4 is `git show 3ef3237:pacp_codec/pretrained/mae_default.safetensors`.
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
  seed: 4
  batch_size: 8
  max_steps: 32000
  lr: 1.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.5, 0.8]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.18]
  lmbda_sampling: log_uniform
  quantization: mixed  # see README "Training recipe": rounding mismatch of the noise proxy at low rates
log:
  out: runs/v2s5
  log_every: 100
  val_every: 2000
  ckpt_every: 1000
  val_lmbdas: 8
