"""Exporting a diffusion policy checkpoint to a deployment artifact (:mod:`doorpass.runtime.deployment`).

``fp32`` and ``int8``: the inference path, after merging any LoRA adapters, becomes ONNX graphs: one
per camera encoder (uint8 frame in, preprocessing inside) and the denoiser, the whole DDIM loop of
``num_inference_steps`` unrolled with the FiLM split of :class:`doorpass.runtime.CachedTorchPredictor`
(the step half of every block's FiLM output a constant per step, the observation half computed once).
The initial noise is a graph input, so the caller's generator decides it and equal noise gives
equal chunks. ``int8`` quantizes both with ONNX Runtime's static QDQ quantization (per-channel
int8 weights, uint8 activations) calibrated on observation windows read from a store.

``bf16`` and ``fp16``: the merged EMA weights are written as a policy checkpoint inside the
artifact, which :class:`doorpass.runtime.CachedTorchPredictor` runs in that precision.
"""

from __future__ import annotations

import contextlib
import copy
import io
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime
import torch
import torch.nn.functional as F
from onnxruntime.quantization import CalibrationDataReader
from torch import Tensor, nn

import doorpass
from doorpass.data.location import is_object_url, store_location
from doorpass.policy.checkpoint import read_policy_info, save_policy
from doorpass.policy.diffusion import DiffusionPolicy
from doorpass.policy.encoders import CameraEncoder, FramePreprocess
from doorpass.policy.lora import lora_settings, merge_lora
from doorpass.runtime.cached import CachedTorchPredictor
from doorpass.runtime.deployment import (
    CHECKPOINT_FOLDER,
    DENOISER_FILE,
    PRECISIONS,
    RUNTIMES,
    DeploymentError,
    DeploymentInfo,
    write_deployment_info,
)
from doorpass.runtime.loading import load_for_inference, load_predictor

OPSET = 17
"""ONNX opset of the exported graphs."""
_RESIZE_PREFIX = "resize_"
"""Names of the frame-resize matrices; their MatMuls stay float in int8 (they only average pixels)."""


_QUANTIZED_OPS = ("Conv", "ConvTranspose", "Gemm", "MatMul")
"""What int8 computes: the layers holding the weights; normalization, activations and the DDIM
arithmetic between them stay float."""

_FLOAT_HEAD_SCOPE = "/head/"
"""Scope of the U-Net's output head (its last block and the 1x1 convolution to actions) in the
denoiser graph's node names; it stays float in int8. Quantized, each denoising step's prediction
leaves it rounded to the head's 8-bit output grid: a trained ``state`` policy that passed 20 of 20
held-out scenes in fp32 passed 4 of 20 quantized on every layer, 18 of 20 with the head float
(``docs/runtime.md``)."""


class ExportError(DeploymentError):
    """A checkpoint cannot be exported as asked (policy type, precision, calibration data, output folder)."""


@dataclass(frozen=True)
class Calibration:
    """Observation windows for int8 calibration and for checking an artifact against PyTorch.

    ``windows`` evenly spaced windows of ``store`` (a doorpass zarr store whose cameras and vectors
    fit the policy) calibrate the activation ranges; ``check_windows`` others, between them, then
    measure the artifact's chunks against the PyTorch model's with the same noise.
    """

    store: str | Path
    """A store's directory or ``s3://`` URL."""
    windows: int = 64
    check_windows: int = 16
    seed: int = 0
    """Seeds the calibration noise and the check's noise."""

    def __post_init__(self) -> None:
        if self.windows < 1 or self.check_windows < 0:
            raise ExportError(
                f"calibration needs windows >= 1 and check_windows >= 0, got {self.windows}, {self.check_windows}"
            )


