# Fast learning checks: a diffusion policy on proprioception plus the door's privileged state, no
# images (configs/policy/state.yaml).
base: paper
policy: state
steps: 3000
checkpoint_every: 1000
optimizer:
  lr: 3.0e-4
  warmup_steps: 100
data:
  num_workers: 0
