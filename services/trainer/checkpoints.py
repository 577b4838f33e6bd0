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
from pathlib import Path

from doorpass.policy.base import Policy
from doorpass.policy.checkpoint import EMA_FILE, load_policy, load_tensors, save_policy
from doorpass.policy.config import PolicyConfig
from doorpass.policy.ema import EMA
from doorpass.policy.lora import LoraSettings, add_lora, lora_settings, merge_lora
from doorpass.policy.normalize import DatasetStats
from doorpass.policy.registry import make_policy
from doorpass.tracking import POLICY_DIR, resolve_policy_source

TRAINING_STATE_DIR = "training_state"
MERGED_DIR = "merged"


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
    source = resolve_policy_source(init_from, tracking_uri, scratch / "init", flag="--init-from")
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
