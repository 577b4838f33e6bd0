"""Checkpoints: safetensors plus JSON, identical actions after a round trip, mismatches refused."""

from __future__ import annotations

import json
import zipfile

import pytest
import torch

from doorpass.policy import load_policy_config, make_policy
from doorpass.policy.checkpoint import (
    EMA_FILE,
    INFO_FILE,
    MODEL_FILE,
    CheckpointError,
    CheckpointMismatchError,
    load_optimizer,
    load_policy,
    load_tensors,
    read_policy_info,
    save_optimizer,
    save_policy,
    save_tensors,
)
from doorpass.policy.ema import EMA
from policy_inputs import random_batch, random_stats, tiny

torch.set_num_threads(1)


def _trained(kind: str):
    torch.manual_seed(0)
    config = tiny(kind)
    policy = make_policy(config, random_stats(config))
    ema = EMA(policy)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    batch = random_batch(config)
    for _ in range(3):
        optimizer.zero_grad()
        policy.compute_loss(batch).backward()
        optimizer.step()
        ema.update(policy)
    return policy, ema, optimizer, batch


@pytest.mark.parametrize("kind", ["diffusion", "act"])
def test_round_trip_gives_identical_actions_for_model_and_ema_weights(tmp_path, kind):
    policy, ema, _, batch = _trained(kind)
    save_policy(tmp_path / "ckpt", policy, ema=ema, preset=kind, extra={"step": 3})
    files = sorted(p.name for p in (tmp_path / "ckpt").iterdir())
    assert files == sorted([INFO_FILE, MODEL_FILE, EMA_FILE])
    for weights, source in (("model", policy), ("ema", ema.model)):
        loaded = load_policy(tmp_path / "ckpt", weights=weights)
        assert not loaded.training
        source.eval()
        expected = source.predict_chunk(batch, generator=torch.Generator().manual_seed(4))
        actual = loaded.predict_chunk(batch, generator=torch.Generator().manual_seed(4))
        assert torch.equal(expected, actual)
    info = read_policy_info(tmp_path / "ckpt")
    assert info.policy == policy.name and info.preset == kind and info.extra == {"step": 3} and info.has_ema
    assert info.stats["action"] == policy.stats["action"]


def test_checkpoint_files_hold_no_pickle_and_plain_json(tmp_path):
    policy, ema, _, _ = _trained("state")
    save_policy(tmp_path / "ckpt", policy, ema=ema)
    info = json.loads((tmp_path / "ckpt" / INFO_FILE).read_text())
    assert info["format"] == "doorpass-policy" and info["schema_version"] == 1 and info["policy"] == "diffusion"
    assert info["config"]["down_dims"] == [16, 32] and info["doorpass_version"]
    assert set(info["stats"]) == {"state", "action", "privileged"}
    for name in (MODEL_FILE, EMA_FILE):
        path = tmp_path / "ckpt" / name
        assert not zipfile.is_zipfile(path)  # torch.save's pickle container is a zip
        header_size = int.from_bytes(path.read_bytes()[:8], "little")
        json.loads(path.read_bytes()[8 : 8 + header_size])  # a safetensors header is JSON
    tensors, _ = load_tensors(tmp_path / "ckpt" / MODEL_FILE)
    assert "normalizer.action_scale" in tensors  # the statistics travel with the weights


def test_inference_only_fields_may_differ_but_architecture_and_policy_may_not(tmp_path):
    policy, _, _, batch = _trained("state")
    save_policy(tmp_path / "ckpt", policy, preset="state")
    more_steps = load_policy_config("state", ["params.down_dims=[16, 32]", "params.diffusion_step_embed_dim=16",
                                              "params.num_inference_steps=50"])
    assert load_policy(tmp_path / "ckpt", expect=more_steps).config.num_inference_steps == 50
    expected = r"\(preset 'state'\) was trained with diffusion_step_embed_dim = 16; the config asks for 64"
    with pytest.raises(CheckpointMismatchError, match=expected):
        load_policy(tmp_path / "ckpt", expect=load_policy_config("state"))
    with pytest.raises(CheckpointMismatchError, match="holds a 'diffusion' policy, not 'act'"):
        load_policy(tmp_path / "ckpt", expect=load_policy_config("act"))
    with pytest.raises(CheckpointMismatchError, match=r"was trained with cameras = \[\]"):
        load_policy(tmp_path / "ckpt", expect=tiny("diffusion"))


def test_damaged_foreign_or_future_checkpoints_are_refused(tmp_path):
    policy, _, _, _ = _trained("state")
    with pytest.raises(CheckpointError, match="not a policy checkpoint"):
        load_policy(tmp_path)
    directory = save_policy(tmp_path / "ckpt", policy)
    info = json.loads((directory / INFO_FILE).read_text())
    (directory / INFO_FILE).write_text(json.dumps({**info, "schema_version": 99}))
    with pytest.raises(CheckpointError, match="schema version 99"):
        load_policy(directory)
    (directory / INFO_FILE).write_text(json.dumps({**info, "config": {**info["config"], "down_dims": [8, 16]}}))
    with pytest.raises(CheckpointMismatchError, match="weights do not fit its config"):
        load_policy(directory)
    (directory / INFO_FILE).write_text(json.dumps(info))
    (directory / MODEL_FILE).write_bytes(b"\x00" * 20)
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        load_policy(directory)


def test_optimizer_state_round_trip_resumes_identically(tmp_path):
    policy, _, optimizer, batch = _trained("state")
    save_optimizer(tmp_path / "optimizer.safetensors", optimizer)
    save_policy(tmp_path / "ckpt", policy)
    resumed = load_policy(tmp_path / "ckpt", weights="model").train()
    resumed_optimizer = torch.optim.AdamW(resumed.parameters(), lr=1e-3)
    load_optimizer(tmp_path / "optimizer.safetensors", resumed_optimizer)
    for model, opt in ((policy, optimizer), (resumed, resumed_optimizer)):
        opt.zero_grad()
        torch.manual_seed(7)
        model.compute_loss(batch).backward()
        opt.step()
    for a, b in zip(policy.parameters(), resumed.parameters()):
        assert torch.equal(a, b)
    wrong = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))])
    with pytest.raises(CheckpointMismatchError, match="does not fit this optimizer"):
        load_optimizer(tmp_path / "optimizer.safetensors", wrong)


def test_named_tensors_with_json_metadata(tmp_path):
    save_tensors(tmp_path / "t.safetensors", {"a": torch.arange(3.0), "b/c": torch.ones(2, 2)}, {"note": [1, "x"]})
    tensors, metadata = load_tensors(tmp_path / "t.safetensors")
    assert torch.equal(tensors["a"], torch.arange(3.0)) and metadata == {"note": [1, "x"]}
    with pytest.raises(CheckpointError, match="does not exist"):
        load_tensors(tmp_path / "missing.safetensors")
