# The scenes of `doorpass demo`: the paper's, but every episode starts from the nominal start pose
# (0.90 m from the wall, facing the door). Door physics, lighting and colours are drawn as in `paper`.
# The start yaw of +-1 rad is what a policy needs most data for: with it fixed, the demo's
# 48 expert episodes and 3000 `state` training steps are enough to pass the door.
base: paper
randomization:
  start_pose: false
