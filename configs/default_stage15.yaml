# Stage 15 of the default model: the stage-14 recipe (256x256 crops) again
# from the stage-14 weights (N = 128), seed 15,
# 16,000 steps, learning-rate steps at 8,000 and 12,000:
#   pacp train --config configs/default_stage15.yaml --init STAGE14 --out runs/v2s15
# where STAGE14 is the stage-14 model as shipped in commit 39562c6
# (git show 39562c6:pacp_codec/pretrained/mae_default.safetensors > STAGE14).
# Only what differs from default_stage14.yaml is given here.
extends: default_stage14.yaml
optim:
  seed: 15
log:
  out: runs/v2s15
