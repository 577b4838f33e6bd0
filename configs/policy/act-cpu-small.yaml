# A small ACT for CPU runs: the cpu-small encoders and a narrow transformer.
base: act
params:
  encoder:
    backbone: convnet
    resize_shape: [48, 64]
    crop_shape: [44, 58]
    convnet_channels: [16, 32, 64, 64]
  dim_model: 64
  n_heads: 4
  dim_feedforward: 256
  n_encoder_layers: 2
  n_vae_encoder_layers: 2
