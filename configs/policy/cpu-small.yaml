# A small visual diffusion policy that trains on a CPU in minutes: 4-layer CNN encoders on 48x64
# resized frames, a narrow U-Net, and the U-Net predicting the clean chunk (epsilon prediction, the
# paper's, needs thousands of steps more to sample precisely at this size). Same horizons, K = 100
# cosine schedule and 10 DDIM steps as the paper.
base: paper
params:
  encoder:
    backbone: convnet
    resize_shape: [48, 64]
    crop_shape: [44, 58]
    convnet_channels: [16, 32, 64, 64]
    feature_dim: 64
  down_dims: [64, 128, 256]
  diffusion_step_embed_dim: 64
  prediction_type: sample
