# The recipe of the shipped default model (pacp_codec/pretrained/mae_default.safetensors), from scratch:
#   pacp train --config configs/default.yaml --out runs/default
# 27 phases, run in order; each starts from the model the one before ended with, with a fresh Adam and
# learning-rate schedule, and gives its steps and the keys in which it differs from the phase before.
# Phase N is stage N of docs/training_log.md. Each phase's model and best model go to OUT/phase-NN/, the
# training checkpoint to OUT/checkpoint.pt (--resume OUT/checkpoint.pt continues mid-recipe); --phases A:B
# runs part of it, e.g. the last phase from the shipped model:
#   pacp train --config configs/default.yaml --phases 27 --init pacp_codec/pretrained/mae_default.safetensors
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
  lr: 3.0e-4
  aux_lr: 1.0e-3
  lr_milestones: [0.8, 0.93]
  lr_gamma: 0.3
  clip_grad: 1.0
  distortion: mse
  lmbdas: [0.0018, 0.0035, 0.0067, 0.0130, 0.0250, 0.0483, 0.0932]
  lmbda_sampling: log_uniform
  quantization: mixed  # the decoder sees rounded latents (straight-through), as at test time
log:
  out: runs/default
  log_every: 100
  val_every: 1000
  ckpt_every: 1000
  val_lmbdas: 6
phases:
  # 1: N = 96, batch 8 of 128x128 crops, λ log-uniform over [0.0018, 0.0932], Adam 3e-4, fp32
  - {steps: 23000}
  # 2: Adam 1e-4, seed 1
  - {steps: 30000, seed: 1, lr: 1.0e-4, lr_milestones: [0.7, 0.9]}
  # 3: the λ range widened down to 0.00045 (modulation re-anchored), Adam 5e-5, validation at 8 λ
  - {steps: 14000, reanchor: {lmbda_min: 0.00045}, seed: 2, lr: 5.0e-5, lr_milestones: [0.6, 0.85],
     lmbdas: [0.00045, 0.0932], val_lmbdas: 8}
  # 4: the λ range widened up to 0.18 (re-anchored), Adam 1e-4
  - {steps: 20000, reanchor: {lmbda_max: 0.18}, seed: 3, lr: 1.0e-4, lr_milestones: [0.7, 0.9],
     lmbdas: [0.00045, 0.18]}
  # 5: learning-rate steps earlier, at half and 0.8 of the phase
  - {steps: 32000, seed: 4, lr_milestones: [0.5, 0.8], val_every: 2000}
  # 6: the transforms in bf16 autocast
  - {steps: 45000, seed: 6, lr_milestones: [0.5, 0.75], precision: bf16}
  # 7: phase 6's settings, seed 7
  - {steps: 40000, seed: 7}
  # 8: seed 8
  - {steps: 36000, seed: 8}
  # 9: seed 9
  - {steps: 36000, seed: 9}
  # 10: seed 10
  - {steps: 24000, seed: 10}
  # 11: N widened from 96 to 128 (x̂ and rate unchanged at the start)
  - {steps: 30000, widen: {N: 128}, seed: 11}
  # 12: seed 12
  - {steps: 30000, seed: 12}
  # 13: seed 13
  - {steps: 20000, seed: 13}
  # 14: 256x256 crops
  - {steps: 16000, seed: 14, crop: 256}
  # 15: seed 15
  - {steps: 16000, seed: 15}
  # 16: 128x128 crops again, Adam 3e-5, fp32
  - {steps: 14000, seed: 16, crop: 128, lr: 3.0e-5, precision: fp32, val_every: 7000}
  # 17: seed 17
  - {steps: 14000, seed: 17}
  # 18: the dead latent channels revived; Adam 1e-4 with a 500-step warm-up
  - {steps: 11000, revive: {}, seed: 18, lr: 1.0e-4, warmup_steps: 500, lr_milestones: [0.6, 0.85],
     val_every: 3500}
  # 19: revived again; the rate's gradient into them off to step 1,500, full from 5,000
  - {steps: 10000, revive: {}, seed: 19, revived_rate_ramp: [1500, 5000], val_every: 3000}
  # 20: revived again; ramp [1500, 4500]
  - {steps: 8000, revive: {}, seed: 20, revived_rate_ramp: [1500, 4500], val_every: 4000}
  # 21: revived with symbols of one quantisation step at the top λ; ramp [1000, 3000]
  - {steps: 4500, revive: {target_std: 1.0}, seed: 21, lr_milestones: [0.7, 0.9],
     revived_rate_ramp: [1000, 3000], val_every: 2250}
  # 22: revived as in 21 and centred first
  - {steps: 6000, revive: {target_std: 1.0, centre: true}, seed: 22, val_every: 3000}
  # 23: revived and centred; the λ range widened up to 0.5 (re-anchored)
  - {steps: 7000, revive: {target_std: 1.0, centre: true}, reanchor: {lmbda_max: 0.5}, seed: 23,
     lmbdas: [0.00045, 0.5], val_every: 3500}
  # 24: revived and centred; ramp [1500, 6500]
  - {steps: 9000, revive: {target_std: 1.0, centre: true}, seed: 24, revived_rate_ramp: [1500, 6500],
     val_every: 4500}
  # 25: revived and centred; ramp [1000, 7000], full only at the last step
  - {steps: 7000, revive: {target_std: 1.0, centre: true}, seed: 25, revived_rate_ramp: [1000, 7000],
     val_every: 3500}
  # 26: nothing revived, Adam 3e-5 (500-step warm-up)
  - {steps: 9000, seed: 26, lr: 3.0e-5, revived_rate_ramp: [], val_every: 4500}
  # 27: Adam 5e-5 (500-step warm-up)
  - {steps: 20000, seed: 27, lr: 5.0e-5, val_every: 10000}
