"""Fine-tuning with --init-from and --lora-rank: only adapters train, the merged export acts alike."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from mlflow import MlflowClient

from doorpass.cli import main
from doorpass.policy.checkpoint import load_policy, load_tensors
from doorpass.tracking import PolicySourceError, resolve_policy_source
from train_support import VISUAL_TINY, sets, write_store


def _train(capsys, tracking_uri, *args):
    code = main(["train", *args, "--tracking-uri", tracking_uri, "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err[-2000:]
    return json.loads(captured.out.strip().splitlines()[-1])


@pytest.fixture()
def base_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    common = ["--store", str(store), "--config", "cpu-small", "--batch-size", "8", *sets(VISUAL_TINY)]
    base = _train(capsys, tracking_uri, *common, "--steps", "4")
    return common, tracking_uri, base


def test_lora_trains_only_adapters_and_the_merged_export_gives_the_same_actions(base_run, capsys):
    common, tracking_uri, base = base_run
    tuned = _train(capsys, tracking_uri, *common, "--steps", "6", "--init-from", base["run_id"], "--lora-rank", "4")
    assert tuned["run_id"] != base["run_id"]
    assert 0 < tuned["trainable_parameters"] < tuned["parameters"] / 2
    assert tuned["merged_checkpoint_uri"] == tuned["checkpoint_uri"].replace("/policy", "/merged")
    params = MlflowClient(tracking_uri).get_run(tuned["run_id"]).data.params
    assert int(params["trainable_parameters"]) == tuned["trainable_parameters"] and params["lora_rank"] == "4"

    start, _ = load_tensors(Path(base["checkpoint"]) / "policy" / "ema.safetensors")
    after, _ = load_tensors(Path(tuned["checkpoint"]) / "policy" / "model.safetensors")
    adapters = {k for k in after if "lora_" in k}
    assert adapters and all("noise_net" in k or "obs_encoder" in k for k in adapters)
    assert any(not torch.all(after[k] == 0) for k in adapters if "lora_B" in k)  # adapters moved
    for key, value in after.items():
        if key not in adapters:
            assert torch.equal(value, start[key.replace(".base_layer", "")]), f"frozen {key} changed"

    adapted = load_policy(Path(tuned["checkpoint"]) / "policy")
    merged = load_policy(Path(tuned["checkpoint"]) / "merged")
    assert not any("lora_" in k for k in merged.state_dict())
    obs = _observation(adapted)
    with torch.no_grad():  # one denoiser evaluation: equal to float rounding
        cond = adapted.encode_observations(obs)
        assert torch.allclose(cond, merged.encode_observations(obs), atol=1e-5)
        noisy, k = torch.randn(2, adapted.config.horizon, adapted.config.action_dim), torch.tensor([3, 60])
        assert torch.allclose(adapted.noise_net(noisy, k, cond), merged.noise_net(noisy, k, cond), atol=1e-5)
    # whole chunks: the first DDIM step divides by sqrt(alpha_bar) of the noisiest step, which
    # magnifies that rounding several hundredfold, so actions agree to 1e-2 of their unit
    a = adapted.predict_chunk(obs, generator=torch.Generator().manual_seed(3))
    b = merged.predict_chunk(obs, generator=torch.Generator().manual_seed(3))
    assert torch.allclose(a, b, atol=1e-2), (a - b).abs().max()


def test_init_from_takes_a_folder_a_run_id_and_a_runs_uri(base_run, tmp_path):
    _, tracking_uri, base = base_run
    folder = Path(base["checkpoint"])
    assert resolve_policy_source(str(folder), tracking_uri, tmp_path / "a", flag="--init-from") == folder / "policy"
    by_run = resolve_policy_source(base["run_id"], tracking_uri, tmp_path / "b", flag="--init-from")
    by_uri = resolve_policy_source(base["checkpoint_uri"], tracking_uri, tmp_path / "c", flag="--init-from")
    for found in (by_run, by_uri):
        assert (found / "policy.json").read_text() == (folder / "policy" / "policy.json").read_text()
    with pytest.raises(PolicySourceError, match="not a checkpoint folder, an MLflow run id"):
        resolve_policy_source("no-such-thing", tracking_uri, tmp_path / "d", flag="--init-from")
    with pytest.raises(PolicySourceError, match="no such MLflow run"):
        resolve_policy_source("0" * 32, tracking_uri, tmp_path / "e", flag="--init-from")


def _observation(policy):
    """A B = 2 observation batch of random frames and states."""
    c = policy.config
    g = torch.Generator().manual_seed(0)
    return {
        "images": {cam: torch.randint(0, 255, (2, c.n_obs_steps, 3, *c.image_shape), generator=g, dtype=torch.uint8)
                   for cam in c.cameras},  # fmt: skip
        "state": torch.randn(2, c.n_obs_steps, c.state_dim, generator=g),
    }
