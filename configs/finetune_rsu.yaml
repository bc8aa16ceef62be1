# RSU fine-tuning (paper, appendix "Fine-tuning Phase"): adapt the shipped MAE to one
# camera from a few of its frames. Start from the shipped weights with --init:
#   pacp frames ../shared/data/dashcam/solidWhiteRight.mp4 runs/rsu/train --count 8 --step 10
#   pacp frames ../shared/data/dashcam/solidWhiteRight.mp4 runs/rsu/val --start 130 --count 8 --step 10
#   pacp train --config configs/finetune_rsu.yaml --init pacp_codec/pretrained/mae_default.safetensors \
#       --train-data runs/rsu/train --val-data runs/rsu/val --out runs/rsu/model
# The model section must equal the architecture and λ range of the --init weights (the run in
# the README's "RSU fine-tuning" was made from the stage-15 weights, when both ends were
# [0.00045, 0.18]; since stage 23 the shipped model is trained up to 0.5).
model:
  N: 128
  M: 160
  hidden: 64
  lmbda_min: 0.00045
  lmbda_max: 0.5
data:
  train: ../runs/rsu/train
  val: ../runs/rsu/val
  crop: 256
optim:
  seed: 0
  batch_size: 4
  max_steps: 1000
  lr: 5.0e-5
  lr_milestones: [0.8]
  lmbdas: [0.00045, 0.5]
  quantization: mixed
log:
  out: runs/rsu/model
  log_every: 50
  val_every: 250
  ckpt_every: 250
