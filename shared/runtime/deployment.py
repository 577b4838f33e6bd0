"""The deployment artifact: a diffusion policy's inference path, ready to run, plus one JSON file.

A deployment is a directory (``docs/runtime.md``, "Deployment artifacts"). Precisions ``fp32`` and
``int8`` run on ONNX Runtime (the CPU)::

    deployment.json         format, schema_version, precision, runtime, policy (registry name),
                            config (every field), stats (normalizer statistics), obs_dim, files,
                            opset, onnxruntime and doorpass versions, source (run and step, or
                            checkpoint folder), calibration, agreement
    encoder_<camera>.onnx   per camera (one ``encoder_shared.onnx`` for a shared encoder):
                            frame (N, 3, H, W) uint8 -> features (N, d_cam) float32
    denoiser.onnx           conditioning (B, T_o * d_o) + noise (B, T_p, D_a) float32 -> the
                            normalized chunk (B, T_p, D_a): the whole DDIM loop, unrolled

``bf16`` and ``fp16`` run on PyTorch (a CUDA GPU, or a CPU with bfloat16 instructions) through
:class:`doorpass.runtime.CachedTorchPredictor` in that precision, the denoising captured as a CUDA
graph on a GPU::

    deployment.json         as above, without opset and onnxruntime version
    policy/                 the policy checkpoint (safetensors weights, ``policy.json``): the EMA
                            weights with any LoRA merged, in float32; cast when loaded

Everything but the graphs and the weights is JSON; nothing is pickled. :func:`read_deployment`
refuses a folder that is not a complete deployment of this schema version, naming what is wrong.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from doorpass.config import config_from_mapping, config_to_dict
from doorpass.errors import ConfigError, DoorpassError
from doorpass.policy.checkpoint import INFO_FILE as CHECKPOINT_INFO_FILE
from doorpass.policy.config import DiffusionConfig
from doorpass.policy.normalize import FeatureStats, StatsError, stats_from_json, stats_to_json

FORMAT = "doorpass-deployment"
SCHEMA_VERSION = 1
"""Version of the deployment layout; bump it when a file, key, graph input or meaning changes
(a new precision with its own layout is an addition: older readers refuse it by its precision)."""
INFO_FILE = "deployment.json"
DENOISER_FILE = "denoiser.onnx"
CHECKPOINT_FOLDER = "policy"
"""The policy checkpoint folder of a PyTorch-runtime deployment."""
RUNTIMES = {"fp32": "onnxruntime", "int8": "onnxruntime", "bf16": "torch", "fp16": "torch"}
"""Precision -> the runtime its deployment runs on: float32 graphs, or int8 weights and activations
(static QDQ) on ONNX Runtime; bfloat16 or float16 encoders and U-Net on PyTorch."""
PRECISIONS = tuple(RUNTIMES)


class DeploymentError(DoorpassError):
    """A deployment artifact is missing, damaged, of another schema version or asked for what it cannot do."""


@dataclass(frozen=True)
class DeploymentInfo:
    """What ``deployment.json`` says about a deployment artifact."""

    path: Path
    precision: str
    config: DiffusionConfig
    """The exported policy's config; ``num_inference_steps`` is the number of DDIM steps unrolled
    (ONNX) or run (PyTorch)."""
    stats: dict[str, FeatureStats]
    encoders: dict[str, str]
    """ONNX: camera -> its encoder graph's file name (several cameras may share one file); PyTorch: empty."""
    denoiser: str | None
    """ONNX: the denoiser graph's file name; PyTorch: ``None``."""
    checkpoint: str | None
    """PyTorch: the policy checkpoint's folder name (:data:`CHECKPOINT_FOLDER`); ONNX: ``None``."""
    obs_dim: int
    """d_o: features of one observation step (image features, then state, then privileged)."""
    opset: int | None
    onnxruntime_version: str | None
    doorpass_version: str
    source: dict[str, Any]
    """Where the weights came from: ``run_id`` and ``step`` (promotion), else the ``checkpoint`` folder."""
    calibration: dict[str, Any] | None
    """int8 only: the store and windows the activation ranges were calibrated on."""
    agreement: dict[str, Any] | None
    """The artifact's chunks against the float32 PyTorch model's on store windows (same noise), when
    checked: ``windows``, ``max_abs_error`` and ``mean_abs_error`` in normalized action units ([-1, 1])."""

    @property
    def runtime(self) -> str:
        """``onnxruntime`` or ``torch`` (:data:`RUNTIMES`)."""
        return RUNTIMES[self.precision]

    def to_json(self) -> dict[str, Any]:
        if self.runtime == "torch":
            files: dict[str, Any] = {"checkpoint": self.checkpoint}
        else:
            files = {"encoders": dict(self.encoders), "denoiser": self.denoiser}
        return {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "precision": self.precision,
            "runtime": self.runtime,
            "policy": self.config.name,
            "config": config_to_dict(self.config),
            "stats": stats_to_json(self.stats),
            "obs_dim": self.obs_dim,
            "files": files,
            "opset": self.opset,
            "onnxruntime_version": self.onnxruntime_version,
            "doorpass_version": self.doorpass_version,
            "source": dict(self.source),
            "calibration": self.calibration,
            "agreement": self.agreement,
        }


