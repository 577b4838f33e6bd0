"""Policy checkpoints: safetensors for tensors, JSON for everything else; no pickle anywhere.

A checkpoint is a directory::

    policy.json         format, schema_version, doorpass_version, policy (registry name), preset,
                        config (every field), stats (normalizer statistics), lora (or null), files
    model.safetensors   the trained weights (normalizer buffers included)
    ema.safetensors     the EMA weights, when training kept an EMA

It loads with :func:`load_policy` alone: no trainer, no optimizer, no pickle.
:func:`save_tensors` / :func:`load_tensors` store any named tensors with JSON metadata (the
trainer's optimizer state goes through :func:`save_optimizer` / :func:`load_optimizer`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file
from torch import Tensor

import doorpass
from doorpass.config import config_from_mapping, config_to_dict
from doorpass.errors import ConfigError, DoorpassError
from doorpass.policy.base import Policy
from doorpass.policy.config import PolicyConfig
from doorpass.policy.ema import EMA
from doorpass.policy.normalize import FeatureStats, StatsError, stats_from_json, stats_to_json
from doorpass.policy.registry import config_class, policy_class

FORMAT = "doorpass-policy"
SCHEMA_VERSION = 1
"""Version of the checkpoint layout; bump it when a file, key or meaning changes."""
INFO_FILE = "policy.json"
MODEL_FILE = "model.safetensors"
EMA_FILE = "ema.safetensors"
_METADATA_KEY = "doorpass"


class CheckpointError(DoorpassError):
    """A checkpoint is missing, damaged or of another schema version."""


class CheckpointMismatchError(CheckpointError):
    """A checkpoint holds another policy or preset than the one asked for."""


@dataclass(frozen=True)
class CheckpointInfo:
    """What ``policy.json`` says about a checkpoint."""

    path: Path
    policy: str
    config: PolicyConfig
    stats: dict[str, FeatureStats]
    preset: str | None
    lora: dict[str, Any] | None
    has_ema: bool
    doorpass_version: str
    extra: dict[str, Any]


def save_tensors(path: str | os.PathLike[str], tensors: Mapping[str, Tensor], metadata: Mapping[str, Any]) -> None:
    """Write ``tensors`` and JSON-ready ``metadata`` to one safetensors file, atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    plain = {name: t.detach().to("cpu").contiguous() for name, t in tensors.items()}
    save_file(plain, str(partial), metadata={_METADATA_KEY: json.dumps(metadata)})
    os.replace(partial, path)


def load_tensors(path: str | os.PathLike[str]) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """The tensors and metadata :func:`save_tensors` wrote (on the CPU)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as file:
            raw = (file.metadata() or {}).get(_METADATA_KEY, "{}")
            tensors = {name: file.get_tensor(name) for name in file.keys()}
        return tensors, json.loads(raw)
    except (SafetensorError, OSError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path} is not a readable safetensors file ({error})") from None


def save_policy(
    directory: str | os.PathLike[str],
    policy: Policy,
    ema: EMA | None = None,
    preset: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``policy`` (and ``ema``'s weights) as a checkpoint directory; ``policy.json`` last, so a
    directory without it is incomplete. ``extra``: JSON-ready facts to keep (step, run id)."""
    from doorpass.policy.lora import lora_settings

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    save_tensors(directory / MODEL_FILE, policy.state_dict(), {"weights": "model"})
    if ema is not None:
        save_tensors(directory / EMA_FILE, ema.model.state_dict(), {"weights": "ema", "ema_step": ema.step})
    settings = lora_settings(policy)
    info = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "doorpass_version": doorpass.__version__,
        "policy": policy.name,
        "preset": preset,
        "config": config_to_dict(policy.config),
        "stats": stats_to_json(policy.stats),
        "lora": settings.to_json() if settings is not None else None,
        "files": {"model": MODEL_FILE, "ema": EMA_FILE if ema is not None else None},
        "extra": dict(extra or {}),
    }
    partial = directory / f".{INFO_FILE}.partial"
    partial.write_text(json.dumps(info, indent=2))
    os.replace(partial, directory / INFO_FILE)
    return directory


