# Stage 14 of the default model: the stage-11 recipe with 256x256 crops instead of 128x128
# (batch 8, so 4x the pixels per step), from the stage-13 weights (N = 128), seed 14,
# 16,000 steps, learning-rate steps at 8,000 and 12,000:
#   pacp train --config configs/default_stage14.yaml --init STAGE13 --out runs/v2s14
# where STAGE13 is the stage-13 model as shipped in commit 79956d3
# (git show 79956d3:pacp_codec/pretrained/mae_default.safetensors > STAGE13).
# Only what differs from default_stage13.yaml is given here.
extends: default_stage13.yaml
data:
  crop: 256
optim:
  seed: 14
  max_steps: 16000
log:
  out: runs/v2s14
