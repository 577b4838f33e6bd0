# ACT on proprioception plus the door's privileged state, no images: the baseline beside the `state`
# diffusion policy (configs/policy/state.yaml), same inputs.
base: act
params:
  cameras: []
  use_privileged: true
