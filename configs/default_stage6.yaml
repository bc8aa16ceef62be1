# Stage 6 of the default model: the stage-5 recipe from the stage-5 weights with the transforms
# in bf16 (autocast; up to 1.6x the steps per second on this machine's AMX cores), 45,000 steps
# with a new seed, learning-rate steps at 22,500 and 33,750:
#   pacp train --config configs/default_stage6.yaml --init STAGE5.safetensors --out runs/v2s6
# where STAGE5 is `git show 2ad296f:pacp_codec/pretrained/mae_default.safetensors`.
# Only what differs from default_stage5.yaml is given here.
extends: default_stage5.yaml
optim:
  seed: 6
  max_steps: 45000
  lr_milestones: [0.5, 0.75]
  precision: bf16
log:
  out: runs/v2s6
