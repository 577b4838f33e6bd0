"""A real two-node Ray cluster on this machine (``ray start --head`` plus a second ``ray start``):
collection, a two-worker training run and an evaluation with workers on both nodes, and Ray Jobs
through the head's dashboard. Every command is the ``doorpass`` CLI in a subprocess joining it with
``--ray-address`` (the steps of docs/deploy.md); that work ran on both nodes is read from the
cluster itself: episodes record their node, and Ray's state API names the node of every training and
evaluation worker.

The cluster gets its own temp dir and ports, so it never meets the suite's ``ray_session``; it is
stopped by signalling the ``ray start --block`` processes this module started (never ``ray stop``,
which would stop every Ray on the machine).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
import torch
from mlflow import MlflowClient

from doorpass.data import EpisodeStore, episode_key
from doorpass.policy.checkpoint import load_policy
from train_support import STATE_TINY, first_step_by_hand, run_here, sets, write_store

pytestmark = pytest.mark.slow

VENV_BIN = str(Path(sys.executable).parent)
DOORPASS = [sys.executable, "-m", "doorpass.cli"]

WAIT_FOR_NODES = textwrap.dedent(
    """
    import sys, time, ray
    from ray.job_submission import JobSubmissionClient
    ray.init(address=sys.argv[1], log_to_driver=False)
    while len([n for n in ray.nodes() if n["Alive"]]) < 2:
        time.sleep(0.2)
    ray.shutdown()
    while True:
        try:
            JobSubmissionClient(sys.argv[2]).list_jobs()
            break
        except Exception:
            time.sleep(0.5)
    """
)


def free_ports(count: int) -> list[int]:
    sockets = [socket.socket() for _ in range(count)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


class TwoNodeCluster:
    def __init__(self) -> None:
        self.temp = tempfile.mkdtemp(prefix="dpray", dir="/tmp")  # short: Ray puts sockets in it
        gcs, dashboard, *agent_ports = free_ports(10)
        self.address = f"127.0.0.1:{gcs}"
        self.dashboard = f"http://127.0.0.1:{dashboard}"
        env = {**os.environ, "PATH": f"{VENV_BIN}:{os.environ.get('PATH', '')}"}
        env.pop("RAY_ADDRESS", None)
        # On SIGTERM a `ray start --block` node first drains, for Ray Serve, up to 30 s by default;
        # nothing here serves, so the nodes stop at once.
        env["RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S"] = "0"
        common = ["--block", "--num-cpus", "1", "--object-store-memory", str(100 * 1024**2),
                  "--node-ip-address", "127.0.0.1"]
        head = [
            "--head", "--port", str(gcs), "--temp-dir", self.temp, "--resources", '{"head_node": 1}',
            "--include-dashboard", "true", "--dashboard-host", "127.0.0.1", "--dashboard-port", str(dashboard),
        ]
        second = ["--address", self.address, "--resources", '{"second_node": 1}']
        self.processes: list[subprocess.Popen] = []
        for index, role in enumerate((head, second)):
            ports = agent_ports[4 * index : 4 * index + 4]
            per_node = [
                "--dashboard-agent-listen-port", str(ports[0]), "--dashboard-agent-grpc-port", str(ports[1]),
                "--metrics-export-port", str(ports[2]), "--runtime-env-agent-port", str(ports[3]),
            ]
            self.processes.append(
                subprocess.Popen(
                    [f"{VENV_BIN}/ray", "start", *role, *common, *per_node],
                    env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                )
            )
            if index == 0:
                time.sleep(3)  # let the head's GCS come up before the second node dials it
        try:
            self._wait_for_nodes()
        except BaseException:
            self.stop()  # a cluster that did not come up leaves no node running
            raise

    def _wait_for_nodes(self) -> None:
        failure = ""
        for _ in range(3):  # on a loaded machine the head's GCS may not answer the first driver in time
            try:
                waited = subprocess.run(
                    [sys.executable, "-c", WAIT_FOR_NODES, self.address, self.dashboard], capture_output=True,
                    text=True, timeout=120,
                )
            except subprocess.TimeoutExpired as timeout:
                failure = f"no answer within {timeout.timeout:.0f} s"
                continue
            if waited.returncode == 0:
                return
            failure = waited.stderr[-2000:]
        raise AssertionError(f"the two-node cluster did not come up: {failure}")

    def stop(self) -> None:
        for process in reversed(self.processes):
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in reversed(self.processes):
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(process.pid, signal.SIGKILL)  # anything of that node still running
            except ProcessLookupError:
                pass
        shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster():
    running = TwoNodeCluster()
    try:
        yield running
    finally:
        running.stop()


def doorpass(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``doorpass ARGS`` in a subprocess (in ``cwd``, where it writes its ``work/`` folder) that joins
    the cluster only through ``--ray-address``."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.pop("RAY_ADDRESS", None)
    return subprocess.run([*DOORPASS, *args], capture_output=True, text=True, timeout=300, env=env, cwd=cwd)


def last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def test_workers_on_both_nodes_fill_one_store(cluster, tmp_path):
    store_path = tmp_path / "demos.zarr"
    # Two rollouts at once on nodes of one CPU each: one runs on each node. Real expert, short episodes.
    run = doorpass(
        "collect", "--store", str(store_path), "--episodes", "4", "--workers", "2", "--seed", "11",
        "--ray-address", cluster.address, "--set", "episode.time_limit=3.0", "--json",
    )
    assert run.returncode == 0, run.stderr
    summary = last_json(run.stdout)
    assert summary["written"] == 4 and summary["nodes"] == 2
    store = EpisodeStore.open(store_path)
    keys = store.keys() + store.keys("failed")
    assert sorted(keys) == [episode_key(11, i) for i in range(4)]
    assert len({store.attrs(key)["collection"]["node_id"] for key in keys}) == 2


def test_without_an_address_a_command_starts_its_own_ray_beside_a_running_cluster(cluster, tmp_path):
    """A cluster that ``ray start`` left on this machine is not joined by a command given no
    address (Ray itself would join it, and then refuse the local Ray's CPU count)."""
    from ray.util.state import list_nodes

    ray_tmp = Path(tempfile.mkdtemp(prefix="dpt", dir="/tmp"))  # short: Ray puts sockets in it
    try:
        (ray_tmp / "ray").mkdir()
        (ray_tmp / "ray" / "ray_current_cluster").write_text(cluster.address)  # where ray start leaves it
        env = dict(os.environ, OMP_NUM_THREADS="1", RAY_TMPDIR=str(ray_tmp))
        env.pop("RAY_ADDRESS", None)
        store_path = tmp_path / "local.zarr"
        run = subprocess.run(
            [*DOORPASS, "collect", "--store", str(store_path), "--episodes", "1", "--workers", "1", "--seed", "5",
             "--set", "episode.time_limit=1.0", "--json"],
            capture_output=True, text=True, timeout=300, env=env,
        )  # fmt: skip
    finally:
        shutil.rmtree(ray_tmp, ignore_errors=True)
    assert run.returncode == 0, run.stderr[-3000:]
    assert last_json(run.stdout)["written"] == 1
    store = EpisodeStore.open(store_path)
    [key] = store.keys() + store.keys("failed")
    cluster_nodes = {node.node_id for node in list_nodes(address=cluster.dashboard)}
    assert len(cluster_nodes) == 2 and store.attrs(key)["collection"]["node_id"] not in cluster_nodes


def test_a_wrong_token_is_refused_in_one_line(cluster, tmp_path):
    run = subprocess.run(
        [*DOORPASS, "collect", "--store", str(tmp_path / "s.zarr"), "--episodes", "1",
         "--ray-address", cluster.address],
        capture_output=True, text=True, timeout=120, env={**os.environ, "RAY_AUTH_TOKEN": "not-the-token"},
    )
    assert run.returncode == 2 and run.stderr.strip().count("\n") == 0, run.stderr
    assert "token" in run.stderr
    assert not (tmp_path / "s.zarr").exists()


def test_jobs_submit_status_and_logs_through_the_dashboard(cluster, tmp_path):
    store_path = tmp_path / "job.zarr"
    # The job's driver runs on the head and joins the cluster through the RAY_ADDRESS Ray gives it.
    submitted = doorpass(
        "jobs", "submit", "--address", cluster.dashboard, "--json",
        "collect", "--store", str(store_path), "--episodes", "2", "--workers", "2", "--seed", "3",
        "--set", "episode.time_limit=2.0", "--json",
    )
    assert submitted.returncode == 0, submitted.stderr
    job_id = last_json(submitted.stdout)["job_id"]

    deadline = time.monotonic() + 120
    while True:
        state = doorpass("jobs", "status", job_id, "--address", cluster.dashboard, "--json")
        assert state.returncode == 0, state.stderr
        status = last_json(state.stdout)["status"]
        if status in ("SUCCEEDED", "FAILED", "STOPPED") or time.monotonic() > deadline:
            break
        time.sleep(1)
    assert status == "SUCCEEDED"

    logs = doorpass("jobs", "logs", job_id, "--address", cluster.dashboard)
    assert logs.returncode == 0, logs.stderr
    summary = json.loads([line for line in logs.stdout.splitlines() if line.startswith("{")][-1])
    store = EpisodeStore.open(store_path)
    assert summary["written"] == 2 and summary["fingerprint"] == store.fingerprint()
    assert sorted(store.keys() + store.keys("failed")) == [episode_key(3, i) for i in range(2)]

    unknown = doorpass("jobs", "status", "raysubmit_nope", "--address", cluster.dashboard)
    assert unknown.returncode == 2 and unknown.stderr.count("\n") == 1


def test_the_evaluator_service_runs_as_a_ray_job_on_the_cluster(cluster, tmp_path, new_mlflow_db):
    """``doorpass jobs submit ... evaluator serve --once``: the job's driver on the head scores a
    checkpoint with actors on the cluster, and records it in MLflow."""
    store = write_store(tmp_path / "store.zarr", episodes=2)
    tracking_uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    train = ["train", "--store", str(store), "--config", "state", "--steps", "2", "--checkpoint-every", "2",
             "--batch-size", "8", *sets(STATE_TINY)]  # fmt: skip
    run_id = run_here(train, tracking_uri, tmp_path)["run_id"]
    submitted = doorpass(
        "jobs", "submit", "--address", cluster.dashboard, "--json",
        "evaluator", "serve", "--once", "--episodes", "2", "--workers", "2", "--seed", "9",
        "--set", "episode.time_limit=1.0", "--tracking-uri", tracking_uri, "--json",
    )  # fmt: skip
    assert submitted.returncode == 0, submitted.stderr
    job_id = last_json(submitted.stdout)["job_id"]
    deadline = time.monotonic() + 180
    while True:
        status = last_json(doorpass("jobs", "status", job_id, "--address", cluster.dashboard, "--json").stdout)["status"]
        if status in ("SUCCEEDED", "FAILED", "STOPPED") or time.monotonic() > deadline:
            break
        time.sleep(1)
    logs = doorpass("jobs", "logs", job_id, "--address", cluster.dashboard).stdout
    assert status == "SUCCEEDED", logs[-3000:]
    assert json.loads([line for line in logs.splitlines() if line.startswith("{")][-1])["scored"] == 1
    history = MlflowClient(tracking_uri).get_metric_history(run_id, "eval/nominal/seed_9/episodes")
    assert [(m.step, m.value) for m in history] == [(2, 2.0)]


def worker_nodes(cluster: TwoNodeCluster, class_name: str) -> set[str]:
    """Node ids of every actor of ``class_name`` the cluster ran (finished ones included)."""
    from ray.util.state import list_actors

    actors = list_actors(address=cluster.dashboard, filters=[("class_name", "=", class_name)], limit=1000)
    return {actor.node_id for actor in actors}


def test_a_two_worker_training_run_and_an_evaluation_each_use_both_nodes(cluster, tmp_path, new_mlflow_db):
    """Ray Train with a worker on each node: each trains on its own shard of every batch, and the
    step uses the two shards' averaged gradient (checked against the gradients computed here, outside
    Ray, from the same weights and shards). The training store is synthetic: only successful expert
    episodes are trained on, and short collected episodes do not pass the door."""
    address = ["--ray-address", cluster.address]
    tracking = ["--tracking-uri", f"sqlite:///{new_mlflow_db(tmp_path)}"]
    train_store = write_store(tmp_path / "train.zarr", episodes=2)
    batch, workers = 16, 2
    run = doorpass("train", "--store", str(train_store), "--config", "state", "--steps", "2",
                   "--checkpoint-every", "1", "--batch-size", str(batch), "--workers", str(workers),
                   *sets(STATE_TINY), *address, *tracking, "--json", cwd=tmp_path)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    trained = last_json(run.stdout)
    assert trained["steps"] == 2 and trained["checkpoint"] is not None
    client = MlflowClient(tracking[1])
    recorded = client.get_run(trained["run_id"])
    assert recorded.info.status == "FINISHED" and recorded.data.params["workers"] == "2"
    assert len(worker_nodes(cluster, "RayTrainWorker")) == 2
    assert [m.step for m in client.get_metric_history(trained["run_id"], "train/loss")] == [1, 2]
    checkpoints = {a.path for a in client.list_artifacts(trained["run_id"], "checkpoints")}
    assert checkpoints == {"checkpoints/step_00000001", "checkpoints/step_00000002"}
    assert load_policy(f"{trained['checkpoint']}/policy").parameter_count() == trained["parameters"]

    losses, grads, shards = first_step_by_hand(train_store, batch, workers, STATE_TINY)
    assert len(shards[0]) == len(shards[1]) == batch // workers and not shards[0] & shards[1]
    averaged = torch.linalg.vector_norm((grads[0] + grads[1]) / 2).item()
    one_rank = torch.linalg.vector_norm(grads[0]).item()
    assert abs(averaged - one_rank) > 0.05 * averaged  # else the check below could not tell them apart
    [logged_norm, _] = client.get_metric_history(trained["run_id"], "train/grad_norm")
    [logged_loss, _] = client.get_metric_history(trained["run_id"], "train/loss")
    assert logged_norm.step == logged_loss.step == 1
    assert logged_norm.value == pytest.approx(averaged, rel=1e-4)
    assert logged_loss.value == pytest.approx(sum(losses) / workers, rel=1e-4)

    run = doorpass("eval", "--run", trained["run_id"], "--episodes", "2", "--workers", "2", "--seed", "23",
                   "--set", "episode.time_limit=1.0", *address, *tracking, "--json", cwd=tmp_path)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    scored = last_json(run.stdout)
    assert scored["episodes"] == 2 and [c["step"] for c in scored["checkpoints"]] == [2]
    assert len(worker_nodes(cluster, "EvaluationWorker")) == 2
    history = client.get_metric_history(trained["run_id"], "eval/nominal/seed_23/episodes")
    assert [(m.step, m.value) for m in history] == [(2, 2.0)]
