# Stage 27 of the default model: stage 26's weights (the model shipped after stage 26)
# trained on for 20,000 steps, more than twice stage 26's 9,000, at lr 5e-5 (between stage
# 26's 3e-5 and the revival stages' 1e-4), nothing revived. It asks what a longer stage buys
# when every 45-minute stage since stage 23 has given about 1 % BD-rate. 128x128 crops, a
# 500-step warm-up, learning-rate steps at 14,000 and 18,000, λ in [0.00045, 0.5], fp32,
# seed 27:
#   pacp train --config configs/default_stage27.yaml --init STAGE26 --out runs/v2s27
# where STAGE26 is runs/v2s26/model.safetensors of stage 26's run, the model shipped as
# pacp_codec/pretrained/mae_default.safetensors until stage 27.
# Only what differs from default_stage26.yaml is given here.
extends: default_stage26.yaml
optim:
  seed: 27
  max_steps: 20000
  lr: 5.0e-5
log:
  out: runs/v2s27
  val_every: 10000
