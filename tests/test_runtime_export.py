"""Deployment artifacts: ONNX export of a diffusion policy, the ONNX Runtime predictor, int8, the
half-precision PyTorch artifacts, bad artifacts.

The fp32 artifact must give the PyTorch model's chunks for the same noise; int8, bf16 and fp16 must
stay within the tolerances ``docs/runtime.md`` states; a damaged artifact gives one line naming
what is wrong.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from doorpass.data import EpisodeStore
from doorpass.data.windows import WindowDataset
from doorpass.errors import DoorpassError
from doorpass.policy import make_policy
from doorpass.policy.checkpoint import save_policy
from doorpass.policy.lora import LoraSettings, add_lora
from doorpass.runtime import CachedTorchPredictor, TorchPredictor, load_for_inference, load_predictor
from doorpass.runtime.deployment import CHECKPOINT_FOLDER, INFO_FILE, DeploymentError, read_deployment
from doorpass.runtime.export import Calibration, export_deployment
from doorpass.runtime.onnx_predictor import OnnxPredictor, load_onnx_predictor
from policy_inputs import SMALL_VISUAL, TINY_UNET, random_observations, random_stats, tiny
from train_support import write_store

torch.set_num_threads(1)

FP32_TOLERANCE = 1e-4
"""fp32 artifact against PyTorch, real units: float rounding through the unrolled DDIM loop."""
INT8_MAX_ERROR = 0.15
INT8_MEAN_ERROR = 0.01
"""int8 against PyTorch in normalized action units on store windows: the tolerance docs/runtime.md
states (measured there on a trained state policy; these fitted tiny ones stay near 0.03 / 0.006)."""
HALF_MAX_ERROR = 0.05
HALF_MEAN_ERROR = 0.005
"""bf16 and fp16 against float32 in the same units: docs/runtime.md's tolerance (these fitted tiny
policies: bf16 0.012 / 0.0019, fp16 0.0018 / 0.0002)."""
VISUAL_RESIZED = [
    *SMALL_VISUAL, "params.encoder.resize_shape=[20, 26]", "params.encoder.crop_shape=[18, 24]",
    "params.encoder.share_across_cameras=true",
]
"""The tiny visual config with an antialiased resize before the crop (as cpu-small resizes) and
one encoder for every camera."""


def _visual_resized():
    from doorpass.policy import load_policy_config

    return load_policy_config("cpu-small", VISUAL_RESIZED + TINY_UNET)


def _checkpoint(folder: Path, config, seed: int = 0) -> Path:
    torch.manual_seed(seed)
    policy = make_policy(config, random_stats(config, seed))
    save_policy(folder, policy.eval(), preset="test")
    return folder


def _trained_checkpoint(folder: Path, config, windows: WindowDataset, steps: int = 60) -> Path:
    """A policy fitted to every window of ``windows`` (an untrained net's activations say nothing
    about how int8 does on a trained one)."""
    torch.manual_seed(0)
    policy = make_policy(config, windows.stats())
    batch = torch.utils.data.default_collate([windows[i] for i in range(len(windows))])
    optimizer = torch.optim.AdamW(policy.parameters(), lr=3e-3)
    for _ in range(steps):
        optimizer.zero_grad()
        policy.compute_loss(batch).backward()
        optimizer.step()
    save_policy(folder, policy.eval(), preset="test")
    return folder


def _chunks(predictor, episode, seed: int) -> list[np.ndarray]:
    """A chunk after every observation of ``episode``, noise from one seeded generator."""
    predictor.reset()
    generator = torch.Generator().manual_seed(seed)
    chunks = []
    for obs in episode:
        predictor.observe(obs)
        chunks.append(predictor.predict(generator))
    return chunks


@pytest.mark.parametrize("kind", ["state", "visual-resized", "state-relative"])
def test_fp32_artifacts_give_the_pytorch_models_chunks(tmp_path, kind):
    config = {
        "state": tiny("state"),
        "visual-resized": _visual_resized(),
        "state-relative": replace(tiny("state"), relative_positions=True),
    }[kind]
    checkpoint = _checkpoint(tmp_path / "checkpoint", config)
    info = export_deployment(checkpoint, tmp_path / "deployment", "fp32", source={"run_id": "r", "step": 7})
    assert json.loads((info.path / INFO_FILE).read_text())["source"]["step"] == 7
    assert sorted(info.encoders) == sorted(config.cameras)
    shared = bool(config.cameras) and config.encoder.share_across_cameras
    assert len(set(info.encoders.values())) == (1 if shared else len(config.cameras))
    predictor = load_predictor(info.path)  # the deployment-folder dispatch
    assert isinstance(predictor, OnnxPredictor) and predictor.precision == "fp32"
    episode = random_observations(config, steps=5, seed=1)
    ours = _chunks(predictor, episode, seed=3)
    theirs = _chunks(TorchPredictor(load_for_inference(checkpoint)), episode, seed=3)
    assert ours[0].shape == (config.horizon, config.action_dim) and ours[0].dtype == np.float32
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a, b, atol=FP32_TOLERANCE, rtol=0)
    assert not np.allclose(ours[0], ours[1])  # the noise and the history move: a real comparison


def test_lora_adapters_are_merged_into_the_exported_graphs(tmp_path):
    config = tiny("diffusion")
    torch.manual_seed(0)
    policy = make_policy(config, random_stats(config))
    add_lora(policy, LoraSettings(rank=2))
    with torch.no_grad():  # adapters that change the output, as fine-tuning leaves them
        for name, parameter in policy.named_parameters():
            if "lora_B" in name:
                parameter.normal_(0, 0.05)
    save_policy(tmp_path / "checkpoint", policy.eval())
    info = export_deployment(tmp_path / "checkpoint", tmp_path / "deployment", "fp32")
    episode = random_observations(config, steps=3, seed=2)
    ours = _chunks(OnnxPredictor(info.path), episode, seed=4)
    theirs = _chunks(TorchPredictor(load_for_inference(tmp_path / "checkpoint")), episode, seed=4)
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a, b, atol=FP32_TOLERANCE, rtol=0)


def test_int8_artifacts_stay_within_the_stated_tolerance_on_store_windows(tmp_path):
    config = tiny("diffusion")  # encoders and denoiser both quantized (a state policy: tests/test_promote.py)
    store = write_store(tmp_path / "store.zarr", episodes=2, steps=24, image=tuple(config.image_shape))
    checkpoint = _trained_checkpoint(tmp_path / "checkpoint", config, WindowDataset(EpisodeStore.open(store), config))
    calibration = Calibration(store, windows=8, check_windows=4)
    info = export_deployment(checkpoint, tmp_path / "deployment", "int8", calibration)
    assert info.precision == "int8" and info.calibration["windows"] == 8
    assert info.agreement["windows"] == 4
    assert info.agreement["max_abs_error"] < INT8_MAX_ERROR, info.agreement
    assert info.agreement["mean_abs_error"] < INT8_MEAN_ERROR, info.agreement
    assert info.agreement["max_abs_error"] > 1e-6  # int8 really computed: not the fp32 graphs
    import onnx

    graph = onnx.load(str(info.path / info.denoiser)).graph
    assert {"QuantizeLinear", "DequantizeLinear"} <= {node.op_type for node in graph.node}
    # the output head of every denoising step stays float: its convolutions take float weights
    dequantized = {node.output[0] for node in graph.node if node.op_type == "DequantizeLinear"}
    head = [node for node in graph.node if node.name.startswith("/head/") and node.op_type == "Conv"]
    body = [node for node in graph.node if not node.name.startswith("/head/") and node.op_type == "Conv"]
    assert len(head) == 2 * config.num_inference_steps, [node.name for node in head]
    assert not any(node.input[1] in dequantized for node in head)
    assert all(node.input[1] in dequantized for node in body)
    assert read_deployment(info.path).agreement == info.agreement


@pytest.mark.parametrize("precision", ["bf16", "fp16"])
def test_half_precision_artifacts_hold_the_merged_weights_and_stay_within_tolerance(tmp_path, precision):
    config = tiny("diffusion")
    store = write_store(tmp_path / "store.zarr", episodes=2, steps=24, image=tuple(config.image_shape))
    checkpoint = _trained_checkpoint(tmp_path / "checkpoint", config, WindowDataset(EpisodeStore.open(store), config))
    info = export_deployment(checkpoint, tmp_path / "deployment", precision, Calibration(store, windows=8, check_windows=8))
    written = json.loads((info.path / INFO_FILE).read_text())
    assert written["runtime"] == "torch" and written["files"] == {"checkpoint": CHECKPOINT_FOLDER}
    assert not list(info.path.glob("*.onnx")) and info.calibration is None
    assert info.agreement["windows"] == 8
    assert info.agreement["max_abs_error"] < HALF_MAX_ERROR, info.agreement
    assert info.agreement["mean_abs_error"] < HALF_MEAN_ERROR, info.agreement
    assert info.agreement["max_abs_error"] > 1e-6  # computed in half precision, not float32
    predictor = load_predictor(info.path)
    assert isinstance(predictor, CachedTorchPredictor) and predictor.precision == precision
    episode = random_observations(config, steps=4, seed=2)
    direct = CachedTorchPredictor(load_for_inference(checkpoint), precision)
    for a, b in zip(_chunks(predictor, episode, seed=5), _chunks(direct, episode, seed=5)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(DeploymentError, match="is bf16 on PyTorch, not ONNX" if precision == "bf16" else "on PyTorch"):
        OnnxPredictor(info.path)
    with pytest.raises(DeploymentError, match="unrolls 10 DDIM steps; it cannot run 3"):
        load_predictor(info.path, num_inference_steps=3)
    import shutil

    shutil.rmtree(info.path / CHECKPOINT_FOLDER)
    with pytest.raises(DeploymentError, match=f"lacks its policy checkpoint '{CHECKPOINT_FOLDER}'"):
        load_predictor(info.path)


@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    folder = tmp_path_factory.mktemp("artifact")
    checkpoint = _checkpoint(folder / "checkpoint", tiny("state"))
    return export_deployment(checkpoint, folder / "deployment", "fp32").path


def _damaged(artifact: Path, tmp_path: Path, damage) -> Path:
    import shutil

    copy = tmp_path / "damaged"
    shutil.copytree(artifact, copy)
    damage(copy)
    return copy


def _edit_info(change):
    def damage(folder: Path) -> None:
        info = json.loads((folder / INFO_FILE).read_text())
        change(info)
        (folder / INFO_FILE).write_text(json.dumps(info))

    return damage


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda f: (f / INFO_FILE).write_text("{not json"), "is not readable JSON"),
        (_edit_info(lambda i: i.update(schema_version=99)), "has schema version 99; this doorpass reads version 1"),
        (_edit_info(lambda i: i.update(precision="fp8")), "has precision 'fp8' (known: fp32, int8, bf16, fp16)"),
        (_edit_info(lambda i: i.pop("stats")), "is malformed (KeyError"),
        (_edit_info(lambda i: i["config"].update(horizon="long")), "deployment config"),
        (lambda f: (f / "denoiser.onnx").unlink(), "lacks its graph 'denoiser.onnx'"),
        (lambda f: (f / "denoiser.onnx").write_bytes(b"\x00garbage"), "graph"),
        (_edit_info(lambda i: i.update(obs_dim=i["obs_dim"] + 1)), "input 'cond' has shape"),
    ],
)
def test_a_damaged_artifact_gives_one_line_naming_the_problem(artifact, tmp_path, damage, message):
    folder = _damaged(artifact, tmp_path, damage)
    with pytest.raises(DeploymentError) as error:
        load_predictor(folder)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_what_an_artifact_cannot_do_is_refused(artifact):
    with pytest.raises(DeploymentError, match="unrolls 10 DDIM steps; it cannot run 3"):
        load_predictor(artifact, num_inference_steps=3)
    assert load_predictor(artifact, num_inference_steps=10).config.num_inference_steps == 10
    with pytest.raises(DeploymentError, match="runs on the CPU"):
        load_onnx_predictor(artifact, device="cuda")


def test_exports_that_cannot_be_made_are_refused_and_leave_nothing(tmp_path, artifact):
    act = _checkpoint(tmp_path / "act", tiny("act"))
    state = _checkpoint(tmp_path / "state", tiny("state"))
    visual = _checkpoint(tmp_path / "visual", tiny("diffusion"))
    wrong_frames = write_store(tmp_path / "visual.zarr", episodes=1, steps=12, image=(48, 64))
    out = tmp_path / "out"
    cases = [
        ((act, out, "fp32"), "holds a 'act' policy; only diffusion policies export"),
        ((state, out, "fp8"), "unknown precision 'fp8'"),
        ((state, out, "int8"), "int8 export needs calibration windows"),
        ((state, artifact, "fp32"), "already exists"),
        ((state, out, "int8", Calibration(tmp_path / "none.zarr")), "calibration store"),
        ((visual, out, "int8", Calibration(wrong_frames)), "holds 48x64 images"),
    ]
    for args, message in cases:
        with pytest.raises(DoorpassError, match=message) as error:
            export_deployment(*args)
        assert "\n" not in str(error.value)
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
