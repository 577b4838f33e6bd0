# Wider ranges than the paper's: start pose, lighting, appearance and door physics.
base: paper
start:
  lateral_jitter: 0.08
  longitudinal_jitter: 0.10
randomization:
  lighting:
    count: [1, 3]
    elevation: [0.3, 1.5]
    intensity: [0.15, 1.0]
    color_saturation: [0.0, 0.5]
    ambient: [0.05, 0.5]
  appearance:
    door: [[0.0, 0.6], [0.0, 0.8], [0.15, 1.0]]
    handle: [[0.0, 1.0], [0.0, 0.6], [0.15, 1.0]]
    frame: [[0.0, 1.0], [0.0, 0.7], [0.1, 0.95]]
    wall: [[0.0, 1.0], [0.0, 0.5], [0.3, 1.0]]
    floor: [[0.0, 1.0], [0.0, 0.6], [0.1, 0.9]]
  door_physics:
    # Every combination still closes and latches from 60 degrees: spring preload at shut
    # (stiffness x 0.15 rad) exceeds the friction, and damping keeps the sweep under 1.3 rad/s.
    mass: [15.0, 35.0]
    hinge_damping: [4.0, 10.0]
    hinge_stiffness: [6.0, 11.0]
    hinge_frictionloss: [0.2, 0.8]
