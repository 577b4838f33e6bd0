"""Bad input stops training with one line naming the problem, exit code 2, and a FAILED run."""

from __future__ import annotations

import numpy as np
import pytest
from mlflow import MlflowClient

from doorpass.cli import main
from doorpass.data import EpisodeStore, StoreShapes
from doorpass.data.synthetic import synthetic_episode
from doorpass.services.trainer import tracking
from doorpass.tracking import EXPERIMENT_DEFAULT
from train_support import STATE_TINY, VISUAL_TINY, sets, write_store


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    """One sqlite database for the module: creating MLflow's tables costs seconds."""
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


@pytest.fixture()
def tracking_uri(database, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return database


def _fail(capsys, tracking_uri, args):
    """Run ``doorpass train ARGS``; returns its one error line and the FAILED run's error tag."""
    code = main(["train", *args, "--tracking-uri", tracking_uri, "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err and err[-1].startswith("error: "), err
    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name(EXPERIMENT_DEFAULT)
    (run,) = client.search_runs([experiment.experiment_id], order_by=["attributes.start_time DESC"], max_results=1)
    assert run.info.status == "FAILED"
    assert run.data.tags[tracking.ERROR_TAG] == err[-1].removeprefix("error: ")
    return err[-1]


def test_a_missing_or_empty_store_is_refused(tmp_path, capsys, tracking_uri):
    line = _fail(capsys, tracking_uri, ["--store", str(tmp_path / "nowhere.zarr"), "--config", "state"])
    assert "no episode store at" in line
    EpisodeStore.open_for_writing(tmp_path / "empty.zarr", StoreShapes.for_images(24, 32), preset="test")
    line = _fail(capsys, tracking_uri, ["--store", str(tmp_path / "empty.zarr"), "--config", "state"])
    assert "holds 0 successful episodes; training needs at least 1" in line


def test_a_store_too_small_for_one_batch_or_one_window_is_refused(tmp_path, capsys, tracking_uri):
    store = write_store(tmp_path / "small.zarr", episodes=1, steps=12, image=(24, 32))
    line = _fail(capsys, tracking_uri, ["--store", str(store), "--config", "state", "--batch-size", "64", *sets(STATE_TINY)])
    assert "training windows, fewer than one batch of 64" in line
    short = write_store(tmp_path / "short.zarr", episodes=2, steps=4, image=(24, 32))
    line = _fail(capsys, tracking_uri, ["--store", str(short), "--config", "state", *sets(STATE_TINY)])
    assert "long enough for one window of 16 steps" in line


def test_a_store_of_other_image_shapes_is_refused(tmp_path, capsys, tracking_uri):
    store = write_store(tmp_path / "wide.zarr", episodes=2, image=(24, 32))
    line = _fail(capsys, tracking_uri, ["--store", str(store), "--config", "cpu-small", *sets(VISUAL_TINY)])
    assert "24x32 images" in line and "48x64" in line


def test_a_store_with_nan_values_is_refused(tmp_path, capsys, tracking_uri):
    store = EpisodeStore.open_for_writing(tmp_path / "nan.zarr", StoreShapes.for_images(24, 32), preset="test")
    episode = synthetic_episode(0, 0, steps=24, image_size=(24, 32))
    episode.action[5, 3] = np.nan
    store.write(episode)
    line = _fail(capsys, tracking_uri, ["--store", str(tmp_path / "nan.zarr"), "--config", "state", *sets(STATE_TINY)])
    assert "episode c0-e000000" in line and "NaN or infinite 'action' values" in line


def test_a_diverging_run_stops_at_the_step_its_loss_turned_non_finite(tmp_path, capsys, tracking_uri):
    store = write_store(tmp_path / "store.zarr", episodes=2, image=(24, 32))
    args = ["--store", str(store), "--config", "state", "--steps", "50", "--batch-size", "8",
            *sets([*STATE_TINY, "optimizer.lr=1.0e+30", "optimizer.warmup_steps=0"])]  # fmt: skip
    line = _fail(capsys, tracking_uri, args)
    assert "became nan" in line or "became inf" in line
    step = int(line.split(" at step ")[1].split(";")[0])
    assert 1 <= step < 50


def test_a_checkpoint_of_another_preset_is_refused_for_fine_tuning(tmp_path, capsys, tracking_uri):
    store = write_store(tmp_path / "store.zarr", episodes=2, image=(48, 64))
    assert main(["train", "--store", str(store), "--config", "state", "--steps", "2", "--batch-size", "8",
                 *sets(STATE_TINY), "--tracking-uri", tracking_uri, "--json"]) == 0  # fmt: skip
    checkpoint = capsys.readouterr().out.strip().splitlines()[-1]
    import json

    source = json.loads(checkpoint)["checkpoint"] + "/policy"
    line = _fail(capsys, tracking_uri, ["--store", str(store), "--config", "cpu-small", "--init-from", source,
                                        "--lora-rank", "2", *sets(VISUAL_TINY)])  # fmt: skip
    assert "preset 'state'" in line and "the config asks for" in line