def read_policy_info(directory: str | os.PathLike[str]) -> CheckpointInfo:
    """Parse a checkpoint's ``policy.json``; refuses other formats and schema versions."""
    directory = Path(directory)
    path = directory / INFO_FILE
    if not path.is_file():
        raise CheckpointError(f"{directory} is not a policy checkpoint (no {INFO_FILE})")
    try:
        info = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path} is not readable JSON ({error})") from None
    if not isinstance(info, dict) or info.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a doorpass policy checkpoint")
    if info.get("schema_version") != SCHEMA_VERSION:
        raise CheckpointError(
            f"checkpoint {directory} has schema version {info.get('schema_version')}; "
            f"this doorpass reads version {SCHEMA_VERSION}"
        )
    try:
        config = config_from_mapping(config_class(info["policy"]), info["config"], where="policy")
        stats = stats_from_json(info["stats"])
    except (ConfigError, StatsError, KeyError) as error:
        raise CheckpointError(f"checkpoint {directory}: {error}") from None
    return CheckpointInfo(
        path=directory,
        policy=info["policy"],
        config=config,
        stats=stats,
        preset=info.get("preset"),
        lora=info.get("lora"),
        has_ema=bool(info.get("files", {}).get("ema")),
        doorpass_version=str(info.get("doorpass_version")),
        extra=dict(info.get("extra") or {}),
    )


def load_policy(
    directory: str | os.PathLike[str],
    expect: PolicyConfig | None = None,
    weights: Literal["ema", "model"] = "ema",
    device: str | torch.device = "cpu",
) -> Policy:
    """The policy of a checkpoint, in eval mode on ``device``.

    ``expect``: the config the caller wants; a checkpoint of another policy or architecture raises
    :class:`CheckpointMismatchError` naming the first difference (inference-only fields such as
    ``num_inference_steps`` may differ and then take ``expect``'s value). ``weights``: the EMA
    weights when the checkpoint has them (else the trained ones), or the trained ones.
    """
    info = read_policy_info(directory)
    config = info.config
    if expect is not None:
        check_compatible(info, expect)
        config = expect
    policy = policy_class(info.policy)(config, info.stats)
    if info.lora is not None:
        from doorpass.policy.lora import LoraSettings, add_lora

        add_lora(policy, LoraSettings.from_json(info.lora))
    file = EMA_FILE if weights == "ema" and info.has_ema else MODEL_FILE
    tensors, _ = load_tensors(info.path / file)
    try:
        policy.load_state_dict(tensors, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[1].strip() if "\n" in str(error) else str(error)
        raise CheckpointMismatchError(f"checkpoint {info.path}: weights do not fit its config ({first})") from None
    return policy.to(device).eval()


def check_compatible(info: CheckpointInfo, expect: PolicyConfig) -> None:
    """Raise :class:`CheckpointMismatchError` unless the checkpoint's weights fit ``expect``."""
    where = f"checkpoint {info.path}" + (f" (preset '{info.preset}')" if info.preset else "")
    if info.policy != expect.name:
        raise CheckpointMismatchError(f"{where} holds a '{info.policy}' policy, not '{expect.name}'")
    difference = _first_difference(info.config.architecture(), expect.architecture())
    if difference is not None:
        key, theirs, ours = difference
        raise CheckpointMismatchError(f"{where} was trained with {key} = {theirs!r}; the config asks for {ours!r}")


def save_optimizer(path: str | os.PathLike[str], optimizer: torch.optim.Optimizer) -> None:
    """An optimizer's state as safetensors (per-parameter tensors: AdamW's moments) plus JSON
    (param groups, per-parameter scalars)."""
    state = optimizer.state_dict()
    tensors: dict[str, Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for index, values in state["state"].items():
        for name, value in values.items():
            if isinstance(value, Tensor):
                tensors[f"{index}/{name}"] = value
            else:
                scalars.setdefault(str(index), {})[name] = value
    save_tensors(path, tensors, {"param_groups": state["param_groups"], "scalars": scalars})


def load_optimizer(path: str | os.PathLike[str], optimizer: torch.optim.Optimizer) -> None:
    """Restore what :func:`save_optimizer` wrote into ``optimizer``."""
    tensors, metadata = load_tensors(path)
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        index, name = key.split("/", 1)
        state.setdefault(int(index), {})[name] = value
    for index, values in metadata.get("scalars", {}).items():
        state.setdefault(int(index), {}).update(values)
    try:
        optimizer.load_state_dict({"state": state, "param_groups": metadata["param_groups"]})
    except (KeyError, ValueError) as error:
        raise CheckpointMismatchError(f"optimizer state {path} does not fit this optimizer ({error})") from None


def _first_difference(theirs: Any, ours: Any, key: str = "") -> tuple[str, Any, Any] | None:
    if isinstance(theirs, dict) and isinstance(ours, dict):
        for name in sorted(set(theirs) | set(ours)):
            found = _first_difference(theirs.get(name), ours.get(name), f"{key}.{name}" if key else name)
            if found is not None:
                return found
        return None
    return None if theirs == ours else (key, theirs, ours)
