"""The same training as a Ray Train job with two CPU workers (DDP over gloo) on the session cluster:
each worker trains on its own shard of every batch, and the step uses the two shards' averaged
gradient (checked against gradients computed here, outside Ray, from the same weights and shards)."""

from __future__ import annotations

import json

import pytest
import torch
from mlflow import MlflowClient

from doorpass.cli import main
from doorpass.policy.checkpoint import load_policy
from doorpass.policy.normalize import stats_from_json, stats_to_json
from doorpass.policy.registry import make_policy
from doorpass.services.trainer.config import load_train_config, resolve_policy_config
from doorpass.services.trainer.data import batches, normalization_stats, select_episodes, training_windows
from doorpass.services.trainer.loop import rank_seed
from train_support import STATE_TINY, run_cli, sets, write_store

BATCH = 16
WORKERS = 2


def _window_ids(batch: dict) -> set[bytes]:
    """One identity per window of a batch: its state and action values."""
    return {s.numpy().tobytes() + a.numpy().tobytes() for s, a in zip(batch["state"], batch["action"])}


def _first_step_by_hand(store, overrides: list[str]) -> tuple[list[float], list[torch.Tensor], list[set[bytes]]]:
    """Each rank's first-step loss, gradient (all trainable parameters, flattened) and windows,
    computed in this process from the run's initial weights, its rank's shard and its rank's seed."""
    config = load_train_config("state", [f"batch_size={BATCH}", *overrides])
    policy_config = resolve_policy_config(config)
    episodes = select_episodes(str(store), config)
    windows = training_windows(store, episodes.keys, policy_config)
    stats = stats_from_json(stats_to_json(normalization_stats(windows, episodes)))  # as the job carries them
    losses, grads, shards = [], [], []
    for rank in range(WORKERS):
        torch.manual_seed(config.seed)
        policy = make_policy(policy_config, stats).train()
        torch.manual_seed(rank_seed(config.seed, rank))
        shard = batches(windows, BATCH // WORKERS, config.data.num_workers, config.data.prefetch_factor,
                        seed=config.seed, rank=rank, world_size=WORKERS)  # fmt: skip
        batch = next(shard)
        loss = policy.compute_loss(batch)
        loss.backward()
        losses.append(loss.item())
        grads.append(torch.cat([p.grad.flatten() for p in policy.parameters() if p.requires_grad]))
        shards.append(_window_ids(batch))
    return losses, grads, shards


@pytest.mark.slow
def test_two_workers_train_disjoint_shards_on_averaged_gradients(
    ray_session, tmp_path, monkeypatch, capsys, new_mlflow_db
):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=3, image=(24, 32))
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    code = main(["train", "--store", str(store), "--config", "state", "--steps", "6", "--batch-size", str(BATCH),
                 "--checkpoint-every", "3", "--workers", str(WORKERS), *sets(STATE_TINY),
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

    losses, grads, shards = _first_step_by_hand(store, STATE_TINY)
    assert len(shards[0]) == len(shards[1]) == BATCH // WORKERS and not shards[0] & shards[1]
    averaged = torch.linalg.vector_norm((grads[0] + grads[1]) / 2).item()
    one_rank = torch.linalg.vector_norm(grads[0]).item()
    assert abs(averaged - one_rank) > 0.05 * averaged  # else the check below could not tell them apart
    logged_norm = client.get_metric_history(run.info.run_id, "train/grad_norm")[0]
    logged_loss = client.get_metric_history(run.info.run_id, "train/loss")[0]
    assert logged_norm.step == logged_loss.step == 1
    assert logged_norm.value == pytest.approx(averaged, rel=1e-4)
    assert logged_loss.value == pytest.approx(sum(losses) / WORKERS, rel=1e-4)


def test_every_rank_gets_its_own_share_of_each_pass(tmp_path):
    store = write_store(tmp_path / "store.zarr", episodes=2, image=(24, 32))
    config = load_train_config("state", STATE_TINY)
    windows = training_windows(store, select_episodes(str(store), config).keys, resolve_policy_config(config))
    per_rank = len(windows) // WORKERS // 4  # batches of 4 windows per rank in one pass
    seen = []
    for rank in range(WORKERS):
        stream = batches(windows, 4, 0, 2, seed=3, rank=rank, world_size=WORKERS)
        seen.append([_window_ids(next(stream)) for _ in range(per_rank)])
    ids = [set().union(*rank_batches) for rank_batches in seen]
    assert all(len(batch) == 4 for rank_batches in seen for batch in rank_batches)
    assert len(ids[0]) == len(ids[1]) == 4 * per_rank and not ids[0] & ids[1]


def test_a_batch_that_does_not_split_over_the_workers_is_refused(tmp_path, monkeypatch, capsys, new_mlflow_db):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=1, image=(24, 32))
    code = main(["train", "--store", str(store), "--config", "state", "--batch-size", "15", "--workers", "2",
                 *sets(STATE_TINY), "--tracking-uri", f"sqlite:///{new_mlflow_db(tmp_path)}"])  # fmt: skip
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
