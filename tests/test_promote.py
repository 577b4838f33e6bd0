"""``doorpass promote`` on a tiny real training run: export, registry, the gate, the alias.

A tiny ``state`` run (real trainer, real sqlite MLflow, real Ray, the real simulator with short
episodes) as in tests/test_eval.py; its store is the int8 calibration store.
"""

from __future__ import annotations

import json

import pytest
from mlflow import MlflowClient

from doorpass.cli import main
from train_support import STATE_TINY, run_here, sets, write_store

SHORT = ["--set", "episode.time_limit=2.0"]
"""Episodes of 20 control steps: the loop runs, nothing passes the door."""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, new_mlflow_db):
    folder = tmp_path_factory.mktemp("promote")
    store = write_store(folder / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{new_mlflow_db(folder)}"
    args = ["train", "--store", str(store), "--config", "state", "--steps", "2", "--checkpoint-every", "2",
            "--batch-size", "8", *sets(STATE_TINY)]  # fmt: skip
    summary = run_here(args, tracking_uri, folder)
    return summary["run_id"], tracking_uri, folder


def _promote(capsys, tracking_uri, *args):
    code = main(["promote", *args, "--tracking-uri", tracking_uri, "--episodes", "1", "--seed", "81", *SHORT, "--json"])
    out, err = capsys.readouterr()
    return code, out, err


def _registry_state(tracking_uri):
    client = MlflowClient(tracking_uri)
    models = client.search_registered_models()
    return [(m.name, dict(m.aliases), [(v.version, dict(v.tags)) for v in client.search_model_versions(f"name = '{m.name}'")])
            for m in models]  # fmt: skip


def test_a_version_that_clears_the_gate_gets_the_alias_and_one_below_it_does_not(ray_session, tiny_run, capsys):
    run_id, tracking_uri, _ = tiny_run
    code, out, err = _promote(capsys, tracking_uri, "--run", run_id, "--name", "door", "--min-success", "0")
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["promoted"] is True and summary["precision"] == "int8" and summary["version"] == "1"
    assert summary["model_uri"] == "models:/door/1" and summary["alias"] == "production"
    assert summary["episodes"] == 1 and summary["run_id"] == run_id and summary["previous_version"] is None
    client = MlflowClient(tracking_uri)
    aliased = client.get_model_version_by_alias("door", "production")
    assert str(aliased.version) == "1" and aliased.run_id == run_id
    tags = aliased.tags
    assert tags["doorpass.promote.gate"] == "passed" and tags["doorpass.promote.precision"] == "int8"
    assert tags["doorpass.promote.episodes"] == "1" and tags["doorpass.promote.seed"] == "81"
    assert float(tags["doorpass.promote.chunk_latency_p50_ms"]) > 0
    assert float(tags["doorpass.promote.chunk_latency_p99_ms"]) >= float(tags["doorpass.promote.chunk_latency_p50_ms"])
    # the int8 artifact was checked against PyTorch on store windows (a 2-step policy: no bound to hold)
    assert float(tags["doorpass.promote.max_abs_error"]) >= float(tags["doorpass.promote.mean_abs_error"]) > 0
    assert "0/1 episodes passed" in aliased.description and "alias 'production' moved here" in aliased.description
    files = {f.path for f in client.list_artifacts(run_id, "deployments/step_00000002-int8")}
    assert "deployments/step_00000002-int8/deployment.json" in files

    # the registered artifact is what doorpass eval scores through models:/
    code, out, err = main_eval(capsys, tracking_uri, "--model", "models:/door@production")
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["episodes"] == 1

    # a gate above what this policy reaches: registered, tagged failing, the alias stays on version 1
    code, out, err = _promote(capsys, tracking_uri, "--run", run_id, "--name", "door", "--quantize", "fp32",
                              "--min-success", "0.9")  # fmt: skip
    error = err.strip().splitlines()[-1]  # after the evaluation's progress line
    assert code == 2 and error.startswith("error: fp32 deployment of run")
    assert "0/1 episodes passed (success rate 0.00" in error and "below the gate 0.90" in error
    assert "alias 'production' left at version 1" in error
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["promoted"] is False and summary["version"] == "2" and summary["precision"] == "fp32"
    assert str(client.get_model_version_by_alias("door", "production").version) == "1"
    failing = client.get_model_version("door", "2")
    assert failing.tags["doorpass.promote.gate"] == "failed" and failing.tags["doorpass.promote.min_success"] == "0.9"
    assert {f.path for f in client.list_artifacts(run_id, "deployments")} >= {
        "deployments/step_00000002-int8", "deployments/step_00000002-fp32"
    }

    # bf16: the merged weights as a checkpoint inside the artifact, scored on PyTorch, checked on the store
    code, out, err = _promote(capsys, tracking_uri, "--run", run_id, "--name", "door-bf16", "--quantize", "bf16",
                              "--min-success", "0")  # fmt: skip
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["promoted"] is True and summary["precision"] == "bf16" and summary["agreement"]["windows"] > 0
    files = {f.path for f in client.list_artifacts(run_id, "deployments/step_00000002-bf16/policy")}
    assert "deployments/step_00000002-bf16/policy/policy.json" in files
    assert client.get_model_version_by_alias("door-bf16", "production").tags["doorpass.promote.precision"] == "bf16"


def main_eval(capsys, tracking_uri, *args):
    code = main(["eval", *args, "--tracking-uri", tracking_uri, "--episodes", "1", "--seed", "82", *SHORT, "--json"])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--run", "0" * 32, "--name", "door"], "no MLflow run"),
        (["--run", "EMPTY", "--name", "door"], "has no checkpoint yet"),
        (["--run", "RUN", "--name", "door", "--checkpoint", "7"], "has no checkpoint at step 7 (it has: 2)"),
        (["--run", "RUN", "--name", "door", "--checkpoint", "best"], "has no evaluated checkpoint yet"),
        (["--run", "RUN", "--name", "no/slashes"], "--name 'no/slashes': a model name is"),
        (["--run", "RUN", "--name", "door", "--alias", "v2"], "--alias 'v2': an alias is"),
        (["--run", "RUN", "--name", "door", "--min-success", "1.5"], "must be between 0 and 1"),
        (["--run", "RUN", "--name", "door", "--seed", "0"], "evaluation seed 0 is a collection seed"),
        (["--run", "RUN", "--name", "door", "--store", "/no/such.zarr"], "calibration store /no/such.zarr does not exist"),
    ],
)
def test_bad_input_is_one_line_and_leaves_the_registry_unchanged(tiny_run, empty_run, capsys, args, message):
    run_id, tracking_uri, _ = tiny_run
    named = {"RUN": run_id, "EMPTY": empty_run}
    args = [named.get(a, a) for a in args]
    before = _registry_state(tracking_uri), _deployments(tracking_uri, run_id)
    code = main(["promote", *args, "--tracking-uri", tracking_uri, "--episodes", "1", *SHORT, "--json"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and message in err and err.count("\n") == 1, err
    assert (_registry_state(tracking_uri), _deployments(tracking_uri, run_id)) == before


def _deployments(tracking_uri, run_id):
    return sorted(a.path for a in MlflowClient(tracking_uri).list_artifacts(run_id, "deployments"))


@pytest.fixture(scope="module")
def empty_run(tiny_run):
    _, tracking_uri, _ = tiny_run
    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name("doorpass-train").experiment_id
    return client.create_run(experiment, run_name="empty").info.run_id
