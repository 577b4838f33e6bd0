# Ablation row of the paper's table: the paper's model (K = 100 diffusion steps in training) sampled
# with all 100 DDIM steps at inference; denoise-30/20/10 sample the same model in fewer steps, so
# their inference time falls with the steps. (`paper` samples in 10, as the paper deployed.)
base: paper
params:
  num_train_timesteps: 100
  num_inference_steps: 100
