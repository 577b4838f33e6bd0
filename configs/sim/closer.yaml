# Heavy, damped, self-closing doors: an overhead closer of EN 1154 power size 2-4 on a 20-60 kg
# leaf (docs/simulation.md); lighting, appearance and start pose as in the paper's preset.
base: paper
closer:
  kind: en1154
  sizes: [2, 4]
randomization:
  door_physics:
    mass: [20.0, 60.0]
