"""A real ``mlflow server`` (sqlite + artifact destination), a short training run logged to it over
HTTP, its REST API read back, and the run's and the experiment's pages rendered by headless Chromium
in the UI's model-training view: the page the app built (``--dump-dom`` once its scripts ran) must
name the run and its metrics. The training experiment's kind tag is checked on sqlite as well.

Also a script, to keep screenshots of the pages and look at them::

    .venv/bin/python tests/test_train_mlflow_ui.py OUT_DIR      # writes OUT_DIR/run-*.png

The browser part is skipped, saying so, only where no ``chromium`` is installed
(``apt-get install -y chromium``); the server, training and REST checks always run.
"""

from __future__ import annotations

import json
import os
from html.parser import HTMLParser
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import urllib.parse
import urllib.request
from contextlib import contextmanager
from pathlib import Path

import pytest
from mlflow import MlflowClient

sys.path.insert(0, str(Path(__file__).parent))
from doorpass import tracking  # noqa: E402
from mlflow_support import wait_healthy  # noqa: E402
from train_support import VISUAL_TINY, sets, write_store  # noqa: E402

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
    "--window-size=1500,1000", "--virtual-time-budget=25000",
]  # fmt: skip


@contextmanager
def mlflow_server(folder: Path):
    """``mlflow server`` on a free loopback port; yields its URL; stops its process group after."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [
        sys.executable, "-m", "mlflow", "server",
        "--backend-store-uri", f"sqlite:///{folder / 'mlflow.db'}",
        "--artifacts-destination", str(folder / "artifacts"),
        "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
    ]  # fmt: skip
    # No job runner (GenAI jobs, several more Python processes): doorpass runs none, as deploy/mlflow says.
    env = dict(os.environ, MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false")
    log = open(folder / "server.log", "w")
    server = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(url, server, folder / "server.log")
        yield url
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
        log.close()


def rest(url: str, endpoint: str, **query) -> dict:
    with urllib.request.urlopen(f"{url}{endpoint}?{urllib.parse.urlencode(query)}", timeout=10) as response:
        return json.loads(response.read())


def train_against(url: str, folder: Path) -> dict:
    """``doorpass train`` (cpu-small, tiny) for 12 steps against the server; returns its summary."""
    store = write_store(folder / "store.zarr", episodes=2)
    command = [
        sys.executable, "-m", "doorpass.cli", "train", "--store", str(store), "--config", "cpu-small",
        "--steps", "12", "--batch-size", "8", "--checkpoint-every", "6", *sets(VISUAL_TINY),
        "--tracking-uri", url, "--json",
    ]  # fmt: skip
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(command, cwd=folder, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def check_rest(url: str, run_id: str) -> dict:
    """The run as the REST API shows it: finished, with loss history and checkpoint artifacts, in an
    experiment marked as model training."""
    run = rest(url, "/api/2.0/mlflow/runs/get", run_id=run_id)["run"]
    assert run["info"]["status"] == "FINISHED"
    experiment = rest(url, "/api/2.0/mlflow/experiments/get", experiment_id=run["info"]["experiment_id"])
    tags = {t["key"]: t["value"] for t in experiment["experiment"]["tags"]}
    assert tags[tracking.EXPERIMENT_KIND_TAG] == tracking.EXPERIMENT_KIND_TRAINING
    history = rest(url, "/api/2.0/mlflow/metrics/get-history", run_id=run_id, metric_key="train/loss")["metrics"]
    assert [m["step"] for m in history] == list(range(1, 13))
    files = rest(url, "/api/2.0/mlflow/artifacts/list", run_id=run_id, path="checkpoints/step_00000012/policy")
    assert {Path(f["path"]).name for f in files["files"]} == {"policy.json", "model.safetensors", "ema.safetensors"}
    return run


def screenshot(page: str, target: Path, profile: Path) -> Path:
    """Chromium's headless screenshot of ``page`` at ``target``."""
    command = [shutil.which("chromium"), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--screenshot={target}", page]
    subprocess.run(command, capture_output=True, timeout=120, check=True)
    return target


class _Texts(HTMLParser):
    """The text nodes of a page, stripped, outside ``<script>`` and ``<style>``."""

    def __init__(self) -> None:
        super().__init__()
        self.texts: list[str] = []
        self._skip = 0

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self._skip += tag in ("script", "style")

    def handle_endtag(self, tag: str) -> None:
        self._skip -= tag in ("script", "style")

    def handle_data(self, data: str) -> None:
        if not self._skip and data.strip():
            self.texts.append(data.strip())


def rendered_texts(page: str, profile: Path) -> list[str]:
    """The text nodes of ``page`` as the app rendered it in headless Chromium (its DOM, not the HTML)."""
    command = [shutil.which("chromium"), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--dump-dom", page]
    done = subprocess.run(command, capture_output=True, text=True, timeout=180, check=True)
    parser = _Texts()
    parser.feed(done.stdout)
    return parser.texts


def run_pages(url: str, run: dict) -> dict[str, str]:
    """The run's overview, its metric charts and its experiment's runs, in the model-training view."""
    overview = tracking.ui_page(url, run["info"]["experiment_id"], run["info"]["run_id"])
    charts = overview.replace("?", "/model-metrics?")
    return {"overview": overview, "metrics": charts, "experiment": tracking.ui_page(url, run["info"]["experiment_id"])}


TRAINING_VIEW_ONLY = "Model registry"
GENAI_VIEW_ONLY = "Observability"
"""Entries of the UI's sidebar that only its training view, or only its GenAI view, shows."""


@pytest.mark.slow
def test_the_ui_shows_the_training_run_by_name_with_its_metrics(tmp_path, new_mlflow_db):
    new_mlflow_db(tmp_path)  # the server's database
    with mlflow_server(tmp_path) as url:
        summary = train_against(url, tmp_path)
        run = check_rest(url, summary["run_id"])
        if shutil.which("chromium") is None:
            pytest.skip("chromium is not installed: server, training and REST checked, browser not opened")
        pages = run_pages(url, run)
        overview = rendered_texts(pages["overview"], tmp_path / "profile-overview")
        experiment = rendered_texts(pages["experiment"], tmp_path / "profile-experiment")
    run_name = run["info"]["run_name"]
    assert run_name.startswith("cpu-small-")
    for name, texts in (("overview", overview), ("experiment", experiment)):
        assert TRAINING_VIEW_ONLY in texts and GENAI_VIEW_ONLY not in texts, f"{name}: not the training view: {texts[:40]}"
        assert run_name in texts, f"{name}: no run {run_name}: {texts[:80]}"
    metrics = [m["key"] for m in run["data"]["metrics"]]
    assert "train/loss" in metrics and set(metrics) <= set(overview), f"metrics {metrics} not all in the overview"


def test_the_training_experiment_is_marked_as_model_training(tmp_path, monkeypatch, new_mlflow_db):
    uri = f"sqlite:///{new_mlflow_db(tmp_path)}"
    client = MlflowClient(uri)
    created = tracking.experiment_id(uri)
    assert client.get_experiment(created).tags[tracking.EXPERIMENT_KIND_TAG] == tracking.EXPERIMENT_KIND_TRAINING

    unmarked = client.create_experiment("made-elsewhere")  # e.g. by `mlflow experiments create`
    monkeypatch.setenv("MLFLOW_EXPERIMENT_NAME", "made-elsewhere")
    assert tracking.experiment_id(uri) == unmarked
    assert client.get_experiment(unmarked).tags[tracking.EXPERIMENT_KIND_TAG] == tracking.EXPERIMENT_KIND_TRAINING

    chosen = client.create_experiment("marked-by-its-user", tags={tracking.EXPERIMENT_KIND_TAG: "finetuning"})
    monkeypatch.setenv("MLFLOW_EXPERIMENT_NAME", "marked-by-its-user")
    assert tracking.experiment_id(uri) == chosen
    assert client.get_experiment(chosen).tags[tracking.EXPERIMENT_KIND_TAG] == "finetuning"


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".").resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch, mlflow_server(Path(scratch)) as server_url:
        result = train_against(server_url, Path(scratch))
        run_info = check_rest(server_url, result["run_id"])
        for page_name, address in run_pages(server_url, run_info).items():
            print(screenshot(address, out / f"run-{page_name}.png", Path(scratch) / f"profile-{page_name}"), address)
