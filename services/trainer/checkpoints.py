"""The trainer's checkpoint folders and where a run's starting weights come from.

A checkpoint artifact ``checkpoints/step_<N>/`` of a run holds:

* ``policy/``: the policy checkpoint (:mod:`doorpass.policy.checkpoint`: raw and EMA weights,
  config, normalizer statistics; LoRA adapters when fine-tuning), loadable without the trainer;
* ``training_state/``: optimizer, scheduler, RNG and counters for resuming (:mod:`.state`);
* ``merged/`` (last step of a LoRA run only): the EMA policy with its adapters folded in, a plain
  checkpoint for export and quantization.

``--init-from`` takes a local checkpoint folder, an MLflow run id (its newest checkpoint), or a
``runs:/``, ``models:/`` or ``mlflow-artifacts:/`` URI of a folder holding one.
"""

from __future__ import annotations

import copy
import re
import shutil
from pathlib import Path

from doorpass.errors import DoorpassError
from doorpass.policy.base import Policy
from doorpass.policy.checkpoint import EMA_FILE, INFO_FILE, load_policy, load_tensors, save_policy
from doorpass.policy.config import PolicyConfig
from doorpass.policy.ema import EMA
from doorpass.policy.lora import LoraSettings, add_lora, lora_settings, merge_lora
from doorpass.policy.normalize import DatasetStats
from doorpass.policy.registry import make_policy
from doorpass.services.trainer import tracking

POLICY_DIR = "policy"
TRAINING_STATE_DIR = "training_state"
MERGED_DIR = "merged"
_RUN_ID = re.compile(r"^[0-9a-f]{32}$")


class InitSourceError(DoorpassError):
    """``--init-from`` names nothing that holds a policy checkpoint."""


def starting_policy(
    policy_config: PolicyConfig,
    stats: DatasetStats,
    init_from: str | None,
    lora_rank: int | None,
    tracking_uri: str,
    scratch: Path,
) -> Policy:
    """A fresh policy, or the EMA weights of ``init_from`` (refused if its architecture differs
    from ``policy_config``), with rank-``lora_rank`` adapters added and the rest frozen."""
    if init_from is None:
        return make_policy(policy_config, stats)
    source = resolve_init_source(init_from, tracking_uri, scratch / "init")
    policy = load_policy(source, expect=policy_config, weights="ema")
    if lora_rank is not None:
        add_lora(policy, LoraSettings(rank=lora_rank))
    return policy.train()


def resumed_policy(folder: Path, policy_config: PolicyConfig) -> tuple[Policy, dict | None, int]:
    """The raw weights of a checkpoint's ``policy/`` (adapters included) and its EMA weights and step."""
    policy = load_policy(folder / POLICY_DIR, expect=policy_config, weights="model").train()
    ema_file = folder / POLICY_DIR / EMA_FILE
    if not ema_file.is_file():
        return policy, None, 0
    weights, metadata = load_tensors(ema_file)
    return policy, weights, int(metadata.get("ema_step", 0))


def write_policy(folder: Path, policy: Policy, ema: EMA | None, preset: str, extra: dict, final: bool) -> None:
    """``policy/`` (and ``merged/`` at the last step of a LoRA run) of a checkpoint folder."""
    save_policy(folder / POLICY_DIR, policy, ema, preset=preset, extra=extra)
    if final and lora_settings(policy) is not None:
        merged = merge_lora(copy.deepcopy(ema.model if ema is not None else policy)).eval()
        save_policy(folder / MERGED_DIR, merged, preset=preset, extra={**extra, "merged_lora": True})


def resolve_init_source(source: str, tracking_uri: str, scratch: Path) -> Path:
    """The local folder of the policy checkpoint ``source`` names (downloaded into ``scratch``)."""
    local = Path(source).expanduser()
    if local.is_dir():
        return _checkpoint_in(local, source)
    shutil.rmtree(scratch, ignore_errors=True)
    if source.startswith("runs:/") and _RUN_ID.match(source.removeprefix("runs:/").strip("/")):
        source = source.removeprefix("runs:/").strip("/")
    if _RUN_ID.match(source):
        run = _run(tracking_uri, source)
        last = run.data.tags.get(tracking.LAST_CHECKPOINT_TAG)
        if last is None:
            raise InitSourceError(f"--init-from {source}: the run has no checkpoint yet")
        folder = tracking.download_checkpoint(tracking_uri, source, f"{last}/{POLICY_DIR}", scratch)
        return _checkpoint_in(folder, source)
    if source.startswith(("runs:/", "models:/", "mlflow-artifacts:/")):
        import mlflow.artifacts

        scratch.mkdir(parents=True, exist_ok=True)
        try:
            folder = mlflow.artifacts.download_artifacts(
                artifact_uri=source, dst_path=str(scratch), tracking_uri=tracking_uri, registry_uri=tracking_uri
            )
        except Exception as error:  # MLflow raises several types for unknown runs, models, paths
            raise InitSourceError(f"--init-from {source}: cannot download it ({tracking.first_line(error)})") from None
        return _checkpoint_in(Path(folder), source)
    raise InitSourceError(
        f"--init-from {source}: not a checkpoint folder, an MLflow run id, or a runs:/ or models:/ URI"
    )


def _checkpoint_in(folder: Path, source: str) -> Path:
    """``folder`` if it is a policy checkpoint, else the single one inside it (``policy/`` preferred)."""
    if (folder / INFO_FILE).is_file():
        return folder
    if (folder / POLICY_DIR / INFO_FILE).is_file():
        return folder / POLICY_DIR
    found = sorted(p.parent for p in folder.rglob(INFO_FILE))
    if len(found) == 1:
        return found[0]
    if not found:
        raise InitSourceError(f"--init-from {source}: holds no policy checkpoint ({INFO_FILE})")
    raise InitSourceError(f"--init-from {source}: holds {len(found)} policy checkpoints; name one of them")


def _run(tracking_uri: str, run_id: str):
    try:
        return tracking.client(tracking_uri).get_run(run_id)
    except Exception as error:
        raise InitSourceError(f"--init-from {run_id}: no such MLflow run ({tracking.first_line(error)})") from None