def export_deployment(
    checkpoint_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    precision: str = "fp32",
    calibration: Calibration | None = None,
    source: Mapping[str, Any] | None = None,
) -> DeploymentInfo:
    """Export the policy checkpoint ``checkpoint_dir`` (its EMA weights) to a new folder ``out_dir``.

    ``precision``: a key of :data:`doorpass.runtime.deployment.RUNTIMES` (``int8`` needs
    ``calibration``). With ``calibration`` the artifact is also checked against the float32 PyTorch
    model on store windows (``agreement`` in ``deployment.json``).
    ``source``: JSON-ready facts recorded as where the weights came from (run id, step; default:
    the checkpoint folder). The folder
    appears whole or not at all; an existing ``out_dir`` is refused. Raises :class:`ExportError`
    (or the checkpoint's own error) naming what is wrong, and leaves nothing behind.
    """
    out_dir = Path(out_dir)
    if precision not in PRECISIONS:
        raise ExportError(f"unknown precision '{precision}' (known: {', '.join(PRECISIONS)})")
    if precision == "int8" and calibration is None:
        raise ExportError("int8 export needs calibration windows: give the training store")
    if out_dir.exists():
        raise ExportError(f"{out_dir} already exists; export into a new folder")
    info = read_policy_info(checkpoint_dir)
    if info.policy != "diffusion":
        raise ExportError(f"checkpoint {checkpoint_dir} holds a '{info.policy}' policy; only diffusion policies export")
    policy = exportable_policy(checkpoint_dir)
    windows = _read_windows(policy, calibration) if calibration is not None else None
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        onnx = RUNTIMES[precision] == "onnxruntime"
        if onnx:
            encoders = _export_graphs(policy, building)
        else:
            encoders = {}
            save_policy(building / CHECKPOINT_FOLDER, policy, extra={"deployment_precision": precision})
        calibration_record = None
        if precision == "int8":
            calibration_record = _quantize(policy, building, encoders, windows[0], calibration)
        deployment = DeploymentInfo(
            path=building,
            precision=precision,
            config=policy.config,
            stats=dict(policy.stats),
            encoders=encoders,
            denoiser=DENOISER_FILE if onnx else None,
            checkpoint=None if onnx else CHECKPOINT_FOLDER,
            obs_dim=policy.obs_dim,
            opset=OPSET if onnx else None,
            onnxruntime_version=onnxruntime.__version__ if onnx else None,
            doorpass_version=doorpass.__version__,
            source=dict(source) if source is not None else {"checkpoint": str(Path(checkpoint_dir).resolve())},
            calibration=calibration_record,
            agreement=None,
        )
        write_deployment_info(deployment)
        if windows is not None and windows[1]:
            agreement = _agreement(policy, building, windows[1], calibration.seed)
            deployment = replace(deployment, agreement=agreement)
            write_deployment_info(deployment)
        os.replace(building, out_dir)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        raise
    return replace(deployment, path=out_dir)


def exportable_policy(checkpoint_dir: str | os.PathLike[str]) -> DiffusionPolicy:
    """The checkpoint's diffusion policy as it is exported: EMA weights, eval mode, LoRA merged."""
    policy = load_for_inference(checkpoint_dir)
    if lora_settings(policy) is not None:
        merge_lora(policy)
        policy.requires_grad_(False).eval()
    return policy


class ExportPreprocess(nn.Module):
    """:class:`FramePreprocess` in eval mode with its antialiased bilinear resize and centre crop as
    two constant matrices, which ONNX can express (it has no PyTorch-equal antialiased resize).

    The resize is linear and separable, so rows and columns are each one matrix, obtained by
    resizing one-hot images with the very call :class:`FramePreprocess` makes; the crop keeps some
    of their rows. (N, 3, H, W) uint8 -> (N, 3, h, w) float.
    """

    def __init__(self, preprocess: FramePreprocess, image_shape: tuple[int, int]) -> None:
        super().__init__()
        height, width = image_shape
        rows = _resize_matrix(height, preprocess.resize_shape[0])  # (h_resized, H)
        cols = _resize_matrix(width, preprocess.resize_shape[1])  # (w_resized, W)
        if preprocess.crop_shape is not None:
            h, w = preprocess.crop_shape
            top, left = (rows.shape[0] - h) // 2, (cols.shape[0] - w) // 2
            rows, cols = rows[top : top + h], cols[left : left + w]
        self.register_buffer(f"{_RESIZE_PREFIX}rows", rows.contiguous())
        self.register_buffer(f"{_RESIZE_PREFIX}cols_t", cols.t().contiguous())
        self.register_buffer("mean", preprocess.mean.clone())
        self.register_buffer("std", preprocess.std.clone())

    def forward(self, frames: Tensor, frames_per_crop: int = 1) -> Tensor:
        x = frames.float() / 255.0
        x = torch.matmul(torch.matmul(self.resize_rows, x), self.resize_cols_t)
        return (x - self.mean) / self.std


def _resize_matrix(size_in: int, size_out: int) -> Tensor:
    """(size_out, size_in): column j is the resize of a one-hot line at j, as FramePreprocess resizes.

    The lines are two pixels wide: PyTorch's antialiased resize of one-pixel-wide images differs
    from its resize of wider ones."""
    one_hot = torch.eye(size_in).view(size_in, 1, size_in, 1).expand(-1, -1, -1, 2)
    resized = F.interpolate(one_hot, size=(size_out, 2), mode="bilinear", align_corners=False, antialias=True)
    return resized[..., 0].reshape(size_in, size_out).t()


def encoder_graph(encoder: CameraEncoder, image_shape: tuple[int, int]) -> CameraEncoder:
    """A copy of ``encoder`` that exports to ONNX: its preprocessing's resize as matrices when it
    resizes (:class:`ExportPreprocess`), else unchanged."""
    graph = copy.deepcopy(encoder)
    preprocess = graph.backbone.preprocess
    if preprocess.resize_shape is not None and tuple(preprocess.resize_shape) != tuple(image_shape):
        graph.backbone.preprocess = ExportPreprocess(preprocess, image_shape)
    return graph.eval()


