# Stage 23 of the default model: the stage-22 weights with their dead latent channels revived
# and centred as in stage 22 (scripts/revive_latents.py --target-std 1.0 --centre), and the
# trained λ range widened at the top from 0.18 to 0.5 (--init re-anchors the modulation
# networks, ModulatedAutoencoder.set_lmbda_range, as in stage 4): at 0.18 the model reached
# only 1.24 bpp on Kodak, short of the 1.5 the codec issue asks for, and a larger λ weighs
# distortion more against the rate the revived channels pay. 7,000 steps of 128x128 crops at
# 1e-4 with a 500-step warm-up (learning-rate steps at 4,900 and 6,300), the rate's gradient
# into the revived channels off for the first 1,000 steps and ramped to full by step 3,000
# (optim.revived_rate_ramp, as in stages 21 and 22), fp32, seed 23:
#   python scripts/revive_latents.py --init STAGE22 --data ../shared/data/cid22/train \
#       --target-std 1.0 --centre --out REVIVED
#   pacp train --config configs/default_stage23.yaml --init REVIVED --out runs/v2s23
# where STAGE22 is the stage-22 model as shipped in commit 9070c8e
# (git show 9070c8e:pacp_codec/pretrained/mae_default.safetensors > STAGE22).
# Only what differs from default_stage22.yaml is given here.
extends: default_stage22.yaml
model:
  lmbda_max: 0.5
optim:
  seed: 23
  max_steps: 7000
  lmbdas: [0.00045, 0.5]
log:
  out: runs/v2s23
  val_every: 3500
