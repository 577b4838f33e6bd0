# LeRobot's diffusion-policy architecture (the defaults of its DiffusionConfig) at our shapes: per
# camera a ResNet-18 trunk pooled by spatial softmax into 32 keypoints (64 coordinates), a linear
# to 64 features; a FiLM U-Net with down_dims (512, 1024, 2048) and a 128-d step embedding. One
# encoder per camera, training and inference as the paper's. For comparing size and latency.
base: paper
params:
  encoder:
    spatial_softmax_keypoints: 32
    feature_dim: 64
  down_dims: [512, 1024, 2048]
  diffusion_step_embed_dim: 128
