# Stage 16 of the default model: the stage-13 recipe (128x128 crops) from the stage-15
# weights (N = 128), seed 16, 14,000 steps (learning-rate steps at 7,000 and 10,500),
# in fp32 (the 2-core AVX2 EPYC it ran on emulates bf16), at a lower learning rate:
# 3e-5 instead of 1e-4 (scripts/probe_warmup.py: at 1e-4 a fresh Adam first loses
# ground on the shipped model, at 3e-5 it holds its level):
#   pacp train --config configs/default_stage16.yaml --init STAGE15 --out runs/v2s16
# where STAGE15 is the stage-15 model as shipped in commit e2defa5
# (git show e2defa5:pacp_codec/pretrained/mae_default.safetensors > STAGE15).
# Only what differs from default_stage15.yaml is given here.
extends: default_stage15.yaml
data:
  crop: 128
optim:
  seed: 16
  lr: 0.00003
  precision: fp32
  max_steps: 14000
log:
  out: runs/v2s16
  val_every: 7000
