"""Fixtures shared by the whole suite: one Ray cluster for the session, empty MLflow databases,
rendering settings; and the order of the test files."""

from __future__ import annotations

import os

# Rendering must be configured before mujoco is imported anywhere in the test process.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")

import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Test files holding a test marked ``slow`` first, the rest after, each group in its own order.

    ``make test`` hands whole files to its two processes in collection order
    (``--dist loadfile --no-loadscope-reorder``): the long files start early, side by side, and
    the short ones fill in after them, so no long file runs alone at the end.
    """
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)


@pytest.fixture(scope="session")
def ray_session():
    """A real local Ray cluster shared by every test that needs one (ray.init costs seconds)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def new_mlflow_db(tmp_path_factory) -> Iterator[Callable[[Path], Path]]:
    """``new_mlflow_db(folder)`` puts an empty MLflow sqlite database at ``folder/mlflow.db`` and
    returns its path.

    A new database gets its tables from all of MLflow's migrations, seconds on this machine's disk,
    so they run once per session, in memory and in another process (MLflow keeps each database it
    opened open), and each test gets a copy on disk: this MLflow's tables and its ``Default``
    experiment (whose artifact folder is the template's; no test logs to it). The test's commands,
    servers and clients then open it as they would any existing database.
    """
    memory = Path("/dev/shm")  # where the migrations' many syncs cost nothing, if this machine has it
    in_memory = memory.is_dir() and os.access(memory, os.W_OK)
    scratch = Path(tempfile.mkdtemp(dir=memory)) if in_memory else tmp_path_factory.mktemp("mlflow-template")
    template = scratch / "mlflow.db"
    make = f"from mlflow import MlflowClient; MlflowClient({f'sqlite:///{template}'!r}).search_experiments()"
    subprocess.run([sys.executable, "-c", make], cwd=scratch, check=True, capture_output=True, timeout=120)

    def new(folder: Path) -> Path:
        return Path(shutil.copyfile(template, folder / "mlflow.db"))

    yield new
    shutil.rmtree(scratch, ignore_errors=True)
