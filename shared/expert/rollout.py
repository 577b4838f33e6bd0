"""One expert episode in the simulated world, recorded as a :class:`doorpass.data.episode.Episode`.

``run_episode`` is what the collector's Ray workers call: a plain function of its arguments that
builds its own world (and renderer) in the calling process. ``EpisodeRunner`` keeps one world and
expert for many episodes (``doorpass expert``), since compiling the model each time is wasted work.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.expert.action_noise import ActionNoise, ActionNoiseConfig
from doorpass.expert.config import ExpertConfig
from doorpass.expert.stages import STAGES, DoorExpert
from doorpass.layout import ARMS, CAMERAS
from doorpass.seeding import scene_seed
from doorpass.sim import names
from doorpass.sim.config import SimConfig
from doorpass.sim.scene import draw_scene
from doorpass.sim.world import DoorWorld, SimulationUnstable

if TYPE_CHECKING:
    from doorpass.sim.video import EpisodeVideo

JOINT_LIMIT_MARGIN = 0.02
"""An arm joint within this of its range end (rad) counts as a joint-limit event for that step."""


class EpisodeRunner:
    """A world and its expert, reused episode after episode."""

    def __init__(self, sim_config: SimConfig, expert_config: ExpertConfig | None = None) -> None:
        self.sim_config = sim_config
        self.world = DoorWorld(sim_config)
        self.expert = DoorExpert(self.world, expert_config or ExpertConfig())
        m = self.world.model
        self._arm_qpos = np.array([m.joint(j).qposadr[0] for a in ARMS for j in names.arm_joints(a)])
        self._arm_range = np.array([m.jnt_range[m.joint(j).id] for a in ARMS for j in names.arm_joints(a)])
        self._unintended = _unintended_contact_table(m)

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
        world, expert = self.world, self.expert
        seed = scene_seed(collection_seed, index)
        scene = draw_scene(self.sim_config, seed, scenario)
        world.reset(scene)
        expert.reset()
        noise = None
        if action_noise is not None and action_noise.scale > 0:
            noise = ActionNoise(action_noise, seed, world.control_dt)
        low, high = world.action_limits()
        limit_steps = int(round(self.sim_config.episode.time_limit / world.control_dt))
        images: dict[str, list[np.ndarray]] = {c: [] for c in CAMERAS}
        states, actions, privileged, times, stages = [], [], [], [], []
        joint_limit_events = collision_events = 0
        failure: str | None = None
        for _ in range(limit_steps):
            states.append(world.state())
            privileged.append(world.privileged())
            times.append(world.time)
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
                failure = f"{expert.stage}: {error}"
                break
            joint_limit_events += int(self._at_joint_limit())
            collision_events += int(self._in_unintended_contact())
            if world.stats.breaking_contact is not None:  # the episode cannot succeed any more
                failure = f"{expert.stage}: breaking collision {world.stats.breaking_contact}"
                break
            if expert.failure is not None or expert.done:
                break
        if failure is None:
            failure = expert.failure
        success = failure is None and world.progress.passed and world.stats.breaking_contact is None
        if failure is None and not success:
            failure = f"{expert.stage}: time limit of {self.sim_config.episode.time_limit:g} s"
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
                "joint_limit_events": joint_limit_events,
                "collision_events": collision_events,
                "recoveries": expert.recoveries,
                "recovery_causes": list(expert.recovery_causes),
                "ik_failures": expert.ik_failures,
                "max_door_angle": world.progress.max_door_angle,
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

    def _at_joint_limit(self) -> bool:
        q = self.world.data.qpos[self._arm_qpos]
        low, high = self._arm_range[:, 0], self._arm_range[:, 1]
        return bool(np.any((q < low + JOINT_LIMIT_MARGIN) | (q > high - JOINT_LIMIT_MARGIN)))

    def _in_unintended_contact(self) -> bool:
        d = self.world.data
        if d.ncon == 0:
            return False
        geoms = d.contact.geom[: d.ncon]
        return bool(np.any(self._unintended[geoms[:, 0], geoms[:, 1]]))


def _unintended_contact_table(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom, ngeom) bool: contacts the expert should never make.

    Robot links and body against the wall, frame, leaf or handle, and arm against arm. Hands
    (palm and fingers) touching the handle or the leaf are the task, and the chassis on the floor
    is driving.
    """
    body_name = lambda g: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) or ""  # noqa: E731
    robot_root = model.body(names.BASE_BODY).id
    robot = np.array([model.body_rootid[model.geom_bodyid[g]] == robot_root for g in range(model.ngeom)])
    hand_bodies = {b for a in ARMS for b in (names.gripper_body(a), *names.finger_bodies(a))}
    hand = np.array([body_name(g) in hand_bodies for g in range(model.ngeom)])
    world_parts = {names.WALL_BODY, names.DOOR_BODY, names.HANDLE_BODY}
    obstacle = np.array([body_name(g) in world_parts for g in range(model.ngeom)])
    arm_of = np.array([next((a for a in ARMS if body_name(g).startswith(f"{a}_")), "") for g in range(model.ngeom)])
    table = robot[:, None] & ~hand[:, None] & obstacle[None, :]
    table |= (arm_of[:, None] != "") & (arm_of[None, :] != "") & (arm_of[:, None] != arm_of[None, :])
    return table | table.T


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
    Never raises for an episode that goes wrong: its ``meta.failure`` says where and why."""
    runner = EpisodeRunner(sim_config)
    try:
        return runner.run(preset_name, scenario, collection_seed, index, render=render, action_noise=action_noise)
    finally:
        runner.close()
