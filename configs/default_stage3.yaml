# Stage 3 of the default model: widens the trained λ range down to 0.00045 (a quarter of
# CompressAI's MSE quality 1) so the low-rate end reaches further, continuing the stage-2 weights:
#   pacp train --config configs/default_stage3.yaml --init STAGE2.safetensors --out runs/v2s3
# --init re-anchors the stage-2 modulation networks to the new range exactly
# (ModulatedAutoencoder.set_lmbda_range), so training starts from what stage 2 computed.
# Relative data paths are resolved against this file's folder; log.out against the working directory.
model:
  N: 96
  M: 160
  hidden: 64
  lmbda_min: 0.00045   # a quarter of CompressAI's MSE quality 1
  lmbda_max: 0.0932    # CompressAI's MSE quality 7
data:
  train: ../../shared/data/cid22/train
  val: ../../shared/data/cid22/val
  crop: 128
optim:
  seed: 2
  batch_size: 8
  max_steps: 20000
  lr: 5.0e-5
  aux_lr: 1.0e-3
  lr_milestones: [0.6, 0.85]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.0932]
  lmbda_sampling: log_uniform
  quantization: mixed  # see README "Training recipe": rounding mismatch of the noise proxy at low rates
log:
  out: runs/v2s3
  log_every: 100
  val_every: 1000
  ckpt_every: 1000
  val_lmbdas: 8
