# Stage 12 of the default model: the stage-11 recipe from the stage-11 weights (N = 128
# already), seed 12, 30,000 steps, learning-rate steps at 15,000 and 22,500:
#   pacp train --config configs/default_stage12.yaml --init STAGE11.safetensors --out runs/v2s12
# where STAGE11 is `git show 04c063f:pacp_codec/pretrained/mae_default.safetensors`.
# Not shipped on its own: stage 13 went on from runs/v2s12/model.safetensors.
# Only what differs from default_stage11.yaml is given here.
extends: default_stage11.yaml
optim:
  seed: 12
log:
  out: runs/v2s12
