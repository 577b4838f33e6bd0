"""A chunk predictor over a deployment artifact (:mod:`doorpass.runtime.deployment`), on ONNX Runtime.

It is a :class:`doorpass.runtime.cached.FeatureCachePredictor`: each observation is encoded at
most once, when a window first needs it (each camera's frame through its encoder graph, the state
normalized with the artifact's statistics), and a chunk runs the denoiser graph on the last T_o
steps' features and noise drawn from the caller's generator, exactly as
:meth:`DiffusionPolicy.predict_chunk` draws it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import torch
from torch import Tensor

from doorpass.policy.normalize import Normalizer
from doorpass.runtime.cached import FeatureCachePredictor
from doorpass.runtime.deployment import DeploymentError, DeploymentInfo, deployment_config, read_deployment


class OnnxPredictor(FeatureCachePredictor):
    """ONNX Runtime (CPU) over the graphs of deployment ``directory``.

    Args:
        directory: a deployment artifact folder.
        intra_op_num_threads: threads each graph may use (ONNX Runtime's ``intra_op_num_threads``).
    """

    def __init__(self, directory: str | os.PathLike[str], intra_op_num_threads: int = 1) -> None:
        self.deployment: DeploymentInfo = read_deployment(directory)
        if self.deployment.runtime != "onnxruntime":
            raise DeploymentError(
                f"deployment {directory} is {self.deployment.precision} on PyTorch, not ONNX: "
                "load it with doorpass.runtime.load_predictor"
            )
        c = self.deployment.config
        dims = {"state": c.state_dim, "action": c.action_dim}
        if c.use_privileged:
            dims["privileged"] = c.privileged_dim
        super().__init__(c, Normalizer(self.deployment.stats, dims, c.normalization))
        folder = Path(directory)
        files = set(self.deployment.encoders.values())
        sessions = {name: _session(folder / name, intra_op_num_threads) for name in files}
        self._encoders = {camera: sessions[name] for camera, name in self.deployment.encoders.items()}
        self._denoiser = _session(folder / self.deployment.denoiser, intra_op_num_threads)
        self._check_graphs()

    @property
    def precision(self) -> str:
        """``fp32`` or ``int8``."""
        return self.deployment.precision

    def encode(self, observation: Mapping[str, Any]) -> Tensor:
        parts = [
            torch.from_numpy(self._encoders[camera].run(None, {"frame": _frame(observation["images"][camera])})[0][0])
            for camera in self.config.cameras
        ]
        parts.append(self.normalizer.normalize("state", torch.as_tensor(observation["state"], dtype=torch.float32)))
        if self.config.use_privileged:
            privileged = torch.as_tensor(observation["privileged"], dtype=torch.float32)
            parts.append(self.normalizer.normalize("privileged", privileged))
        return torch.cat(parts)

    def denoise(self, cond: Tensor, noise: Tensor) -> Tensor:
        feeds = {"cond": cond.numpy().astype(np.float32, copy=False), "noise": noise.numpy()}
        return torch.from_numpy(self._denoiser.run(None, feeds)[0])

    def _check_graphs(self) -> None:
        """Refuse graphs whose inputs are not what ``deployment.json`` describes."""
        c, d = self.config, self.deployment
        expected = {"cond": [1, c.n_obs_steps * d.obs_dim], "noise": [1, c.horizon, c.action_dim]}
        _check_inputs(self._denoiser, expected, d.path / d.denoiser)
        for camera, session in self._encoders.items():
            _check_inputs(session, {"frame": [1, 3, *c.image_shape]}, d.path / d.encoders[camera])


def load_onnx_predictor(
    directory: str | os.PathLike[str],
    num_inference_steps: int | None = None,
    device: str | torch.device = "cpu",
    intra_op_num_threads: int = 1,
) -> OnnxPredictor:
    """:class:`OnnxPredictor` of deployment ``directory``, refusing what an artifact cannot do: other
    DDIM steps than it unrolled (``num_inference_steps``) or a device other than the CPU."""
    if torch.device(device).type != "cpu":
        raise DeploymentError(
            f"deployment {directory} runs on the CPU (ONNX Runtime); device '{device}' is not supported"
        )
    deployment_config(directory, num_inference_steps)
    return OnnxPredictor(directory, intra_op_num_threads)


def _frame(image: Any) -> np.ndarray:
    """(3, H, W) uint8 -> (1, 3, H, W) contiguous uint8."""
    return np.ascontiguousarray(np.asarray(image, dtype=np.uint8)[None])


def _session(path: Path, threads: int) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    # ONNX Runtime's pool threads spin after each run by default; between graphs (and beside
    # PyTorch's own threads) that spinning takes the cores the next piece of work needs: a `paper`
    # int8 chunk took 187 ms with it and 118 ms without, on 2 threads (docs/runtime.md)
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as error:  # ONNX Runtime raises its own types for unreadable or invalid graphs
        text = str(error).strip().splitlines()
        raise DeploymentError(f"graph {path} does not load ({text[0] if text else type(error).__name__})") from None


def _check_inputs(session: Any, expected: Mapping[str, list[int]], path: Path) -> None:
    found = {i.name: i.shape for i in session.get_inputs()}
    if sorted(found) != sorted(expected):
        raise DeploymentError(f"graph {path} takes inputs {sorted(found)}; expected {sorted(expected)}")
    for name, shape in expected.items():
        if list(found[name]) != shape:
            raise DeploymentError(f"graph {path}: input '{name}' has shape {found[name]}; expected {shape}")
