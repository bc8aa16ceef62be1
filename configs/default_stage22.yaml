# Stage 22 of the default model: the stage-21 weights with their dead latent channels revived
# as in stage 21 (scripts/revive_latents.py --target-std 1.0) and, new, centred first
# (--centre: revived, their latents sat up to 77 quantisation steps from zero at the largest
# λ), then 6,000 steps with the rate's gradient into them off for the first 1,000 steps and
# ramped to full by step 3,000 (optim.revived_rate_ramp, as in stage 21), 128x128 crops at
# 1e-4 with a 500-step warm-up (learning-rate steps at 4,200 and 5,400), fp32, seed 22:
#   python scripts/revive_latents.py --init STAGE21 --data ../shared/data/cid22/train \
#       --target-std 1.0 --centre --out REVIVED
#   pacp train --config configs/default_stage22.yaml --init REVIVED --out runs/v2s22
# where STAGE21 is the stage-21 model as shipped in commit 42d1f17
# (git show 42d1f17:pacp_codec/pretrained/mae_default.safetensors > STAGE21).
# Only what differs from default_stage21.yaml is given here.
extends: default_stage21.yaml
optim:
  seed: 22
  max_steps: 6000
log:
  out: runs/v2s22
  val_every: 3000
