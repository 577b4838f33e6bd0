"""The MuJoCo world: dual-arm mobile robot, damped self-closing pull door, three cameras.

``DoorWorld`` is the simulator (``reset(scene)``, ``apply_action``, ``step``, ``state``,
``privileged``, ``render``); ``draw_scene`` draws a randomized :class:`Scene` from a seed;
``doorpass.sim.env.DoorPassEnv`` is the Gymnasium environment around both (importing
``doorpass.sim.env`` registers ``doorpass/DoorPass-v0``) and ``doorpass.sim.video.EpisodeVideo``
writes videos. Model names are in :mod:`doorpass.sim.names`.

Importing this package loads nothing heavy: MuJoCo (and its GL backend, offscreen EGL unless
``MUJOCO_GL`` says otherwise, :mod:`doorpass.sim.rendering`) comes with the first use of the world.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SCENARIOS": "doorpass.sim.config",
    "SimConfig": "doorpass.sim.config",
    "load_sim_config": "doorpass.sim.config",
    "Scene": "doorpass.sim.scene",
    "draw_scene": "doorpass.sim.scene",
    "DoorWorld": "doorpass.sim.world",
    "SimulationUnstable": "doorpass.sim.stability",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    # Resolved on first access, so `import doorpass.sim.config` does not import MuJoCo.
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'doorpass.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
