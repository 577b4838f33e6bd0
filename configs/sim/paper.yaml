# The paper's setup: the SimConfig defaults (start pose 0.90 +- 0.03 m lateral, +-0.03 m
# longitudinal, yaw +-1.00 rad; lighting and door/handle appearance randomized; 10 Hz control).
