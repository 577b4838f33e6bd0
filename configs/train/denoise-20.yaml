# Ablation (the paper's table): K = 20 DDPM steps in training; inference keeps 10 DDIM steps on that
# schedule, as the paper deployed.
base: paper
policy_overrides:
  num_train_timesteps: 20
