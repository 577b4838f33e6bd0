"""``doorpass eval`` on a tiny real training run: the paper's protocol as MLflow records it.

A tiny ``state`` run (real trainer, real sqlite MLflow) trained on synthetic episodes of collection
seed 0, scored in the real simulator on Ray with short episodes (``--set episode.time_limit``).
"""

from __future__ import annotations

import json

import mlflow.artifacts
import pytest
from mlflow import MlflowClient

from doorpass.cli import main
from doorpass.seeding import EVALUATION_SEED_DEFAULT
from doorpass.services.evaluator.records import scored_tag
from doorpass.services.evaluator.sources import EvaluationError, select_steps
from doorpass.tracking import COLLECTION_SEEDS_TAG, LAST_STEP_TAG
from train_support import STATE_TINY, VISUAL_TINY, run_here, sets, write_store

SHORT = ["--set", "episode.time_limit=2.0"]
"""Evaluation episodes of 20 control steps: enough to exercise the loop, quick on two cores."""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, new_mlflow_db):
    folder = tmp_path_factory.mktemp("eval")
    store = write_store(folder / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{new_mlflow_db(folder)}"
    args = ["train", "--store", str(store), "--config", "state", "--steps", "4", "--checkpoint-every", "2",
            "--batch-size", "8", *sets(STATE_TINY)]  # fmt: skip
    summary = run_here(args, tracking_uri, folder)
    return summary["run_id"], tracking_uri, folder


def _eval(capsys, tracking_uri, *args):
    code = main(["eval", *args, "--tracking-uri", tracking_uri, "--json"])
    out, err = capsys.readouterr()
    return code, out, err


def test_every_checkpoint_is_scored_at_its_training_step(ray_session, tiny_run, capsys):
    run_id, tracking_uri, _ = tiny_run
    code, out, err = _eval(
        capsys, tracking_uri, "--run", run_id, "--checkpoint", "all", "--episodes", "2", "--workers", "2",
        "--videos", *SHORT,
    )  # fmt: skip  (the default seed: the series that picks the run's best checkpoint)
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["episodes"] == 4 and summary["run_id"] == run_id and summary["seed"] == EVALUATION_SEED_DEFAULT
    assert [c["step"] for c in summary["checkpoints"]] == [2, 4]
    assert "eval step 4 nominal: 2/2 episodes" in err  # the progress line
    client = MlflowClient(tracking_uri)
    run = client.get_run(run_id)
    for name in ("success_rate", "handle_turned_rate", "unlatched_rate", "mean_max_door_angle",
                 "breaking_collisions", "chunk_latency_p50_ms", "chunk_latency_p99_ms", "episodes"):  # fmt: skip
        history = client.get_metric_history(run_id, f"eval/nominal/{name}")
        assert sorted(m.step for m in history) == [2, 4], name
    assert run.data.metrics["best_success_rate"] == summary["best_success_rate"]
    assert run.data.tags["doorpass.eval.best_step"] in ("2", "4")
    for step in (2, 4):
        record = json.loads(run.data.tags[scored_tag("nominal", step)])
        assert record["status"] == "done" and record["seed"] == EVALUATION_SEED_DEFAULT and record["episodes"] == 2
        files = {f.path for f in client.list_artifacts(run_id, f"eval/step_{step:08d}/nominal")}
        assert f"eval/step_{step:08d}/nominal/outcomes.json" in files
        # a 2 s episode cannot pass the door: the failure's video is logged, no success's
        assert f"eval/step_{step:08d}/nominal/failure.mp4" in files
    local = mlflow.artifacts.download_artifacts(
        run_id=run_id, artifact_path="eval/step_00000004/nominal/outcomes.json", tracking_uri=tracking_uri
    )
    outcomes = json.loads(open(local).read())
    assert [e["index"] for e in outcomes["episodes"]] == [0, 1]
    assert all(e["failure"] == "timeout" and len(e["chunk_seconds"]) >= 2 for e in outcomes["episodes"])
    # now that checkpoints were scored, --checkpoint best names one; scored on held-out scenes (another
    # seed), it is a series of its own: the protocol's records and the best stay as they were
    best_step = int(run.data.tags["doorpass.eval.best_step"])
    code, out, err = _eval(capsys, tracking_uri, "--run", run_id, "--checkpoint", "best", "--episodes", "1",
                           "--seed", "79", *SHORT)  # fmt: skip
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["checkpoints"][0]["step"] == best_step
    after = client.get_run(run_id)
    assert [m.step for m in client.get_metric_history(run_id, "eval/nominal/seed_79/success_rate")] == [best_step]
    assert sorted(m.step for m in client.get_metric_history(run_id, "eval/nominal/success_rate")) == [2, 4]
    assert json.loads(after.data.tags[scored_tag("nominal/seed_79", best_step)])["seed"] == 79
    assert json.loads(after.data.tags[scored_tag("nominal", best_step)])["seed"] == EVALUATION_SEED_DEFAULT
    assert after.data.metrics["best_success_rate"] == run.data.metrics["best_success_rate"]
    assert after.data.tags["doorpass.eval.best_step"] == str(best_step)


def test_best_refuses_a_run_scored_only_elsewhere_and_names_what_it_has(tmp_path, new_mlflow_db):
    """Held-out scenes (another seed) never choose the best checkpoint; asked for it, the error says
    which evaluations the run has and which would choose it."""
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    client = MlflowClient(tracking_uri)
    experiment = client.create_experiment("scored-elsewhere", artifact_location=(tmp_path / "artifacts").as_uri())
    run_id = client.create_run(experiment).info.run_id
    client.log_metric(run_id, "eval/nominal/seed_79/success_rate", 0.5, step=2)
    client.log_metric(run_id, "eval/wide-nominal/success_rate", 0.0, step=2)
    expected = (
        rf"default seed \({EVALUATION_SEED_DEFAULT}\) \(its evaluations so far, which do not choose it: "
        r"nominal/seed_79, wide-nominal\); evaluate those or give a step"
    )
    with pytest.raises(EvaluationError, match=expected):
        select_steps(client.get_run(run_id), [2, 4], "best")


def test_evaluation_seeds_must_differ_from_the_training_datas(ray_session, tiny_run, capsys):
    run_id, tracking_uri, _ = tiny_run
    run = MlflowClient(tracking_uri).get_run(run_id)
    assert json.loads(run.data.tags[COLLECTION_SEEDS_TAG]) == [0]
    code, out, err = _eval(capsys, tracking_uri, "--run", run_id, "--seed", "0", *SHORT)
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0 and "evaluation seed 0 is a collection seed" in err
    after = MlflowClient(tracking_uri).get_run(run_id).data
    assert (after.metrics, after.tags) == (run.data.metrics, run.data.tags)


def test_a_denoising_steps_sweep_is_logged_apart_with_its_table_and_plot(ray_session, tiny_run, capsys):
    run_id, tracking_uri, _ = tiny_run
    code, out, err = _eval(
        capsys, tracking_uri, "--run", run_id, "--checkpoint", "4", "--episodes", "1", "--denoise-steps", "3,1",
        "--seed", "78", *SHORT,
    )  # fmt: skip
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert [c["denoise_steps"] for c in summary["checkpoints"]] == [3, 1]
    client = MlflowClient(tracking_uri)
    for steps in (3, 1):
        history = client.get_metric_history(run_id, f"eval/nominal/ddim_{steps}/seed_78/success_rate")
        assert [m.step for m in history] == [4]
    folder = "eval/step_00000004/nominal/seed_78"
    files = {f.path for f in client.list_artifacts(run_id, folder)}
    assert {f"{folder}/denoise_sweep.json", f"{folder}/denoise_sweep.png"} <= files
    local = mlflow.artifacts.download_artifacts(
        run_id=run_id, artifact_path=f"{folder}/denoise_sweep.json", tracking_uri=tracking_uri
    )
    table = json.loads(open(local).read())
    assert table["columns"][0] == "denoise_steps" and [row[0] for row in table["data"]] == [1, 3]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--run", "0" * 32], "no MLflow run"),
        (["--model", "/no/such/folder"], "--model /no/such/folder: not a checkpoint folder"),
        (["--run", "RUN", "--checkpoint", "7"], "has no checkpoint at step 7 (it has: 2, 4)"),
        (["--run", "RUN", "--scenario", "upside_down"], "unknown scenario 'upside_down'"),
        (["--run", "EMPTY"], "has no checkpoint yet"),
        (["--run", "BROKEN"], "is not readable JSON"),
        (["--run", "RUN", "--denoise-steps", "200"], "num_inference_steps (200) must be in [1, num_train_timesteps = 100]"),
    ],
)
def test_bad_input_is_one_line_and_changes_nothing(ray_session, tiny_run, broken_runs, capsys, args, message):
    run_id, tracking_uri, _ = tiny_run
    named = {"RUN": run_id, **broken_runs}
    args = [named.get(a, a) for a in args]
    client = MlflowClient(tracking_uri)
    runs = [run_id, *broken_runs.values()]
    before = [client.get_run(r).data for r in runs]
    code, out, err = _eval(capsys, tracking_uri, *args, "--episodes", "1", *SHORT)
    assert code == 2 and out == "" and message in err and err.count("\n") == 1, err
    after = [client.get_run(r).data for r in runs]
    assert [(d.metrics, d.tags) for d in after] == [(d.metrics, d.tags) for d in before]


