"""Training with several Ray Train workers: each rank's share of every pass, and the command line's
refusals. The two-worker run itself (disjoint shards, the averaged gradient) is checked on the
two-node cluster of ``tests/test_collect_cluster.py``, where its workers are on different nodes."""

from __future__ import annotations

from doorpass.cli import main
from doorpass.services.trainer.config import load_train_config, resolve_policy_config
from doorpass.services.trainer.data import batches, select_episodes, training_windows
from train_support import STATE_TINY, run_cli, sets, window_ids, write_store

WORKERS = 2


def test_every_rank_gets_its_own_share_of_each_pass(tmp_path):
    store = write_store(tmp_path / "store.zarr", episodes=2, image=(24, 32))
    config = load_train_config("state", STATE_TINY)
    windows = training_windows(store, select_episodes(str(store), config).keys, resolve_policy_config(config))
    per_rank = len(windows) // WORKERS // 4  # batches of 4 windows per rank in one pass
    seen = []
    for rank in range(WORKERS):
        stream = batches(windows, 4, 0, 2, seed=3, rank=rank, world_size=WORKERS)
        seen.append([window_ids(next(stream)) for _ in range(per_rank)])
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
