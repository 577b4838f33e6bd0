"""Fixtures shared by the whole suite: one Ray cluster for the session, rendering settings."""

from __future__ import annotations

import os

# Rendering must be configured before mujoco is imported anywhere in the test process.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import pytest


@pytest.fixture(scope="session")
def ray_session():
    """A real local Ray cluster shared by every test that needs one (ray.init costs seconds)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
