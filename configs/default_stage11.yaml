# Stage 11 of the default model: the stage-10 weights widened from N = 96 to N = 128 channels
# in the hidden stages (ModulatedAutoencoder.widen: the new channels start disconnected, so
# training starts from exactly what stage 10 computes), then the stage-10 recipe with a new
# seed, 30,000 steps, learning-rate steps at 15,000 and 22,500:
#   pacp train --config configs/default_stage11.yaml --init STAGE10.safetensors --out runs/v2s11
# where STAGE10 is `git show 1e8204d:pacp_codec/pretrained/mae_default.safetensors`.
# Only what differs from default_stage10.yaml is given here.
extends: default_stage10.yaml
model:
  N: 128
optim:
  seed: 11
  max_steps: 30000
log:
  out: runs/v2s11
