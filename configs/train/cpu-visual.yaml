# The visual recipe of docs/evaluation.md: the cpu-small policy on 48x64 frames (the size its
# encoders resize to) with colour jitter, batch 64, 18000 steps (68 min on a 2-core CPU). Collect
# its store with --set images.height=48 --set images.width=64, and evaluate with the same.
base: cpu-small
steps: 18000
batch_size: 64
checkpoint_every: 2000
policy_overrides:
  image_shape: [48, 64]
  encoder:
    color_jitter:
      brightness: 0.2
      contrast: 0.2
      saturation: 0.3
      hue: 0.08
