# Stage 4 of the default model: widens the trained λ range up to 0.18 (about twice CompressAI's
# MSE quality 7) so the high-rate end has room to grow, and trains longer at a higher learning
# rate than stage 3, continuing the stage-3 weights:
#   pacp train --config configs/default_stage4.yaml --init STAGE3.safetensors --out runs/v2s4
# --init re-anchors the stage-3 modulation networks to the new range exactly
# (ModulatedAutoencoder.set_lmbda_range), so training starts from what stage 3 computed.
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
  seed: 3
  batch_size: 8
  max_steps: 20000
  lr: 1.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.7, 0.9]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.18]
  lmbda_sampling: log_uniform
  quantization: mixed  # see README "Training recipe": rounding mismatch of the noise proxy at low rates
log:
  out: runs/v2s4
  log_every: 100
  val_every: 1000
  ckpt_every: 1000
  val_lmbdas: 8
