"""Chunk predictors that encode every observation at most once and keep its features.

A diffusion policy conditions each chunk on the last T_o observation steps. The plain model
(:class:`doorpass.runtime.TorchPredictor`) encodes the whole window for every chunk, so a frame
that several chunks' windows hold (chunks closer together than T_o steps) is encoded again for
each. :class:`FeatureCachePredictor` keeps each observed step with its (d_o,) feature vector
(per-camera image features, then the normalized state and privileged state), computed the first
time a window needs it and never again; a step no window holds (chunks T_a > T_o steps apart skip
some) is never encoded. :meth:`~FeatureCachePredictor.prepare` encodes the steps the next window
will hold as soon as they arrive, so the chunk then waits only for its newest frame and the
denoising. A chunk concatenates the window's features and denoises.

A backend supplies the two model pieces (:meth:`~FeatureCachePredictor.encode` and
:meth:`~FeatureCachePredictor.denoise`); :class:`CachedTorchPredictor` runs them with the policy's
own modules and computes the FiLM conditioning of the U-Net's blocks in two exact halves: the step
half once per DDIM step at load time, the observation half once per chunk. It computes in float32,
bfloat16 or float16 (:data:`TORCH_PRECISIONS`) and, on a CUDA device, replays a chunk's whole
denoising (the observation half and every DDIM step) as one captured CUDA graph.
"""

from __future__ import annotations

import contextlib
from abc import abstractmethod
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from doorpass.errors import ConfigError, DoorpassError
from doorpass.policy.base import unnormalize_action
from doorpass.policy.config import DiffusionConfig
from doorpass.policy.diffusion import DiffusionPolicy
from doorpass.policy.normalize import Normalizer
from doorpass.runtime.predictor import ChunkPredictor, NoObservationError, require_eval

TORCH_PRECISIONS = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}
"""What :class:`CachedTorchPredictor` computes the image encoders and the U-Net in: name -> dtype.
The normalization, the FiLM step halves (computed in float32 at load time, then added to the
observation half) and the DDIM arithmetic between the U-Net's calls stay float32."""


class PolicyKindError(DoorpassError):
    """A predictor was handed a kind of policy it does not run."""


@dataclass
class _Step:
    """One observed control step and, once a window needed it, its (d_o,) features."""

    observation: Mapping[str, Any]
    features: Tensor | None = None


class FeatureCachePredictor(ChunkPredictor):
    """A diffusion chunk predictor over cached per-step features; backends implement the model.

    Args:
        config: the policy's config (T_o, T_p, D_a, ``relative_positions``).
        normalizer: the policy's normalizer; unnormalizes the denoised chunk (on the device
            :meth:`denoise` returns it on).
    """

    def __init__(self, config: DiffusionConfig, normalizer: Normalizer) -> None:
        self.config = config
        self.normalizer = normalizer
        self._window: deque[_Step] = deque(maxlen=config.n_obs_steps)
        """The last T_o steps, oldest first; at an episode's start one step fills every slot."""

    @abstractmethod
    def encode(self, observation: Mapping[str, Any]) -> Tensor:
        """One observation (as :meth:`observe` takes it) -> its step's (d_o,) float32 features:
        per-camera image features in ``config.cameras`` order, the normalized state, then the
        normalized privileged state when used."""

    @abstractmethod
    def denoise(self, cond: Tensor, noise: Tensor) -> Tensor:
        """(1, T_o * d_o) conditioning (oldest step first) and (1, T_p, D_a) CPU noise -> the
        (1, T_p, D_a) normalized chunk by ``config.num_inference_steps`` DDIM steps."""

    def reset(self) -> None:
        self._window.clear()

    def observe(self, observation: Mapping[str, Any]) -> None:
        step = _Step(observation)
        if not self._window:
            self._window.extend([step] * self.config.n_obs_steps)
        else:
            self._window.append(step)

    @torch.no_grad()
    def prepare(self, observations_ahead: int) -> None:
        """Encode the observed steps that the window of a chunk ``observations_ahead`` observations
        from now still holds."""
        for step in list(self._window)[max(observations_ahead, 0) :]:  # the window is oldest first
            self._encode(step)

    @torch.no_grad()
    def conditioning(self) -> Tensor:
        """(1, T_o * d_o) features of the last T_o observations, oldest first (the U-Net's input),
        encoding the steps not encoded yet."""
        if not self._window:
            raise NoObservationError("predict() before any observe(): there is no observation to act on")
        return torch.cat([self._encode(step) for step in self._window])[None]

    @torch.no_grad()
    def predict(self, generator: torch.Generator | None = None) -> np.ndarray:
        c = self.config
        cond = self.conditioning()
        # Drawn where the generator lives, as DiffusionPolicy.predict_chunk draws it: same seed, same chunk.
        noise_device = generator.device if generator is not None else torch.device("cpu")
        noise = torch.randn((1, c.horizon, c.action_dim), generator=generator, device=noise_device)
        normalized = self.denoise(cond, noise)
        latest = torch.as_tensor(self._window[-1].observation["state"], dtype=torch.float32)
        chunk = unnormalize_action(c, self.normalizer, normalized, latest.to(normalized.device)[None, None])[0]
        return chunk.to("cpu", torch.float32).numpy()

    def _encode(self, step: _Step) -> Tensor:
        if step.features is None:
            step.features = self.encode(step.observation)
        return step.features


