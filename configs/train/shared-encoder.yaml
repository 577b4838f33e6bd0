# Ablation (the paper's table, 0/10): one ResNet-18 shared by the three cameras.
base: paper
policy: shared-encoder
