# Stage 8 of the default model: the stage-7 recipe (transforms in bf16) from the stage-7 weights,
# 36,000 steps with a new seed, learning-rate steps at 18,000 and 27,000:
#   pacp train --config configs/default_stage8.yaml --init STAGE7.safetensors --out runs/v2s8
# where STAGE7 is `git show 428e3fb:pacp_codec/pretrained/mae_default.safetensors`.
# Only what differs from default_stage7.yaml is given here.
extends: default_stage7.yaml
optim:
  seed: 8
  max_steps: 36000
log:
  out: runs/v2s8
