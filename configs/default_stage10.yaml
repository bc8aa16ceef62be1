# Stage 10 of the default model: the stage-9 recipe (stage 8's, bf16) from the stage-9 weights,
# 24,000 steps with a new seed, learning-rate steps at 12,000 and 18,000:
#   pacp train --config configs/default_stage10.yaml --init STAGE9.safetensors --out runs/v2s10
# where STAGE9 is runs/v2s9/model.safetensors, the output of configs/default_stage9.yaml.
# Only what differs from default_stage9.yaml is given here.
extends: default_stage9.yaml
optim:
  seed: 10
  max_steps: 24000
log:
  out: runs/v2s10
