"""The gateway keeps serving the version it loaded while the registry is away, and says so.

A real ``mlflow server`` (sqlite, served artifacts) holds the registered model; a real ``doorpass
gateway serve`` follows its alias over HTTP; the test stops the server mid-serve, then starts it
again on the same port.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mlflow_support import wait_healthy
from test_gateway import Robot
from wire_support import GatewayProcess, free_port, save_tiny_model

ROBOT = "offline-r1"


class MlflowServer:
    """``mlflow server`` on loopback ``port`` (sqlite backend, artifacts served), in its own process
    group so that :meth:`stop` ends it and its workers."""

    def __init__(self, folder: Path, port: int) -> None:
        self.folder, self.port = folder, port
        self.url = f"http://127.0.0.1:{port}"
        self.process: subprocess.Popen | None = None

    def start(self) -> None:
        command = [
            sys.executable, "-m", "mlflow", "server",
            "--backend-store-uri", f"sqlite:///{self.folder / 'mlflow.db'}",
            "--artifacts-destination", str(self.folder / "artifacts"),
            "--host", "127.0.0.1", "--port", str(self.port), "--workers", "1",
        ]  # fmt: skip
        # No job runner: it starts several more Python processes this test has no use for.
        env = dict(os.environ, MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false")
        with open(self.folder / "server.log", "a") as log:
            self.process = subprocess.Popen(
                command, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
            )
        wait_healthy(self.url, self.process, self.folder / "server.log")

    def stop(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        os.killpg(self.process.pid, signal.SIGTERM)
        try:
            self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()


@pytest.mark.slow
def test_the_gateway_keeps_serving_its_version_while_the_registry_is_away_and_says_so(tmp_path, new_mlflow_db):
    from mlflow import MlflowClient

    new_mlflow_db(tmp_path)  # the server's database
    server = MlflowServer(tmp_path, free_port())
    gateway = robot = None
    try:
        server.start()
        registry = MlflowClient(tracking_uri=server.url, registry_uri=server.url)
        run_id = registry.create_run(registry.create_experiment("gateway-offline")).info.run_id
        registry.log_artifacts(run_id, str(save_tiny_model(tmp_path / "model", "state")), "policy")
        registry.create_registered_model("door")
        version = str(registry.create_model_version("door", f"runs:/{run_id}/policy", run_id).version)
        registry.set_registered_model_alias("door", "production", version)

        gateway = GatewayProcess("door@production", ROBOT, tmp_path, ["--poll-alias-s", "0.5", "--tracking-uri", server.url])
        gateway.wait_ready()
        robot = Robot(gateway.port, session=4004, robot=ROBOT, cameras=())
        seq = iter(range(1, 1000))

        def served_by() -> str:
            return robot.version_serving(next(seq))

        status = robot.status()
        assert (status["registry_reachable"], status["registry_error"]) == (True, None)
        assert served_by() == version

        server.stop()
        status = robot.status_until(lambda s: s["registry_reachable"] is False)
        assert "does not answer" in status["registry_error"] and server.url in status["registry_error"]
        assert status["model"]["version"] == version and status["model_update"] is None
        assert served_by() == version

        server.start()  # the gateway looks (and fails) again meanwhile: still one line in its log
        status = robot.status_until(lambda s: s["registry_reachable"] is True)
        assert status["registry_error"] is None and status["model"]["version"] == version
    finally:
        if robot is not None:
            robot.close()
        summary = gateway.stop() if gateway is not None else None
        server.stop()
    assert summary["model_version"] == version and summary["chunks_sent"] == 2
    log = gateway.log.read_text().splitlines()
    assert len([line for line in log if "registry unreachable, still serving version" in line]) == 1, log
    assert len([line for line in log if "registry reachable again" in line]) == 1, log
