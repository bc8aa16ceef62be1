# From scratch on one GPU: the paper's model trained on a user's images in one phase, no surgery.
#   pacp train --config configs/gpu_scratch.yaml --train-data DATA... --val-data VAL... --out runs/scratch
# (--workers 15 on 16 CPUs, the default stopping at 8; the data paths below are this repository's CID22 copy).
# * Widths N = 128, M = 192 (the paper's defaults): 2.33 M parameters, a 9.3 MB model file in float32
#   (the shipped model, N = 128, M = 160: 8.4 MB).
# * Latent channels kept alive from the start: optim.rate_ramp [0, 5000] gives no channel the rate's
#   gradient before the distortion has shaped it, ramping it in over the first 5,000 steps (the loss
#   counts the true rate throughout); the CPU recipe instead revived 57-80 dead channels in stages 18-25.
# * λ log-uniform over the whole range the shipped model covers, [0.00045, 0.5].
# * Schedule: Adam 1e-4, x0.3 at 80 % and 95 % of the steps, 256x256 crops, batch 16, scale augmentation
#   (crops of images down-scaled by up to 2x), bf16 autocast on the GPU (precision auto).
# * Steps: 300,000 (CompressAI's models train for 1-2 M at batch 8-16; the shipped model had 531,500
#   at batch 8 of 128x128). Hours on one H100: docs/training.md, "A from-scratch recipe for a GPU"
#   (an estimate from CPU measurements, scripts/probe_gpu_scratch.py; no GPU has run this config).
model:
  N: 128
  M: 192
  hidden: 64
  lmbda_min: 0.00045
  lmbda_max: 0.5
data:
  train: ../../shared/data/cid22/train
  val: ../../shared/data/cid22/val
  crop: 256
  scale_min: 0.5
  val_max_images: 16
optim:
  seed: 0
  batch_size: 16
  max_steps: 300000
  lr: 1.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.8, 0.95]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.00045, 0.5]
  lmbda_sampling: log_uniform
  quantization: mixed
  precision: auto
  rate_ramp: [0, 5000]
log:
  out: runs/gpu_scratch
  log_every: 200
  val_every: 10000
  ckpt_every: 5000
  val_lmbdas: 8
