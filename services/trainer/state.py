"""What a resumed run needs beyond the policy checkpoint (which holds the raw and EMA weights).

A ``training_state/`` folder beside the checkpoint's ``policy/`` holds, with no pickle:

* ``optimizer.safetensors``: AdamW's moments and step counts (:func:`doorpass.policy.checkpoint.save_optimizer`);
* ``trainer.safetensors``: torch's RNG states as tensors, and as JSON metadata the step, the run
  identity, the scheduler's counters, NumPy's and Python's RNG states (the EMA's update count is
  in the policy checkpoint's ``ema.safetensors``).
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from doorpass.errors import DoorpassError
from doorpass.policy.checkpoint import CheckpointError, load_optimizer, load_tensors, save_optimizer, save_tensors

STATE_VERSION = 1
OPTIMIZER_FILE = "optimizer.safetensors"
TRAINER_FILE = "trainer.safetensors"


class ResumeError(DoorpassError):
    """A saved training state cannot be read or belongs to another run."""


@dataclass
class TrainingState:
    """The counters of a run at the end of optimizer step ``step`` (weights live in the checkpoint)."""

    step: int
    identity: str
    scheduler: dict[str, Any]


def save_state(folder: Path, state: TrainingState, optimizer: torch.optim.Optimizer) -> None:
    """Write the optimizer, ``state`` and this process's RNG states into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    save_optimizer(folder / OPTIMIZER_FILE, optimizer)
    tensors = {"rng/torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        tensors.update({f"rng/cuda/{i}": s for i, s in enumerate(torch.cuda.get_rng_state_all())})
    _, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    metadata = {
        "version": STATE_VERSION,
        "step": state.step,
        "identity": state.identity,
        "scheduler": {k: v for k, v in state.scheduler.items() if k != "lr_lambdas"},
        "numpy_rng": {"keys": keys.tolist(), "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)},
        "python_rng": {"version": version, "internal": list(internal), "gauss": gauss},
    }
    save_tensors(folder / TRAINER_FILE, tensors, metadata)


def load_state(folder: Path, identity: str, optimizer: torch.optim.Optimizer) -> TrainingState:
    """Restore ``optimizer`` and the RNG states from ``folder``; returns the counters.

    Refuses a state of another version or saved by a run of another identity.
    """
    try:
        tensors, metadata = load_tensors(folder / TRAINER_FILE)
    except CheckpointError as error:
        raise ResumeError(f"training state cannot be read: {error}") from None
    if metadata.get("version") != STATE_VERSION:
        raise ResumeError(f"training state in {folder} has version {metadata.get('version')}, not {STATE_VERSION}")
    if metadata.get("identity") != identity:
        raise ResumeError(
            f"training state in {folder} belongs to run identity {metadata.get('identity')}, not {identity}"
        )
    load_optimizer(folder / OPTIMIZER_FILE, optimizer)
    torch.set_rng_state(tensors["rng/torch"])
    cuda = [tensors[k] for k in sorted(tensors) if k.startswith("rng/cuda/")]
    if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda)
    n = metadata["numpy_rng"]
    np.random.set_state(("MT19937", np.asarray(n["keys"], dtype=np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    p = metadata["python_rng"]
    random.setstate((p["version"], tuple(p["internal"]), p["gauss"]))
    return TrainingState(
        step=int(metadata["step"]),
        identity=identity,
        scheduler=dict(metadata["scheduler"], lr_lambdas=[None]),
    )