class DenoiserGraph(nn.Module):
    """(B, T_o * d_o) conditioning, (B, T_p, D_a) noise -> (B, T_p, D_a) normalized chunk: the DDIM
    loop of :class:`CachedTorchPredictor`, which tracing unrolls over the config's steps."""

    def __init__(self, policy: DiffusionPolicy) -> None:
        super().__init__()
        self.policy = policy
        self._predictor = CachedTorchPredictor(policy)

    def forward(self, cond: Tensor, noise: Tensor) -> Tensor:
        return self._predictor.denoise(cond, noise)


def encoder_files(policy: DiffusionPolicy) -> dict[str, str]:
    """Camera -> its encoder graph's file (``encoder_shared.onnx`` when one encoder serves all)."""
    encoders = policy.obs_encoder
    return {camera: f"encoder_{'shared' if encoders.shared else camera}.onnx" for camera in policy.config.cameras}


def _export_graphs(policy: DiffusionPolicy, folder: Path) -> dict[str, str]:
    """Write the fp32 graphs into ``folder``; returns the encoder files (:func:`encoder_files`)."""
    c = policy.config
    files = encoder_files(policy) if c.cameras else {}
    for camera, name in files.items():
        if (folder / name).exists():
            continue
        encoder = policy.obs_encoder.encoders["shared" if policy.obs_encoder.shared else camera]
        frame = torch.zeros(1, 3, *c.image_shape, dtype=torch.uint8)
        _export(encoder_graph(encoder, tuple(c.image_shape)), (frame,), folder / name, ["frame"], ["features"])
    cond = torch.zeros(1, c.n_obs_steps * policy.obs_dim)
    noise = torch.zeros(1, c.horizon, c.action_dim)
    _export(DenoiserGraph(policy), (cond, noise), folder / DENOISER_FILE, ["cond", "noise"], ["chunk"])
    return files


def _export(
    module: nn.Module, inputs: tuple[Tensor, ...], path: Path, names_in: list[str], names_out: list[str]
) -> None:
    """Trace ``module`` at the fixed shapes of ``inputs`` (batch 1: what a robot runs) into ``path``."""
    # the TorchScript exporter is the one that takes these modules as they are; its deprecation
    # and tracer notices say nothing about this export
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module.eval(), inputs, str(path), dynamo=False, opset_version=OPSET,
            input_names=names_in, output_names=names_out, do_constant_folding=True,
        )  # fmt: skip


@dataclass(frozen=True)
class _Window:
    """One observation window: the batch (B = 1) and its T_o one-step observations."""

    batch: dict[str, Any]
    steps: list[dict[str, Any]]


def _read_windows(policy: DiffusionPolicy, calibration: Calibration) -> tuple[list[_Window], list[_Window]]:
    """The calibration windows and the check windows, evenly spaced over the store's windows."""
    from doorpass.data.store import EpisodeStore
    from doorpass.data.windows import WindowDataset

    if not is_object_url(calibration.store) and not Path(calibration.store).exists():
        raise ExportError(f"calibration store {calibration.store} does not exist")
    dataset = WindowDataset(EpisodeStore.open(calibration.store), policy.config)
    total = calibration.windows + calibration.check_windows
    picks = np.unique(np.linspace(0, len(dataset) - 1, total).round().astype(int))
    # the check windows lie between calibration windows, spread over the whole store
    n_check = min(calibration.check_windows, len(picks) // 2)
    check_at = set(np.linspace(0, len(picks) - 1, 2 * n_check + 1)[1::2].round().astype(int).tolist())
    calibrate = [_window(policy, dataset[int(i)]) for p, i in enumerate(picks) if p not in check_at]
    check = [_window(policy, dataset[int(i)]) for p, i in enumerate(picks) if p in check_at]
    return calibrate, check


def _window(policy: DiffusionPolicy, sample: Mapping[str, Any]) -> _Window:
    c = policy.config
    keys = ["state", "privileged"] if c.use_privileged else ["state"]
    batch: dict[str, Any] = {key: sample[key][None] for key in keys}
    steps: list[dict[str, Any]] = [{key: sample[key][t] for key in keys} for t in range(c.n_obs_steps)]
    if c.cameras:
        batch["images"] = {camera: sample["images"][camera][None] for camera in c.cameras}
        for t, step in enumerate(steps):
            step["images"] = {camera: sample["images"][camera][t] for camera in c.cameras}
    return _Window(batch, steps)


class _Feeds(CalibrationDataReader):
    """ONNX Runtime's calibration reader over prepared graph inputs."""

    def __init__(self, feeds: list[dict[str, np.ndarray]]) -> None:
        self._items: Iterator[dict[str, np.ndarray]] = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._items, None)


