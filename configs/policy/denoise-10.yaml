# Ablation past the paper's table: 10 denoising steps in training and at inference. (The paper's
# deployment observation, trained with 100 and run with 10, is the `paper` preset itself.)
base: paper
params:
  num_train_timesteps: 10
  num_inference_steps: 10
