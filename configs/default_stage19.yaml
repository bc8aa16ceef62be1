# Stage 19 of the default model: the stage-18 weights with their 80 dead latent channels
# revived again (scripts/revive_latents.py), trained so that the rate does not push the
# revived channels back to zero before the decoder has learned to use them: the rate's
# gradient into their transforms is off for the first 1,500 steps and ramps to full by step
# 5,000 (optim.revived_rate_ramp). 10,000 steps of 128x128 crops at 1e-4 with a 500-step
# warm-up (learning-rate steps at 6,000 and 8,500), fp32, seed 19:
#   python scripts/revive_latents.py --init STAGE18 --data ../shared/data/cid22/train --out REVIVED
#   pacp train --config configs/default_stage19.yaml --init REVIVED --out runs/v2s19
# where STAGE18 is the stage-18 model as shipped in commit a7b38bd
# (git show a7b38bd:pacp_codec/pretrained/mae_default.safetensors > STAGE18).
# (It was started with max_steps 12000 and resumed from its step-2,000 checkpoint with 10000,
# before any learning-rate step, so the schedule is that of a plain 10,000-step run.)
# Only what differs from default_stage18.yaml is given here.
extends: default_stage18.yaml
optim:
  seed: 19
  max_steps: 10000
  revived_rate_ramp: [1500, 5000]
log:
  out: runs/v2s19
  val_every: 3000
