# Stage 9 of the default model: the stage-8 recipe from the stage-8 weights,
# 36,000 steps with a new seed, learning-rate steps at 18,000 and 27,000:
#   pacp train --config configs/default_stage9.yaml --init STAGE8.safetensors --out runs/v2s9
# where STAGE8 is `git show f6ec981:pacp_codec/pretrained/mae_default.safetensors`.
# Only what differs from default_stage8.yaml is given here.
extends: default_stage8.yaml
optim:
  seed: 9
log:
  out: runs/v2s9
