"""The Ray actor that runs evaluation episodes on whichever node Ray places it.

Each worker gets the checkpoint's files as bytes (through Ray's object store, so nodes need no
shared filesystem or MLflow access), loads the policy's predictor once, builds its own
environment and renderer in its own process (a renderer made before a fork deadlocks), and then
runs the episodes it is handed one at a time, one CPU thread each.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import ray

from doorpass.cluster import ROLLOUT_WORKER_ENV

CheckpointFiles = dict[str, bytes]
"""A policy checkpoint folder as {relative path: file contents}."""


def read_checkpoint_files(folder: Path) -> CheckpointFiles:
    """The files of checkpoint ``folder`` (``policy.json``, safetensors), for shipping to workers."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@ray.remote(num_cpus=1, runtime_env={"env_vars": ROLLOUT_WORKER_ENV})
class EvaluationWorker:
    """One policy and one environment; :meth:`run` plays one episode.

    Args:
        checkpoint: the checkpoint folder's files (:func:`read_checkpoint_files`).
        sim_config: the :class:`doorpass.sim.config.SimConfig` to evaluate in.
        preset: its name (a label).
        scenario: ``nominal``, ``disturbance`` or ``unseen_colors``.
        num_inference_steps: DDIM steps instead of the checkpoint's (``None`` keeps them).
    """

    def __init__(
        self,
        checkpoint: CheckpointFiles,
        sim_config: Any,
        preset: str,
        scenario: str,
        num_inference_steps: int | None,
    ) -> None:
        import torch

        from doorpass.runtime import PolicyAdapter, load_predictor
        from doorpass.sim.env import DoorPassEnv

        torch.set_num_threads(1)
        self._folder = tempfile.TemporaryDirectory(prefix="doorpass-eval-")
        root = Path(self._folder.name)
        for name, data in checkpoint.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(data)
        predictor = load_predictor(root, num_inference_steps)
        self.env = DoorPassEnv(preset, scenario, config=sim_config, cameras=tuple(predictor.config.cameras))
        low, high = self.env.action_space.low, self.env.action_space.high
        self.adapter = PolicyAdapter(predictor, low, high)

    def run(self, evaluation_seed: int, index: int, video: bool) -> tuple[dict[str, Any], bytes | None]:
        """Episode ``index`` of evaluation ``evaluation_seed``: its outcome (JSON-ready) and, when
        ``video``, the mp4 of the three cameras and the third-person view."""
        from doorpass.services.evaluator.episodes import run_policy_episode

        if not video:
            return run_policy_episode(self.env, self.adapter, evaluation_seed, index).to_json(), None
        from doorpass.sim.video import EpisodeVideo

        path = Path(self._folder.name) / f"episode_{index}.mp4"
        with EpisodeVideo(path, fps=self.env.config.control.control_hz) as recording:
            outcome = run_policy_episode(self.env, self.adapter, evaluation_seed, index, recording)
        data = path.read_bytes()
        path.unlink()
        return outcome.to_json(), data

    def close(self) -> None:
        self.env.close()
        self._folder.cleanup()
