# The MS-SSIM variant of the default recipe: loss R + λ·(1 − MS-SSIM) per sample
# (training/losses.py), with the λ of CompressAI's MS-SSIM qualities 1 to 7 in place of
# its MSE ones, so one model covers about the same rates as the MSE default.
#   pacp train --config configs/msssim.yaml --out runs/msssim
# Five MS-SSIM scales need at least 161 px a side: the crops are 256x256 (the config is
# refused under 176) and validation images smaller than 161 px are skipped. The model
# is the shipped one's shape (N = 128 from the start). Not trained in this repository
# (see README "Training"); only what differs from default.yaml is given here.
extends: default.yaml
model:
  N: 128
  lmbda_min: 2.40     # CompressAI's MS-SSIM quality 1
  lmbda_max: 115.37   # quality 7
data:
  crop: 256
optim:
  distortion: ms-ssim
  lmbdas: [2.40, 4.58, 8.73, 16.64, 31.73, 60.50, 115.37]
log:
  out: runs/msssim
