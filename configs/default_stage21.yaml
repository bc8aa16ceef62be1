# Stage 21 of the default model: the stage-20 weights with their 66 dead latent channels
# revived with twice the initial gain of stages 18 to 20 (scripts/revive_latents.py
# --target-std 1.0: their symbols start at a standard deviation of one quantisation step at
# the largest λ, not half a step), then 4,500 steps with the rate's gradient into them off
# for the first 1,000 steps and ramped to full by step 3,000 (optim.revived_rate_ramp),
# 128x128 crops at 1e-4 with a 500-step warm-up (learning-rate steps at 3,150 and 4,050),
# fp32, seed 21:
#   python scripts/revive_latents.py --init STAGE20 --data ../shared/data/cid22/train \
#       --target-std 1.0 --out REVIVED
#   pacp train --config configs/default_stage21.yaml --init REVIVED --out runs/v2s21
# where STAGE20 is the stage-20 model as shipped in commit e325a2f
# (git show e325a2f:pacp_codec/pretrained/mae_default.safetensors > STAGE20).
# Only what differs from default_stage20.yaml is given here.
extends: default_stage20.yaml
optim:
  seed: 21
  max_steps: 4500
  lr_milestones: [0.7, 0.9]
  revived_rate_ramp: [1000, 3000]
log:
  out: runs/v2s21
  val_every: 2250