@torch.no_grad()
def _quantize(
    policy: DiffusionPolicy, folder: Path, encoders: dict[str, str], windows: list[_Window], calibration: Calibration
) -> dict[str, Any]:
    """Replace the fp32 graphs in ``folder`` by static QDQ int8 ones calibrated on ``windows``."""
    c = policy.config
    for name in sorted(set(encoders.values())):
        cameras = [camera for camera, file in encoders.items() if file == name]
        # the current frame of each window: ONNX Runtime holds every calibrated tensor of every input
        # in memory until it computes the ranges, and a window's T_o frames are nearly alike
        now = c.n_obs_steps - 1
        frames = [{"frame": w.batch["images"][camera][0, now : now + 1].numpy()} for w in windows for camera in cameras]
        _quantize_graph(folder / name, _Feeds(frames), float_scopes=())
    generator = torch.Generator().manual_seed(calibration.seed)
    feeds = []
    for w in windows:
        cond = policy.encode_observations(w.batch)
        noise = torch.randn((1, c.horizon, c.action_dim), generator=generator)
        feeds.append({"cond": cond.numpy(), "noise": noise.numpy()})
    _quantize_graph(folder / DENOISER_FILE, _Feeds(feeds), float_scopes=(_FLOAT_HEAD_SCOPE,))
    return {
        "store": store_location(calibration.store),
        "windows": len(windows),
        "method": "percentile 99.999",
        "format": "QDQ",
        "weights": "int8 per channel, 7-bit range",
        "activations": "uint8 per tensor",
        "float": "frame resizing; the denoiser's output head",
    }


def _quantize_graph(path: Path, reader: CalibrationDataReader, float_scopes: tuple[str, ...]) -> None:
    """Quantize the graph at ``path`` in place; the resize MatMuls and the nodes under each of
    ``float_scopes`` (each must match some node) stay float."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quant_pre_process, quantize_static

    # ONNX Runtime's recommended preparation: shape inference and graph optimization (constant
    # folding, fusions), which also halves the nodes the quantizer walks.
    prepared = path.with_name(f"{path.stem}.prepared.onnx")
    quant_pre_process(str(path), str(prepared))
    model = onnx.load(str(prepared))
    resize = {init.name for init in model.graph.initializer if _RESIZE_PREFIX in init.name}
    keep_float = [node.name for node in model.graph.node if resize.intersection(node.input)]
    for scope in float_scopes:
        scoped = [node.name for node in model.graph.node if node.name.startswith(scope)]
        if not scoped:
            raise ExportError(f"no node of {path.name} lies under {scope!r}, which int8 keeps float")
        keep_float += scoped
    quantized = path.with_name(f"{path.stem}.int8.onnx")
    # uint8 activations with int8 weights: ONNX Runtime's fast x86 kernels; int8 activations gave the
    # same error here and ran slower. Weights in 7 bits (reduce_range): x86 CPUs without VNNI
    # multiply u8 x s8 pairs into saturating 16-bit sums, which 8-bit weights overflow (the test's
    # mean error was 0.012 on an AVX2-only CPU, 0.0074 with 7 bits)
    with contextlib.redirect_stdout(io.StringIO()):  # the calibrator prints its progress
        quantize_static(
            str(prepared), str(quantized), reader, quant_format=QuantFormat.QDQ, per_channel=True,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, op_types_to_quantize=list(_QUANTIZED_OPS),
            nodes_to_exclude=keep_float, calibrate_method=CalibrationMethod.Percentile, reduce_range=True,
        )  # fmt: skip
    os.replace(quantized, path)
    prepared.unlink()


def _agreement(policy: DiffusionPolicy, folder: Path, windows: list[_Window], seed: int) -> dict[str, Any]:
    """The artifact in ``folder`` against the float32 PyTorch model on ``windows``, the same noise
    for both: max and mean |difference| of the chunks in normalized action units."""
    predictor = load_predictor(folder)
    scale = policy.normalizer.action_scale.numpy()
    errors = []
    for index, window in enumerate(windows):
        predictor.reset()
        for step in window.steps:
            predictor.observe(step)
        ours = predictor.predict(torch.Generator().manual_seed(seed + index))
        theirs = policy.predict_chunk(window.batch, torch.Generator().manual_seed(seed + index))[0].numpy()
        errors.append(np.abs(ours - theirs) / scale)
    errors = np.stack(errors)
    return {
        "windows": len(windows),
        "max_abs_error": float(errors.max()),
        "mean_abs_error": float(errors.mean()),
        "units": "normalized action ([-1, 1] spans the training data)",
    }
