# A visual diffusion policy that trains on a 2-core CPU in minutes (configs/policy/cpu-small.yaml:
# small CNN encoders on 48x64 frames, narrow U-Net), for checks of the whole pipeline.
base: paper
policy: cpu-small
steps: 2000
batch_size: 32
checkpoint_every: 500
optimizer:
  lr: 3.0e-4
  warmup_steps: 100
data:
  num_workers: 1
