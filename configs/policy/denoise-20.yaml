# Ablation: 20 denoising steps in training and at inference (the paper's table; `paper` itself trains
# with 100 and infers with 10).
base: paper
params:
  num_train_timesteps: 20
  num_inference_steps: 20