def is_deployment(directory: str | os.PathLike[str]) -> bool:
    """Whether ``directory`` holds a ``deployment.json`` (it may still be damaged)."""
    return (Path(directory) / INFO_FILE).is_file()


def deployment_config(directory: str | os.PathLike[str], num_inference_steps: int | None = None) -> DiffusionConfig:
    """The config deployment ``directory`` runs with; refuses other DDIM steps than it unrolled
    (``num_inference_steps``, ``None`` for its own). Loads no graph."""
    info = read_deployment(directory)
    steps = info.config.num_inference_steps
    if num_inference_steps is not None and num_inference_steps != steps:
        raise DeploymentError(
            f"deployment {directory} unrolls {steps} DDIM steps; it cannot run {num_inference_steps} (export it again)"
        )
    return info.config


def write_deployment_info(info: DeploymentInfo) -> Path:
    """Write ``info`` as ``deployment.json`` in ``info.path``, atomically; returns the file."""
    partial = info.path / f".{INFO_FILE}.partial"
    partial.write_text(json.dumps(info.to_json(), indent=2))
    target = info.path / INFO_FILE
    os.replace(partial, target)
    return target


def read_deployment(directory: str | os.PathLike[str]) -> DeploymentInfo:
    """Parse and check a deployment's ``deployment.json``: format, schema version, precision, config,
    statistics, and that every graph (or the checkpoint) it names is there. Raises
    :class:`DeploymentError`."""
    directory = Path(directory)
    path = directory / INFO_FILE
    if not path.is_file():
        raise DeploymentError(f"{directory} is not a deployment artifact (no {INFO_FILE})")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise DeploymentError(f"{path} is not readable JSON ({error})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise DeploymentError(f"{path} is not a doorpass deployment")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise DeploymentError(
            f"deployment {directory} has schema version {data.get('schema_version')}; "
            f"this doorpass reads version {SCHEMA_VERSION}"
        )
    try:
        if data["policy"] != DiffusionConfig.name:
            raise DeploymentError(f"deployment {directory} holds a '{data['policy']}' policy; only diffusion exports")
        if data["precision"] not in PRECISIONS:
            raise DeploymentError(
                f"deployment {directory} has precision '{data['precision']}' (known: {', '.join(PRECISIONS)})"
            )
        config = config_from_mapping(DiffusionConfig, data["config"], where="deployment config")
        stats = stats_from_json(data["stats"])
        files = data["files"]
        torch_runtime = RUNTIMES[data["precision"]] == "torch"
        encoders = {} if torch_runtime else {str(camera): str(name) for camera, name in files["encoders"].items()}
        info = DeploymentInfo(
            path=directory,
            precision=data["precision"],
            config=config,
            stats=stats,
            encoders=encoders,
            denoiser=None if torch_runtime else str(files["denoiser"]),
            checkpoint=str(files["checkpoint"]) if torch_runtime else None,
            obs_dim=int(data["obs_dim"]),
            opset=None if torch_runtime else int(data["opset"]),
            onnxruntime_version=None if torch_runtime else str(data["onnxruntime_version"]),
            doorpass_version=str(data["doorpass_version"]),
            source=dict(data.get("source") or {}),
            calibration=data.get("calibration"),
            agreement=data.get("agreement"),
        )
    except (ConfigError, StatsError) as error:
        raise DeploymentError(f"deployment {directory}: {error}") from None
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise DeploymentError(f"{path} is malformed ({type(error).__name__}: {error})") from None
    if info.checkpoint is not None:
        folder = directory / info.checkpoint
        if Path(info.checkpoint).name != info.checkpoint or not (folder / CHECKPOINT_INFO_FILE).is_file():
            raise DeploymentError(f"deployment {directory} lacks its policy checkpoint '{info.checkpoint}'")
        return info
    if sorted(encoders) != sorted(config.cameras):
        raise DeploymentError(
            f"deployment {directory} has encoders for [{', '.join(sorted(encoders))}]; "
            f"its policy takes cameras [{', '.join(config.cameras)}]"
        )
    for name in {*encoders.values(), info.denoiser}:
        if Path(name).name != name or not (directory / name).is_file():
            raise DeploymentError(f"deployment {directory} lacks its graph '{name}'")
    return info
