# Doors of many shapes: leaf width 0.80-1.00 m, lever height 0.95-1.10 m, lever length 0.11-0.15 m,
# wall depth 0.10-0.20 m, hinged on either side (docs/simulation.md); otherwise the paper's preset.
base: paper
randomization:
  geometry:
    enabled: true
