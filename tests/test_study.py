"""``doorpass study``: rows trained as Ray tasks and scored, nested under one parent run with the table."""

from __future__ import annotations

import json

import mlflow.artifacts
import pytest
from mlflow import MlflowClient

from doorpass.cli import main
from train_support import VISUAL_TINY, write_store

pytestmark = pytest.mark.slow


def test_a_row_of_the_table_trains_scores_and_nests_under_the_parent(
    ray_session, tmp_path, monkeypatch, capsys, new_mlflow_db
):
    monkeypatch.chdir(tmp_path)  # the rows' work/ goes where the study runs, not where Ray's workers started
    store = write_store(tmp_path / "store.zarr", episodes=2)  # 48x64 frames, collection seed 0
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    tiny = [item for value in VISUAL_TINY + ["batch_size=4"] for item in ("--set", value)]
    sim = ["--eval-set", "images.height=48", "--eval-set", "images.width=64", "--eval-set", "episode.time_limit=1.0"]
    code = main(["study", "--store", str(store), "--rows", "shared-encoder", "--steps", "2",
                 "--episodes", "1", "--cpus-per-row", "1", *tiny, *sim, "--tracking-uri", tracking_uri, "--json"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err[-3000:]
    summary = json.loads(out.strip().splitlines()[-1])
    assert [r["row"] for r in summary["rows"]] == ["shared-encoder"]
    client = MlflowClient(tracking_uri)
    parent = summary["run_id"]
    for row in summary["rows"]:
        child = client.get_run(row["run_id"])
        assert child.data.tags["mlflow.parentRunId"] == parent
        assert child.data.params["policy.num_train_timesteps"] == "100"
        assert [m.step for m in client.get_metric_history(row["run_id"], "eval/nominal/success_rate")] == [2]
    shared = client.get_run(summary["rows"][0]["run_id"]).data.params["policy.encoder.share_across_cameras"]
    assert shared == "true"
    local = mlflow.artifacts.download_artifacts(run_id=parent, artifact_path="study.json", tracking_uri=tracking_uri)
    table = json.loads(open(local).read())
    assert [r[0] for r in table["data"]] == ["shared-encoder"]
    assert "study/shared-encoder/best_success_rate" in client.get_run(parent).data.metrics
    assert list((tmp_path / "work" / "train").iterdir())  # the row's checkpoints


def test_an_unknown_row_is_refused_in_one_line(tmp_path, capsys):
    store = write_store(tmp_path / "store.zarr", episodes=1)
    code = main(["study", "--store", str(store), "--rows", "smolvla", "--tracking-uri", f"sqlite:///{tmp_path / 'm.db'}"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown study row 'smolvla'" in err and err.count("\n") == 1
