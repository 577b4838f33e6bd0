# No randomization: the nominal scene (start pose, appearance, lights, door physics) for every seed.
base: paper
randomization:
  start_pose: false
  lighting:
    enabled: false
  appearance:
    enabled: false
  door_physics:
    enabled: false
