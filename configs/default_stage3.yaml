# Stage 3 of the default model: widens the trained λ range down to 0.00045 (a quarter of
# CompressAI's MSE quality 1) so the low-rate end reaches further, continuing the stage-2 weights:
#   pacp train --config configs/default_stage3.yaml --init STAGE2.safetensors --out runs/v2s3
# --init re-anchors the stage-2 modulation networks to the new range exactly
# (ModulatedAutoencoder.set_lmbda_range), so training starts from what stage 2 computed.
# Only what differs from default_stage2.yaml is given here.
extends: default_stage2.yaml
model:
  lmbda_min: 0.00045   # a quarter of CompressAI's MSE quality 1
optim:
  seed: 2
  max_steps: 20000
  lr: 5.0e-5
  lr_milestones: [0.6, 0.85]
  lmbdas: [0.00045, 0.0932]
log:
  out: runs/v2s3
  val_lmbdas: 8
