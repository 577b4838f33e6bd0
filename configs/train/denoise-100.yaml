# Ablation (the paper's table): the diffusion policy with 100 denoising steps in training and at
# inference (configs/policy/denoise-100.yaml, where the value has its home).
base: paper
policy: denoise-100
