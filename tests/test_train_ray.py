"""The same training as a Ray Train job with two CPU workers (DDP over gloo) on the session cluster."""

from __future__ import annotations

import json

import pytest
from mlflow import MlflowClient

from doorpass.cli import main
from doorpass.policy.checkpoint import load_policy
from train_support import STATE_TINY, run_cli, sets, write_store


@pytest.mark.slow
def test_two_workers_train_one_run_with_ddp(ray_session, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=3, image=(24, 32))
    tracking_uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    code = main(["train", "--store", str(store), "--config", "state", "--steps", "6", "--batch-size", "16",
                 "--checkpoint-every", "3", "--workers", "2", *sets(STATE_TINY),
                 "--tracking-uri", tracking_uri, "--json"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err[-3000:]
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["steps"] == 6 and summary["final_loss"] is not None

    client = MlflowClient(tracking_uri)
    run = client.get_run(summary["run_id"])
    assert run.info.status == "FINISHED" and run.data.params["workers"] == "2"
    assert [m.step for m in client.get_metric_history(run.info.run_id, "train/loss")] == list(range(1, 7))
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id, "checkpoints")}
    assert artifacts == {"checkpoints/step_00000003", "checkpoints/step_00000006"}
    assert load_policy(f"{summary['checkpoint']}/policy").parameter_count() == summary["parameters"]


def test_a_batch_that_does_not_split_over_the_workers_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=1, image=(24, 32))
    code = main(["train", "--store", str(store), "--config", "state", "--batch-size", "15", "--workers", "2",
                 *sets(STATE_TINY), "--tracking-uri", f"sqlite:///{tmp_path / 'mlflow.db'}"])  # fmt: skip
    assert code == 2
    assert "batch size 15 does not split evenly over 2 workers" in capsys.readouterr().err


def test_an_unreachable_ray_address_is_refused(tmp_path):
    # a subprocess: this test process may already have joined the session's Ray, which is reused
    store = write_store(tmp_path / "store.zarr", episodes=1, image=(24, 32))
    args = ["train", "--store", str(store), "--config", "state", "--batch-size", "8", "--workers", "2",
            "--ray-address", "127.0.0.1:1", *sets(STATE_TINY)]  # fmt: skip
    done = run_cli(args, f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == "error: cannot reach the Ray cluster at 127.0.0.1:1: Connection refused"
