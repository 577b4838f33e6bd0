"""The Ray task that runs one expert rollout on whichever node Ray picks.

The task's rollout builds its simulator and renderer inside the worker process (a renderer made
before a fork deadlocks), so nothing but the config and two integers travels to it. Ray keeps its
worker processes between tasks, and :func:`doorpass.expert.rollout.run_episode` keeps its world
there, so each worker compiles the model and makes its renderer once per simulation config, not
once per episode (``bench/bench_rollout_compile.py``). It packs the finished
episode (compresses it into the files of its zarr group) where it was made, and that travels back
through Ray's object store to the single writer: workers need no access to the store's filesystem,
and the writer only writes files.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from typing import Any

import ray

from doorpass.cluster import ROLLOUT_WORKER_ENV
from doorpass.data.episode import Episode
from doorpass.data.episode_io import PackedEpisode, pack_episode

Rollout = Callable[..., Episode]
"""``rollout(sim_config, preset_name, scenario, collection_seed, index, render=True) -> Episode``,
the signature of :func:`doorpass.expert.rollout.run_episode`."""

TASK_RETRIES = 3
"""Times Ray reruns a rollout whose worker process or node died before it returned."""


@ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False, runtime_env={"env_vars": ROLLOUT_WORKER_ENV})
def rollout_task(
    rollout: Rollout, sim_config: Any, preset: str, scenario: str, collection_seed: int, index: int
) -> tuple[PackedEpisode, dict[str, Any]]:
    """Episode ``index`` of collection ``collection_seed``, packed, and where it was made.

    The ``collection`` record (JSON-ready, also stored with the episode): Ray node id, host,
    worker process id and rollout seconds.
    """
    started = time.perf_counter()
    episode = rollout(sim_config, preset, scenario, collection_seed, index, render=True)
    context = ray.get_runtime_context()
    collection = {
        "node_id": context.get_node_id(),
        "host": socket.gethostname(),
        "worker_pid": os.getpid(),
        "rollout_seconds": time.perf_counter() - started,
    }
    return pack_episode(episode, collection), collection
