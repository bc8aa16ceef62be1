# Stage 7 of the default model: the stage-6 recipe (transforms in bf16) from the stage-6 weights,
# 40,000 steps with a new seed, learning-rate steps at 20,000 and 30,000:
#   pacp train --config configs/default_stage7.yaml --init STAGE6.safetensors --out runs/v2s7
# where STAGE6 is `git show b13bc50:pacp_codec/pretrained/mae_default.safetensors`.
# Only what differs from default_stage6.yaml is given here.
extends: default_stage6.yaml
optim:
  seed: 7
  max_steps: 40000
log:
  out: runs/v2s7
