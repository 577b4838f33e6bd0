"""The MuJoCo world: dual-arm mobile robot, damped self-closing pull door, three cameras.

``DoorWorld`` is the simulator (``reset(scene)``, ``apply_action``, ``step``, ``state``,
``privileged``, ``render``); ``draw_scene`` draws a randomized :class:`Scene` from a seed;
``doorpass.sim.env.DoorPassEnv`` is the Gymnasium environment around both and
``doorpass.sim.video.EpisodeVideo`` writes videos.
Model names are in :mod:`doorpass.sim.names`. Rendering defaults to EGL (headless): set
``MUJOCO_GL`` before importing this package to choose otherwise.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from doorpass.sim.config import SCENARIOS, SimConfig, load_sim_config  # noqa: E402
from doorpass.sim.scene import Scene, draw_scene  # noqa: E402
from doorpass.sim.world import DoorWorld, SimulationUnstable  # noqa: E402

__all__ = [
    "SCENARIOS",
    "DoorWorld",
    "Scene",
    "SimConfig",
    "SimulationUnstable",
    "draw_scene",
    "load_sim_config",
]
