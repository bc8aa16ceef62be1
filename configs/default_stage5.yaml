# Stage 5 of the default model: more steps from the stage-4 weights at the same λ range, with
# half of them at lower learning rates (stages 2 and 4 gained little at lr 1e-4 after about
# 10,000 steps and most at the learning-rate steps):
#   pacp train --config configs/default_stage5.yaml --init STAGE4.safetensors --out runs/v2s5
# where STAGE4 is `git show 3ef3237:pacp_codec/pretrained/mae_default.safetensors`.
# Only what differs from default_stage4.yaml is given here.
extends: default_stage4.yaml
optim:
  seed: 4
  max_steps: 32000
  lr_milestones: [0.5, 0.8]
log:
  out: runs/v2s5
  val_every: 2000