@pytest.fixture(scope="module")
def broken_runs(tiny_run):
    """Runs in the same MLflow: ``EMPTY`` with no checkpoint, ``BROKEN`` whose checkpoint is damaged."""
    _, tracking_uri, folder = tiny_run
    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name("doorpass-train").experiment_id
    empty = client.create_run(experiment, run_name="empty").info.run_id
    broken = client.create_run(experiment, run_name="broken").info.run_id
    damaged = folder / "damaged" / "policy"
    damaged.mkdir(parents=True)
    (damaged / "policy.json").write_text("{not json")
    client.log_artifacts(broken, str(damaged), "checkpoints/step_00000002/policy")
    client.set_tag(broken, LAST_STEP_TAG, "2")
    return {"EMPTY": empty, "BROKEN": broken}


def test_a_checkpoint_whose_cameras_the_preset_does_not_render_is_refused(ray_session, tmp_path, capsys, new_mlflow_db):
    """A visual policy trained on 48x64 frames cannot drive the paper preset's 180x240 cameras."""
    store = write_store(tmp_path / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    args = ["train", "--store", str(store), "--config", "cpu-small", "--steps", "2", "--batch-size", "4",
            *sets(VISUAL_TINY)]  # fmt: skip
    run_id = run_here(args, tracking_uri, tmp_path)["run_id"]
    code, out, err = _eval(capsys, tracking_uri, "--run", run_id, *SHORT)
    assert code == 2 and out == ""
    assert "does not fit sim preset 'paper'" in err and "gives 180x240 frames" in err, err
