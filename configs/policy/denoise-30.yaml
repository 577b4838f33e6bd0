# Ablation (the paper's table): 30 denoising steps in training and at inference, so inference time
# falls with the steps. (`paper` trains with 100 and infers with 10, as the paper deployed.)
base: paper
params:
  num_train_timesteps: 30
  num_inference_steps: 30
