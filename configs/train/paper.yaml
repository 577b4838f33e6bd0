# The paper's run: its diffusion policy (configs/policy/paper.yaml), 100k steps, batch 64, AdamW 1e-4
# with warmup and cosine decay, EMA weights. The empty overlay: the TrainConfig defaults are these.
