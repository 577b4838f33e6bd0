"""One expert episode in the simulated world, recorded as a :class:`doorpass.data.episode.Episode`.

``run_episode`` is what the collector's Ray workers call: a plain function of its arguments. Each
worker process keeps one :class:`EpisodeRunner` per simulation config and reuses it for every
episode it runs, so the MuJoCo model is compiled and the renderer made once per worker and config,
not once per episode (the renderer's first frame costs about 0.4 s, the compile 15 ms), except
where a scene's door has another shape (``randomization.geometry``): the world then builds the
model of that door. The expert
is made afresh for every episode (about 20 ms), so an episode is the same whichever worker runs it
and whatever ran there before. ``EpisodeRunner`` is also what ``doorpass expert`` uses directly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

# First: the world's modules choose MuJoCo's GL backend before anything imports MuJoCo.
from doorpass.sim.world import DoorWorld  # isort: skip

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.expert.action_noise import ActionNoise, ActionNoiseConfig
from doorpass.expert.config import ExpertConfig
from doorpass.expert.stages import STAGES, DoorExpert
from doorpass.layout import CAMERAS
from doorpass.seeding import scene_seed
from doorpass.sim.config import SimConfig
from doorpass.sim.outcome import Ending, episode_ending
from doorpass.sim.scene import draw_scene
from doorpass.sim.stability import SimulationUnstable

if TYPE_CHECKING:
    from doorpass.sim.video import EpisodeVideo


class EpisodeRunner:
    """A world reused episode after episode (one compiled model, one renderer), and a fresh expert
    for each episode, so an episode depends on its config and seed alone, not on the episodes the
    runner ran before it."""

    def __init__(self, sim_config: SimConfig, expert_config: ExpertConfig | None = None) -> None:
        self.sim_config = sim_config
        self.expert_config = expert_config or ExpertConfig()
        self.world = DoorWorld(sim_config)

    def run(
        self,
        preset: str,
        scenario: str,
        collection_seed: int,
        index: int,
        render: bool = True,
        video: EpisodeVideo | None = None,
        action_noise: ActionNoiseConfig | None = None,
    ) -> Episode:
        """Episode ``index`` of collection ``collection_seed``; ``video`` gets every frame.

        ``render=False`` skips the cameras: images are then (T, 0, 0, 3), fit for the expert's own
        statistics (``doorpass expert``) but not for a store. ``action_noise``: the world executes
        the expert's action plus this noise and the episode records the expert's action
        (:mod:`doorpass.expert.action_noise`).
        """
        world = self.world
        seed = scene_seed(collection_seed, index)
        scene = draw_scene(self.sim_config, seed, scenario)
        world.reset(scene)
        expert = DoorExpert(world, self.expert_config)
        expert.reset()
        noise = None
        if action_noise is not None and action_noise.scale > 0:
            noise = ActionNoise(action_noise, seed, world.control_dt)
        low, high = world.action_limits()
        images: dict[str, list[np.ndarray]] = {c: [] for c in CAMERAS}
        states, actions, privileged, times, stages = [], [], [], [], []
        ending: Ending | None = None
        for step in range(1, world.limit_steps + 1):
            states.append(world.state())
            privileged.append(world.privileged())
            times.append(world.stamp())
            if render:
                for camera in CAMERAS:
                    images[camera].append(world.render(camera))
            if video is not None:
                video.capture(world)
            action = np.clip(expert.act(), low, high)
            stages.append(expert.stage_index)
            actions.append(action.astype(np.float32))
            world.apply_action(action if noise is None else action + noise.sample())
            try:
                world.step()
            except SimulationUnstable as error:
                ending = Ending.unstable(error)
                break
            ending = episode_ending(world, step)
            if ending is not None and not ending.success:  # the episode cannot succeed any more
                break
            if expert.failure is not None or expert.done:  # a success runs on until the expert is clear
                break
        failure = _failure(ending, expert, self.sim_config.episode.time_limit)
        success = failure is None
        steps = len(states)
        height, width = (self.sim_config.images.height, self.sim_config.images.width) if render else (0, 0)
        meta = EpisodeMeta(
            seed=seed,
            index=index,
            collection_seed=collection_seed,
            preset=preset,
            scenario=scenario,
            success=bool(success),
            failure=None if success else failure,
            stage_timeline=list(expert.timeline),
            scene=scene.to_json(),
            stats={
                "steps": steps,
                "seconds": steps * world.control_dt,
                "recoveries": expert.recoveries,
                "recovery_causes": list(expert.recovery_causes),
                "ik_failures": expert.ik_failures,
                "progress": world.progress.to_json(),
                "action_noise_scale": 0.0 if noise is None else noise.episode_scale,
                **world.stats.to_json(),
            },
        )
        return Episode(
            images={
                c: np.stack(images[c]) if render else np.zeros((steps, height, width, 3), np.uint8) for c in CAMERAS
            },
            state=np.asarray(states, dtype=np.float32),
            action=np.asarray(actions, dtype=np.float32),
            privileged=np.asarray(privileged, dtype=np.float32),
            timestamp=np.asarray(times, dtype=np.float64) - times[0],
            stage=np.asarray(stages, dtype=np.int16),
            stage_names=STAGES,
            meta=meta,
        )

    def close(self) -> None:
        self.world.close()


def _failure(ending: Ending | None, expert: DoorExpert, time_limit: float) -> str | None:
    """``"<stage>: <cause>"`` of a failed episode, ``None`` for a success.

    The world's collision or instability comes first, then the expert's own failure; an episode
    that stopped (time limit, or the expert done) without passing failed on the time limit.
    """
    if ending is not None and not ending.success and not ending.truncated:  # collision, unstable
        return f"{expert.stage}: {ending.cause}"
    if expert.failure is not None:
        return expert.failure
    if ending is not None and ending.success:
        return None
    return f"{expert.stage}: time limit of {time_limit:g} s"


_worker_runner: EpisodeRunner | None = None
"""This process's runner, kept for the next episode under the same config."""


def worker_runner(sim_config: SimConfig) -> EpisodeRunner:
    """This process's :class:`EpisodeRunner` for ``sim_config``, built on first use and when the
    config changes (the previous one is closed): one compiled model and renderer per worker."""
    global _worker_runner
    if _worker_runner is None or _worker_runner.sim_config != sim_config:
        if _worker_runner is not None:
            _worker_runner.close()
            _worker_runner = None
        _worker_runner = EpisodeRunner(sim_config)
    return _worker_runner


def run_episode(
    sim_config: SimConfig,
    preset_name: str,
    scenario: str,
    collection_seed: int,
    index: int,
    render: bool = True,
    action_noise: ActionNoiseConfig | None = None,
) -> Episode:
    """Episode ``index`` of collection ``collection_seed`` under ``sim_config`` (preset
    ``preset_name``, kept in the metadata) and ``scenario``; the scene seed is
    :func:`doorpass.seeding.scene_seed` of the two; ``action_noise`` as in :meth:`EpisodeRunner.run`.
    Runs on this process's :func:`worker_runner`. Never raises for an episode that goes wrong: its
    ``meta.failure`` says where and why."""
    runner = worker_runner(sim_config)
    return runner.run(preset_name, scenario, collection_seed, index, render=render, action_noise=action_noise)
