# Stage 13 of the default model: the stage-11 recipe from the stage-12 weights
# (N = 128), seed 13, 20,000 steps, learning-rate steps at 10,000 and 15,000:
#   pacp train --config configs/default_stage13.yaml --init runs/v2s12/model.safetensors \
#       --out runs/v2s13
# where runs/v2s12 is stage 12's output (configs/default_stage12.yaml), which was not shipped
# on its own.
# Only what differs from default_stage12.yaml is given here.
extends: default_stage12.yaml
optim:
  seed: 13
  max_steps: 20000
log:
  out: runs/v2s13
