# The MS-SSIM variant of the default recipe's first phase (configs/default.yaml): loss
# R + λ·(1 − MS-SSIM) per sample (training/losses.py), with the λ of CompressAI's MS-SSIM
# qualities 1 to 7 in place of its MSE ones, so one model covers about the same rates as the
# MSE default.
#   pacp train --config configs/msssim.yaml --out runs/msssim
# Five MS-SSIM scales need at least 161 px a side: the crops are 256x256 (the config is
# refused under 176) and validation images smaller than 161 px are skipped. The model
# is the shipped one's shape (N = 128 from the start). Not trained in this repository
# (see README "Training").
# Relative data paths are resolved against this file's folder; log.out against the working directory.
model:
  N: 128
  M: 160
  hidden: 64
  lmbda_min: 2.40     # CompressAI's MS-SSIM quality 1
  lmbda_max: 115.37   # quality 7
data:
  train: ../../shared/data/cid22/train
  val: ../../shared/data/cid22/val
  crop: 256
optim:
  seed: 0
  batch_size: 8
  max_steps: 23000
  lr: 3.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.8, 0.93]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: ms-ssim
  lmbdas: [2.40, 4.58, 8.73, 16.64, 31.73, 60.50, 115.37]
  lmbda_sampling: log_uniform
  quantization: mixed
log:
  out: runs/msssim
  log_every: 100
  val_every: 1000
  ckpt_every: 1000
  val_lmbdas: 6
