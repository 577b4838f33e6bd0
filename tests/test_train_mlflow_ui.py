"""A real ``mlflow server`` (sqlite + artifact destination), a short training run logged to it over
HTTP, its REST API read back, and the run's page opened in headless Chromium.

Also a script, to keep the screenshots and look at them::

    .venv/bin/python tests/test_train_mlflow_ui.py OUT_DIR      # writes OUT_DIR/run-*.png

The browser part is skipped, saying so, only where no ``chromium`` is installed
(``apt-get install -y chromium``); the server, training and REST checks always run.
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
import time
import urllib.parse
import urllib.request
from contextlib import contextmanager
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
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
    log = open(folder / "server.log", "w")
    server = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as response:
                    if response.read().strip() == b"OK":
                        break
            except OSError:
                pass
            if server.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"mlflow server did not come up: {(folder / 'server.log').read_text()[-2000:]}")
            time.sleep(0.5)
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
    """The run as the REST API shows it: finished, with loss history and checkpoint artifacts."""
    run = rest(url, "/api/2.0/mlflow/runs/get", run_id=run_id)["run"]
    assert run["info"]["status"] == "FINISHED"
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


def run_pages(url: str, run: dict) -> dict[str, str]:
    base = f"{url}/#/experiments/{run['info']['experiment_id']}/runs/{run['info']['run_id']}"
    return {"overview": base, "metrics": f"{base}/model-metrics"}


@pytest.mark.slow
def test_the_ui_server_shows_a_training_run(tmp_path):
    with mlflow_server(tmp_path) as url:
        summary = train_against(url, tmp_path)
        run = check_rest(url, summary["run_id"])
        if shutil.which("chromium") is None:
            pytest.skip("chromium is not installed: server, training and REST checked, browser not opened")
        for name, page in run_pages(url, run).items():
            shot = screenshot(page, tmp_path / f"run-{name}.png", tmp_path / f"profile-{name}")
            assert shot.stat().st_size > 20_000, f"the {name} page rendered nearly empty"


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else ".").resolve()
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch, mlflow_server(Path(scratch)) as server_url:
        result = train_against(server_url, Path(scratch))
        run_info = check_rest(server_url, result["run_id"])
        for page_name, address in run_pages(server_url, run_info).items():
            print(screenshot(address, out / f"run-{page_name}.png", Path(scratch) / f"profile-{page_name}"), address)
