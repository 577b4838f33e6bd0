# Closers, door shapes and imperfect sensors together (docs/simulation.md): the closer preset's
# EN 1154 sizes 2-4 on 20-60 kg leaves, the varied preset's shapes and both hinge sides, and the
# robot's sensors with odometry drift, encoder and camera noise, one period of action latency.
base: closer
randomization:
  geometry:
    enabled: true
sensors:
  enabled: true
