# Stage 4 of the default model: widens the trained λ range up to 0.18 (about twice CompressAI's
# MSE quality 7) so the high-rate end has room to grow, and trains longer at a higher learning
# rate than stage 3, continuing the stage-3 weights:
#   pacp train --config configs/default_stage4.yaml --init STAGE3.safetensors --out runs/v2s4
# --init re-anchors the stage-3 modulation networks to the new range exactly
# (ModulatedAutoencoder.set_lmbda_range), so training starts from what stage 3 computed.
# Only what differs from default_stage3.yaml is given here.
extends: default_stage3.yaml
model:
  lmbda_max: 0.18      # about twice CompressAI's MSE quality 7
optim:
  seed: 3
  lr: 1.0e-4
  lr_milestones: [0.7, 0.9]
  lmbdas: [0.00045, 0.18]
log:
  out: runs/v2s4
