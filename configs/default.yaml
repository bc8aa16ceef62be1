# Stage 1 of the shipped default model (pacp_codec/pretrained/mae_default.safetensors); stages 2 to 27 are configs/default_stage2.yaml to configs/default_stage27.yaml, each extending the one before (stage 11 widens N to 128, stages 14 and 15 train on 256x256 crops, stages 16 and 17 at a third of the learning rate, stages 18 to 24 from models whose dead latent channels scripts/revive_latents.py revived, stages 19 to 24 with the rate gradient into them ramped in, stages 22 to 24 with them centred first, stages 23 and 24 on λ up to 0.5 instead of 0.18, stage 24 with the slowest ramp, stage 25 with the ramp over the whole stage (not shipped on its own), stage 26 from stage 25 at lr 3e-5 with nothing revived, stage 27 a longer stage at 5e-5).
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
  seed: 0
  batch_size: 8
  max_steps: 23000
  lr: 3.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.8, 0.93]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.0018, 0.0035, 0.0067, 0.0130, 0.0250, 0.0483, 0.0932]
  lmbda_sampling: log_uniform
  quantization: mixed  # see README "Training recipe": rounding mismatch of the noise proxy at low rates
log:
  out: runs/default
  log_every: 100
  val_every: 1000
  ckpt_every: 1000
  val_lmbdas: 6
