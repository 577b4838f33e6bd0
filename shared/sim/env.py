"""Gymnasium environment ``doorpass/DoorPass-v0``: open the pull door and drive through.

Importing this module registers the id: ``import doorpass.sim.env`` then
``gymnasium.make("doorpass/DoorPass-v0", ...)``.

Observation: a dict with one (H, W, 3) uint8 image per rendered camera (``head``, ``left_wrist``,
``right_wrist`` unless ``cameras`` names fewer) and ``state`` (20,) float32 in ``STATE_NAMES`` order. Action: (17,) in
``ACTION_NAMES`` order, clamped to ``action_space``. Reward: 1 on the step the base has passed
through the doorway, else 0. The episode terminates on success, on a breaking collision or on an
unstable simulation, and is truncated at the time limit (:func:`doorpass.sim.outcome.episode_ending`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from doorpass.layout import CAMERAS, STATE_NAMES
from doorpass.sim.config import SCENARIOS, SimConfig, load_sim_config
from doorpass.sim.outcome import Ending, episode_ending
from doorpass.sim.scene import Scene, draw_scene
from doorpass.sim.stability import SimulationUnstable
from doorpass.sim.world import DoorWorld

ENV_ID = "doorpass/DoorPass-v0"

if ENV_ID not in gym.registry:  # registered where the environment is defined, once per process
    gym.register(id=ENV_ID, entry_point="doorpass.sim.env:DoorPassEnv")


class DoorPassEnv(gym.Env):
    """The door task in simulation; ``env.unwrapped.world`` is the :class:`DoorWorld` underneath.

    Args:
        preset: sim preset under ``configs/sim`` (``paper``, ``wide``, ``none``, ``closer``).
        scenario: ``nominal``, ``disturbance`` or ``unseen_colors``.
        overrides: ``key.sub=value`` overrides of the preset.
        config: a ready :class:`SimConfig` (then ``preset`` is only its label, ``env.preset``).
        cameras: the cameras rendered into observations (default all three); a state-only
            policy needs none, and each camera left out saves its render every step.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        preset: str = "paper",
        scenario: str = "nominal",
        overrides: tuple[str, ...] | list[str] = (),
        config: SimConfig | None = None,
        render_mode: str | None = None,
        cameras: tuple[str, ...] = CAMERAS,
    ):
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:
            raise ValueError(f"unknown camera {unknown[0]!r} (known: {', '.join(CAMERAS)})")
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {scenario!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.preset = preset
        self.scenario = scenario
        self.config = config if config is not None else load_sim_config(preset, overrides)
        self.render_mode = render_mode
        self.cameras = tuple(cameras)
        self.world = DoorWorld(self.config)
        self.metadata = {**self.metadata, "render_fps": self.config.control.control_hz}
        h, w = self.config.images.height, self.config.images.width
        spaces: dict[str, gym.Space] = {
            camera: gym.spaces.Box(0, 255, (h, w, 3), dtype=np.uint8) for camera in self.cameras
        }
        spaces["state"] = gym.spaces.Box(-np.inf, np.inf, (len(STATE_NAMES),), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(spaces)
        low, high = self.world.action_limits()
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.scene: Scene | None = None
        self._steps = 0
        self._last_obs: dict[str, np.ndarray] | None = None
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Draw the scene of ``seed`` (or one from the env's generator) and start an episode."""
        super().reset(seed=seed)
        scene_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.scene = draw_scene(self.config, scene_seed, self.scenario)
        self.world.reset(self.scene)
        self._steps = 0
        self._done = False
        self._last_obs = self._observe()
        info = self._info(None)
        info["scene"] = self.scene.to_json()
        return self._last_obs, info

    def step(self, action):
        if self._done:
            raise RuntimeError("episode is over: call reset() before step()")
        self.world.apply_action(action)
        try:
            self.world.step()
        except SimulationUnstable as error:
            self._done = True
            info = self._info(Ending.unstable(error))
            info["unstable"] = str(error)
            last_good = {key: value.copy() for key, value in self._last_obs.items()}
            return last_good, 0.0, True, False, info
        self._steps += 1
        ending = episode_ending(self.world, self._steps)
        self._done = ending is not None
        terminated = ending is not None and not ending.truncated
        truncated = ending is not None and ending.truncated
        success = ending is not None and ending.success
        self._last_obs = self._observe()
        return self._last_obs, float(success), terminated, truncated, self._info(ending)

    def render(self):
        """Third-person frame (video size) when ``render_mode="rgb_array"``."""
        if self.render_mode == "rgb_array":
            return self.world.render_overview()
        return None

    def close(self):
        self.world.close()

    def _observe(self) -> dict[str, np.ndarray]:
        obs = {camera: self.world.render(camera) for camera in self.cameras}
        obs["state"] = self.world.state()
        return obs

    def _info(self, ending: Ending | None) -> dict[str, Any]:
        """``ending`` is ``None`` while the episode goes on."""
        return {
            "privileged": self.world.privileged(),
            **self.world.progress.to_json(),
            "success": ending is not None and ending.success,
            "failure": None if ending is None else ending.failure,
            "time": self.world.time,
            "stats": self.world.stats.to_json(),
        }
