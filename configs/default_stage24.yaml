# Stage 24 of the default model: the stage-23 weights with their dead latent channels revived
# and centred as in stages 22 and 23 (scripts/revive_latents.py --target-std 1.0 --centre),
# then the rate's gradient into them ramped in far more slowly than before: off for the first
# 1,500 steps and ramped to full by step 6,500 (optim.revived_rate_ramp; 3,500 steps of ramp
# in stage 19, which kept 12 of 80 alive, 2,000-3,000 in stages 20 to 23, which kept 2 or 3).
# 9,000 steps of 128x128 crops at 1e-4 with a 500-step warm-up (learning-rate steps at 6,300
# and 8,100), λ in [0.00045, 0.5] as in stage 23, fp32, seed 24:
#   python scripts/revive_latents.py --init STAGE23 --data ../shared/data/cid22/train \
#       --target-std 1.0 --centre --out REVIVED
#   pacp train --config configs/default_stage24.yaml --init REVIVED --out runs/v2s24
# where STAGE23 is the stage-23 model as shipped in commit f0c5775
# (git show f0c5775:pacp_codec/pretrained/mae_default.safetensors > STAGE23).
# Only what differs from default_stage23.yaml is given here.
extends: default_stage23.yaml
optim:
  seed: 24
  max_steps: 9000
  revived_rate_ramp: [1500, 6500]
log:
  out: runs/v2s24
  val_every: 4500
