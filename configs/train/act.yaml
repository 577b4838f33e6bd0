# The paper's baseline: ACT (configs/policy/act.yaml) with ACT's own optimizer settings (Zhao et al.
# 2023: lr 1e-5, weight decay 1e-4, batch 8, no EMA, no warmup).
base: paper
policy: act
batch_size: 8
optimizer:
  lr: 1.0e-5
  weight_decay: 1.0e-4
  warmup_steps: 0
ema:
  enabled: false
