# ACT beside the `state` diffusion policy on the same data and budget (configs/train/state.yaml):
# the same batch of 64 and schedule; ACT's learning rate (1e-5 at batch 8) scaled linearly to batch
# 64, ACT's weight decay, no EMA.
base: state
policy: act-state
optimizer:
  lr: 1.0e-4
  weight_decay: 1.0e-4
ema:
  enabled: false
