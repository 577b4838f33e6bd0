"""``doorpass train`` on a real store and a real sqlite MLflow: what the run records, and that it learns."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mlflow import MlflowClient

from doorpass.cli import main
from doorpass.data import EpisodeStore
from doorpass import tracking
from train_support import run_cli, sets, summary_of, write_store

STEPS = 150
LEARNS = ["policy_overrides.down_dims=[64, 128]", "policy_overrides.diffusion_step_embed_dim=32", "data.num_workers=0",
          "optimizer.lr=1.0e-3", "optimizer.warmup_steps=10"]  # fmt: skip
"""A state model wide enough for its loss to fall visibly within the test's steps."""


@pytest.fixture(scope="module")
def trained(tmp_path_factory, new_mlflow_db):
    folder = tmp_path_factory.mktemp("train")
    store = write_store(folder / "store.zarr", episodes=3, image=(24, 32))
    tracking_uri = f"sqlite:///{new_mlflow_db(folder)}"
    args = ["train", "--store", str(store), "--config", "state", "--steps", str(STEPS), "--batch-size", "16",
            "--checkpoint-every", "75", "--seed", "3", *sets(LEARNS)]  # fmt: skip
    done = run_cli(args, tracking_uri, folder, timeout=240)  # one thread per library, as the other trainer tests
    return summary_of(done), MlflowClient(tracking_uri), store, done.stderr


def test_the_summary_names_the_run_its_data_and_its_checkpoint(trained):
    summary, client, store, stderr = trained
    assert summary["steps"] == STEPS and summary["start_step"] == 0 and not summary["resumed"]
    assert summary["episodes"] == 3 and summary["store"] == str(Path(store).resolve())
    assert summary["checkpoint_uri"] == f"runs:/{summary['run_id']}/checkpoints/step_{STEPS:08d}/policy"
    assert f"state: diffusion policy, {summary['parameters']:,} parameters" in stderr
    assert client.get_run(summary["run_id"]).info.status == "FINISHED"


def test_the_run_holds_the_resolved_config_the_dataset_identity_and_per_step_curves(trained):
    summary, client, store, _ = trained
    run = client.get_run(summary["run_id"])
    params, tags = run.data.params, run.data.tags
    assert params["train.steps"] == str(STEPS) and params["train.seed"] == "3"
    assert params["train.optimizer.lr"] == "0.001" and params["policy.horizon"] == "16"
    assert params["policy.type"] == "diffusion" and params["policy.use_privileged"] == "true"
    assert params["parameters"] == str(summary["parameters"])
    assert tags["doorpass.dataset.store"] == summary["store"]
    assert tags["doorpass.dataset.fingerprint"] == EpisodeStore.open(store).fingerprint() == summary["fingerprint"]
    for metric in ("train/loss", "train/lr", "train/grad_norm", "train/samples_per_s", "train/data_wait_fraction"):
        history = client.get_metric_history(run.info.run_id, metric)
        assert sorted(m.step for m in history) == list(range(1, STEPS + 1)), metric
    lr = [m.value for m in sorted(client.get_metric_history(run.info.run_id, "train/lr"), key=lambda m: m.step)]
    assert lr[0] < lr[9] == pytest.approx(1e-3) and lr[-1] < 1e-4  # warmup, then cosine decay


def test_loss_falls(trained):
    summary, client, _, _ = trained
    history = sorted(client.get_metric_history(summary["run_id"], "train/loss"), key=lambda m: m.step)
    losses = np.array([m.value for m in history])
    assert losses[-20:].mean() < 0.6 * losses[:10].mean()  # measured: 1.04 -> 0.35


def test_checkpoints_are_safetensors_and_json_and_load_without_the_trainer(trained):
    summary, client, _, _ = trained
    root = Path(client.get_run(summary["run_id"]).info.artifact_uri.removeprefix("file://"))
    files = [p for p in root.rglob("*") if p.is_file()]
    assert {p.relative_to(root).parts[1] for p in files} == {"step_00000075", "step_00000150"}
    assert files and all(p.suffix in (".safetensors", ".json") for p in files)
    loader = (
        "import sys; from doorpass.policy.checkpoint import load_policy; "
        f"p = load_policy({str(root / 'checkpoints/step_00000150/policy')!r}); "
        "assert not any(m.startswith('doorpass.services') for m in sys.modules); "
        "print(p.parameter_count())"
    )
    out = subprocess.run([sys.executable, "-c", loader], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout) == summary["parameters"]


def test_the_default_tracking_uri_is_sqlite_under_work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    assert tracking.resolve_tracking_uri(None) == f"sqlite:///{tmp_path / 'work' / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://mlflow.lab:5000")
    assert tracking.resolve_tracking_uri(None) == "http://mlflow.lab:5000"
    assert tracking.resolve_tracking_uri("sqlite:////x.db") == "sqlite:////x.db"


def test_lora_rank_without_init_from_is_refused(tmp_path, capsys):
    assert main(["train", "--store", str(tmp_path), "--config", "state", "--lora-rank", "4"]) == 2
    assert "--lora-rank needs --init-from" in capsys.readouterr().err


def test_the_act_baseline_trains_behind_the_same_interface(tmp_path, monkeypatch, capsys, new_mlflow_db):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=1)
    small_act = ["policy=act-cpu-small", "policy_overrides.image_shape=[48, 64]", "data.num_workers=0",
                 "policy_overrides.encoder.resize_shape=null", "policy_overrides.encoder.crop_shape=[40, 56]"]  # fmt: skip
    code = main(["train", "--store", str(store), "--config", "act", "--steps", "2", "--batch-size", "4",
                 *sets(small_act), "--tracking-uri", f"sqlite:///{new_mlflow_db(tmp_path)}", "--json"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err[-2000:]
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["steps"] == 2 and np.isfinite(summary["final_loss"])
    assert "act: act policy" in captured.err
