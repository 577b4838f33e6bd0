# Ablation: one ResNet-18 shared by the three cameras (the paper's 0/10 row).
base: paper
params:
  encoder:
    share_across_cameras: true
