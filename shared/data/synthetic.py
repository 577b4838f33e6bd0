"""Synthetic episodes for testing and benchmarking the store and its readers without the simulator.

The arrays have the real shapes and dtypes and are drawn from the scene seed alone, like the
expert's; the images are flat-shaded like renders (wall, floor, a door whose colour comes from the
seed, sliding as the step advances), so they compress roughly as rendered frames do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.layout import ACTION_NAMES, CAMERAS, PRIVILEGED_NAMES, STATE_NAMES
from doorpass.seeding import scene_seed
from doorpass.sim.stats import StageProgress, WorldStats

STAGE_NAMES: tuple[str, ...] = ("approach", "grasp", "pull", "pass")
CONTROL_DT = 0.1
"""Seconds per step: the paper's 10 Hz control rate."""


def synthetic_episode(
    collection_seed: int,
    index: int,
    steps: int = 24,
    image_size: tuple[int, int] = (180, 240),
    success: bool = True,
    preset: str = "paper",
) -> Episode:
    """Episode ``index`` of collection ``collection_seed`` with ``steps`` steps of (H, W) = ``image_size``."""
    seed = scene_seed(collection_seed, index)
    rng = np.random.default_rng(seed)
    height, width = image_size
    door_colour = rng.integers(40, 220, size=3, dtype=np.uint8)
    images = {}
    for number, camera in enumerate(CAMERAS):
        frames = np.empty((steps, height, width, 3), dtype=np.uint8)
        frames[:, : height // 2] = (150 + 10 * number, 150, 140)  # wall
        frames[:, height // 2 :] = (90, 80, 70 + 10 * number)  # floor
        for t in range(steps):
            left = (t * width) // (2 * steps)
            frames[t, height // 6 : height - height // 6, left : left + width // 3] = door_colour
        images[camera] = frames
    phase = np.linspace(0.0, 1.0, steps, dtype=np.float32)[:, None]
    stage = np.minimum((phase[:, 0] * len(STAGE_NAMES)).astype(np.int16), len(STAGE_NAMES) - 1)
    first_steps = [int(np.argmax(stage == s)) for s in range(len(STAGE_NAMES)) if np.any(stage == s)]
    meta = EpisodeMeta(
        seed=seed,
        index=index,
        collection_seed=collection_seed,
        preset=preset,
        scenario="nominal",
        success=success,
        failure=None if success else "pull: handle slipped",
        stage_timeline=[(STAGE_NAMES[int(stage[t])], t) for t in first_steps],
        scene={"door_rgb": door_colour.tolist(), "synthetic": True},
        stats=_stats(steps, success, max_door_angle=float(rng.uniform(1.2, 1.7))),
    )
    return Episode(
        images=images,
        state=_smooth(rng, phase, len(STATE_NAMES)),
        action=_smooth(rng, phase, len(ACTION_NAMES)),
        privileged=_smooth(rng, phase, len(PRIVILEGED_NAMES)),
        timestamp=np.arange(steps, dtype=np.float64) * CONTROL_DT,
        stage=stage,
        stage_names=STAGE_NAMES,
        meta=meta,
    )


def _stats(steps: int, success: bool, max_door_angle: float) -> dict[str, Any]:
    """Statistics under the names a recorded episode uses (:mod:`doorpass.sim.stats`), one step per ``CONTROL_DT``."""
    progress = StageProgress(handle_turned=True, unlatched=True, passed=success)
    return {
        "steps": steps,
        "seconds": steps * CONTROL_DT,
        "progress": progress.to_json(),
        **WorldStats(steps=steps, max_door_angle=max_door_angle).to_json(),
    }


def _smooth(rng: np.random.Generator, phase: np.ndarray, size: int) -> np.ndarray:
    """(T, size) float32 sinusoids with seed-drawn amplitudes and phases."""
    amplitude = rng.uniform(0.1, 1.0, size=size).astype(np.float32)
    offset = rng.uniform(0.0, 2 * np.pi, size=size).astype(np.float32)
    return (amplitude * np.sin(2 * np.pi * phase + offset)).astype(np.float32)


def synthetic_rollout(
    sim_config: Any, preset_name: str, scenario: str, collection_seed: int, index: int, render: bool = True
) -> Episode:
    """A stand-in for :func:`doorpass.expert.rollout.run_episode` (same signature) for collector tests.

    Every fourth episode (index 3, 7, ...) fails. Images take the size of ``sim_config.images``.
    """
    episode = synthetic_episode(
        collection_seed,
        index,
        image_size=(sim_config.images.height, sim_config.images.width),
        success=index % 4 != 3,
        preset=preset_name,
    )
    episode.meta.scenario = scenario
    return episode
