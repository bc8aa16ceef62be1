# Stage 26 of the default model: stage 25's weights (trained and measured, not shipped:
# docs/training_log.md) trained on for 9,000 steps with nothing revived and the learning
# rate at 3e-5 instead of 1e-4 (stages 16 and 17 ran at 3e-5 from a bf16-trained model; the
# revival stages 18 to 25 all at 1e-4). It asks what a whole stage at the lower rate gains,
# which the README's warm-up probe (300 steps) could not tell. 128x128 crops, a 500-step
# warm-up, learning-rate steps at 6,300 and 8,100, λ in [0.00045, 0.5], fp32, seed 26:
#   pacp train --config configs/default_stage26.yaml --init STAGE25 --out runs/v2s26
# where STAGE25 is runs/v2s25/model.safetensors of stage 25's run
# (configs/default_stage25.yaml, from revived stage-24 weights).
# Only what differs from default_stage25.yaml is given here.
extends: default_stage25.yaml
optim:
  seed: 26
  max_steps: 9000
  lr: 3.0e-5
  revived_rate_ramp: []
log:
  out: runs/v2s26
  val_every: 4500
