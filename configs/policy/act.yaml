# The paper's baseline: ACT (CVAE, transformer encoder-decoder, chunk of 16, temporal ensembling),
# ResNet-18 per camera like the diffusion policy.
type: act
