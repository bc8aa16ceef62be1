# Stage 17 of the default model: the stage-16 recipe (128x128 crops, lr 3e-5, fp32)
# from the stage-16 weights, seed 17, 14,000 steps (learning-rate steps at 7,000 and
# 10,500):
#   pacp train --config configs/default_stage17.yaml --init STAGE16 --out runs/v2s17
# where STAGE16 is the stage-16 model as shipped in commit 33dfad7
# (git show 33dfad7:pacp_codec/pretrained/mae_default.safetensors > STAGE16).
# Only what differs from default_stage16.yaml is given here.
extends: default_stage16.yaml
optim:
  seed: 17
log:
  out: runs/v2s17
