# Stage 18 of the default model: the stage-17 weights with their 80 dead latent channels
# revived (scripts/revive_latents.py), 11,000 steps of 128x128 crops at 1e-4 with a
# 500-step warm-up (learning-rate steps at 6,600 and 9,350), fp32, seed 18:
#   python scripts/revive_latents.py --init STAGE17 --data ../shared/data/cid22/train --out REVIVED
#   pacp train --config configs/default_stage18.yaml --init REVIVED --out runs/v2s18
# where STAGE17 is the stage-17 model as shipped in commit 9ba1513
# (git show 9ba1513:pacp_codec/pretrained/mae_default.safetensors > STAGE17).
# REVIVED was written by scripts/revive_latents.py as of commit 76bb310, which ran the analysis
# one crop at a time; the later batched version prints the same rates (to 4 decimals) but its
# fitted densities differ by float rounding (up to 1.2 in the quantiles).
# (It was started with max_steps 14000 and resumed from its step-6,000 checkpoint with 11000,
# before any learning-rate step, so the schedule is that of a plain 11,000-step run.)
# Only what differs from default_stage17.yaml is given here.
extends: default_stage17.yaml
optim:
  seed: 18
  lr: 1.0e-4
  warmup_steps: 500
  max_steps: 11000
  lr_milestones: [0.6, 0.85]
log:
  out: runs/v2s18
  val_every: 3500
