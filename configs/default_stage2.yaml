# Stage 2 of the shipped default model: continues the stage-1 weights of configs/default.yaml
# (pacp train --config configs/default_stage2.yaml --init STAGE1.safetensors --out runs/v2s2,
# where STAGE1 is the stage-1 model, e.g. runs/default/model.safetensors)
# with a fresh optimiser at a lower learning rate and a new data order.
# Only what differs from default.yaml is given here.
extends: default.yaml
optim:
  seed: 1
  max_steps: 30000
  lr: 1.0e-4
  lr_milestones: [0.7, 0.9]
log:
  out: runs/v2s2
