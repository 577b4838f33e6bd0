# Proprioception plus the door's privileged state, no images: fast learning checks. Like cpu-small,
# a narrow U-Net that predicts the clean chunk (set params.prediction_type=epsilon for the paper's).
base: paper
params:
  cameras: []
  use_privileged: true
  down_dims: [64, 128, 256]
  diffusion_step_embed_dim: 64
  prediction_type: sample
