# Stage 2 of the shipped default model: continues the stage-1 weights of configs/default.yaml
# (pacp train --config configs/default_stage2.yaml --init STAGE1.safetensors --out runs/v2s2,
# where STAGE1 is the stage-1 model, e.g. runs/default/model.safetensors)
# with a fresh optimiser at a lower learning rate and a new data order.
# Relative data paths are resolved against this file's folder; log.out against the working directory.
model:
  N: 96
  M: 160
  hidden: 64
  lmbda_min: 0.0018    # CompressAI's MSE quality 1
  lmbda_max: 0.0932    # CompressAI's MSE quality 7
data:
  train: ../../shared/data/cid22/train
  val: ../../shared/data/cid22/val
  crop: 128
optim:
  seed: 1
  batch_size: 8
  max_steps: 30000
  lr: 1.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.7, 0.9]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.0018, 0.0035, 0.0067, 0.0130, 0.0250, 0.0483, 0.0932]
  lmbda_sampling: log_uniform
  quantization: mixed  # see README "Training recipe": rounding mismatch of the noise proxy at low rates
log:
  out: runs/v2s2
  log_every: 100
  val_every: 1000
  ckpt_every: 1000
  val_lmbdas: 6
