# The paper's diffusion policy: the dataclass defaults (ResNet-18 per camera, FiLM U-Net (256, 512, 1024),
# T_o=3, T_p=16, T_a=8, K=100 cosine DDPM, epsilon prediction, 10 DDIM steps at inference).
type: diffusion
