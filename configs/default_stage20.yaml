# Stage 20 of the default model: the stage-19 weights with their 68 dead latent channels
# revived (scripts/revive_latents.py), trained as stage 19 was, with the rate's gradient into
# the revived channels off for the first 1,500 steps and ramped to full by step 4,500
# (optim.revived_rate_ramp). 8,000 steps of 128x128 crops at 1e-4 with a 500-step warm-up
# (learning-rate steps at 4,800 and 6,800), fp32, seed 20:
#   python scripts/revive_latents.py --init STAGE19 --data ../shared/data/cid22/train --out REVIVED
#   pacp train --config configs/default_stage20.yaml --init REVIVED --out runs/v2s20
# where STAGE19 is the stage-19 model as shipped in commit 9771d09
# (git show 9771d09:pacp_codec/pretrained/mae_default.safetensors > STAGE19).
# Only what differs from default_stage19.yaml is given here.
extends: default_stage19.yaml
optim:
  seed: 20
  max_steps: 8000
  revived_rate_ramp: [1500, 4500]
log:
  out: runs/v2s20
  val_every: 4000
