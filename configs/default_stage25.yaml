# Stage 25 of the default model: the stage-24 weights with their dead latent channels revived
# and centred as before (scripts/revive_latents.py --target-std 1.0 --centre), then 7,000 steps
# with the rate's gradient into them off for the first 1,000 steps and ramped in over the whole
# rest of the stage, full only at its last step (optim.revived_rate_ramp: [1000, 7000]). Stage
# 24's 5,000-step ramp, the slowest until then, kept 3 of 60, and since stage 20 most revived
# channels have died while the ramp rose; this asks whether channels that meet the full rate
# only at the end pay for their bits on Kodak. 128x128 crops at 1e-4 with a 500-step warm-up
# (learning-rate steps at 4,900 and 6,300), λ in [0.00045, 0.5], fp32, seed 25:
#   python scripts/revive_latents.py --init STAGE24 --data ../shared/data/cid22/train \
#       --target-std 1.0 --centre --out REVIVED
#   pacp train --config configs/default_stage25.yaml --init REVIVED --out runs/v2s25
# where STAGE24 is the stage-24 model as shipped in commit 3700158
# (git show 3700158:pacp_codec/pretrained/mae_default.safetensors > STAGE24).
# Only what differs from default_stage24.yaml is given here.
extends: default_stage24.yaml
optim:
  seed: 25
  max_steps: 7000
  revived_rate_ramp: [1000, 7000]
log:
  out: runs/v2s25
  val_every: 3500