class CachedTorchPredictor(FeatureCachePredictor):
    """:class:`FeatureCachePredictor` with a :class:`DiffusionPolicy`'s own modules, on its device.

    In ``fp32`` equal to :class:`doorpass.runtime.TorchPredictor` on the same policy and generator
    seed up to float rounding (the same modules, each frame encoded alone instead of in a T_o batch,
    FiLM summed from two halves). In ``bf16`` or ``fp16`` the image encoders and the U-Net are cast
    to that dtype (the policy object itself: load one for this predictor) and run under autocast;
    their chunks then differ from float32 by the half type's rounding (``docs/runtime.md``).

    On a CUDA device, ``capture`` (default: on CUDA) records the first chunk's denoising, from
    the conditioning and the noise to the normalized chunk, as a CUDA graph and replays it for
    every later chunk with new inputs copied into its buffers: one launch instead of one per operation.

    Args:
        policy: an eval-mode diffusion policy (:func:`doorpass.runtime.load_for_inference`); its
            weights must not change while this predictor is used (the step halves are cached, a
            captured graph holds the weights' addresses).
        precision: a key of :data:`TORCH_PRECISIONS`.
        capture: capture the denoising as a CUDA graph; ``None``: when the policy is on CUDA.
    """

    def __init__(self, policy: DiffusionPolicy, precision: str = "fp32", capture: bool | None = None) -> None:
        if not isinstance(policy, DiffusionPolicy):
            raise PolicyKindError(
                f"CachedTorchPredictor runs diffusion policies, not '{policy.name}': use TorchPredictor"
            )
        if precision not in TORCH_PRECISIONS:
            raise ConfigError(f"unknown precision '{precision}' (known: {', '.join(TORCH_PRECISIONS)})")
        require_eval(policy)
        super().__init__(policy.config, policy.normalizer)
        self.policy = policy
        self.precision = precision
        self.device = policy.normalizer.state_offset.device
        self.capture = self.device.type == "cuda" if capture is None else capture
        if self.capture and self.device.type != "cuda":
            raise ConfigError(f"capture needs a CUDA device; the policy is on '{self.device}'")
        steps = policy.schedule.ddim_steps(policy.config.num_inference_steps)
        with torch.no_grad():
            self._step_film: dict[int, list[Tensor]] = {
                k: policy.noise_net.step_film(torch.full((1,), k, device=self.device, dtype=torch.long)) for k in steps
            }
        """DDIM step k -> per U-Net block the (1, 2 C) step half of its FiLM output (float32)."""
        dtype = TORCH_PRECISIONS[precision]
        if dtype != torch.float32:
            policy.noise_net.to(dtype)
            if policy.obs_encoder is not None:
                policy.obs_encoder.to(dtype)
        self._graph: _CapturedDenoising | None = None

    def encode(self, observation: Mapping[str, Any]) -> Tensor:
        require_eval(self.policy)
        step: dict[str, Any] = {"state": _one_step(observation["state"], self.device, torch.float32)}
        if self.config.use_privileged:
            step["privileged"] = _one_step(observation["privileged"], self.device, torch.float32)
        if self.config.cameras:
            step["images"] = {
                camera: _one_step(observation["images"][camera], self.device, torch.uint8)
                for camera in self.config.cameras
            }
        with self._autocast():
            return self.policy.encode_observations(step)[0].float()

    def denoise(self, cond: Tensor, noise: Tensor) -> Tensor:
        require_eval(self.policy)
        if not self.capture:
            return self._denoise(cond, noise.to(cond.device, cond.dtype))
        if self._graph is None:
            self._graph = _CapturedDenoising(self._denoise, cond, noise.to(cond.device, cond.dtype))
        return self._graph.replay(cond, noise)

    def _denoise(self, cond: Tensor, noise: Tensor) -> Tensor:
        """(1, T_o * d_o) conditioning, (1, T_p, D_a) noise on the policy's device -> the float32
        normalized chunk; only tensor work on the device (a CUDA graph can capture it)."""
        net = self.policy.noise_net
        with self._autocast():
            observation_film = net.observation_film(cond)

            def estimate(sample: Tensor, k: int) -> Tensor:
                film = [s + o for s, o in zip(self._step_film[k], observation_film)]
                return net.forward_film(sample, film).float()

            return self.policy.denoise(noise, estimate)

    def _autocast(self) -> contextlib.AbstractContextManager[Any]:
        """Autocast to the precision's dtype (nothing in fp32); its cast cache off, which a CUDA
        graph capture needs (the weights are cast already)."""
        if self.precision == "fp32":
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=TORCH_PRECISIONS[self.precision], cache_enabled=False)


class _CapturedDenoising:
    """A chunk's denoising captured as one CUDA graph over fixed input and output buffers.

    Args:
        denoise: (cond, noise) on the device -> chunk; tensor work only.
        cond, noise: example inputs (their shapes and dtypes are the graph's).
    """

    def __init__(self, denoise: Any, cond: Tensor, noise: Tensor) -> None:
        self._cond = cond.clone()
        self._noise = noise.clone()
        side = torch.cuda.Stream(device=cond.device)
        side.wait_stream(torch.cuda.current_stream(cond.device))
        with torch.cuda.stream(side):  # warm-up outside the capture (cuDNN and cuBLAS choose kernels)
            for _ in range(2):
                denoise(self._cond, self._noise)
        torch.cuda.current_stream(cond.device).wait_stream(side)
        self._graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(self._graph):
            self._chunk = denoise(self._cond, self._noise)

    def replay(self, cond: Tensor, noise: Tensor) -> Tensor:
        """The captured denoising of these inputs (copied into the graph's buffers); a new tensor."""
        self._cond.copy_(cond)
        self._noise.copy_(noise)
        self._graph.replay()
        return self._chunk.clone()


def _one_step(value: Any, device: torch.device, dtype: torch.dtype) -> Tensor:
    """One observation entry as a B = 1, T = 1 batch entry on ``device``."""
    return torch.as_tensor(value)[None, None].to(device, dtype)
