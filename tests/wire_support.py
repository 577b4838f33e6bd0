"""Helpers of the wire tests (no tests here): tiny saved models, free loopback ports, a real
``doorpass gateway serve`` process, and plain zenoh sessions on loopback."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import torch

from doorpass.policy import make_policy
from doorpass.policy.checkpoint import save_policy
from policy_inputs import random_stats, tiny


def save_tiny_model(folder: Path, kind: str, seed: int = 0, **changes) -> Path:
    """A tiny eval-ready checkpoint of ``kind`` (``state``: no cameras; ``diffusion``: three 24x32
    cameras) with random weights drawn from ``seed``; ``changes`` replace fields of its config."""
    torch.manual_seed(seed)
    config = dataclasses.replace(tiny(kind), **changes)
    save_policy(folder, make_policy(config, random_stats(config, seed)).eval())
    return folder


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def zenoh_session(connect_port: int, config: dict | None = None, scheme: str = "tcp", host: str = "127.0.0.1"):
    """A plain zenoh peer session connected to ``scheme/host:connect_port``; ``config`` (a dict,
    :func:`tls_config`) or multicast scouting off and no listener."""
    import zenoh

    settings = dict(config or {"scouting": {"multicast": {"enabled": False}}, "listen": {"endpoints": []}})
    settings["connect"] = {"endpoints": [f"{scheme}/{host}:{connect_port}"]}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(settings)))


def doorpass_command(args: list[str]) -> list[str]:
    return [sys.executable, "-m", "doorpass.cli", *args]


def quiet_env() -> dict[str, str]:
    return dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MUJOCO_GL="egl")


class GatewayProcess:
    """``doorpass gateway serve`` on ``model`` for ``robot``, listening on a free loopback port."""

    def __init__(self, model: Path | str, robot: str, cwd: Path, extra: list[str] = (), listen: str | None = None) -> None:
        self.port = free_port()
        self.robot = robot
        self.log = cwd / f"gateway-{self.port}.err"
        listen = listen or endpoint(self.port)
        args = ["gateway", "serve", "--model", str(model), "--robot", robot, "--listen", listen.format(port=self.port), *extra, "--json"]
        with open(self.log, "w") as err:
            self.process = subprocess.Popen(
                doorpass_command(args), cwd=cwd, env=quiet_env(), stdout=subprocess.PIPE, stderr=err, text=True
            )

    def wait_ready(self, timeout_s: float = 120.0, session=None) -> None:
        """Until the gateway's liveliness token can be seen (through ``session``, else plain TCP)."""
        own = session is None
        session = zenoh_session(self.port) if own else session
        try:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                if self.process.poll() is not None:
                    raise AssertionError(f"the gateway exited {self.process.returncode}: {self.log.read_text()[-2000:]}")
                replies = session.liveliness().get(f"doorpass/{self.robot}/alive/gateway", timeout=1.0)
                if any(reply.ok is not None for reply in replies):
                    return
                time.sleep(0.3)
            raise AssertionError(f"the gateway did not come up: {self.log.read_text()[-2000:]}")
        finally:
            if own:
                session.close()

    def stop(self) -> dict:
        """SIGTERM, then its JSON summary (it must exit 0)."""
        self.process.send_signal(signal.SIGTERM)
        out, _ = self.process.communicate(timeout=60)
        assert self.process.returncode == 0, self.log.read_text()[-2000:]
        return json.loads(out.strip().splitlines()[-1])

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=30)


def make_certificates(folder: Path, names: list[str]) -> None:
    """A test CA (``ca.crt``) and, per name, ``NAME.key`` / ``NAME.crt`` with common name NAME, for
    ``localhost`` and 127.0.0.1, made by openssl."""
    folder.mkdir(parents=True, exist_ok=True)

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)

    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.crt", "-days", "2",
            "-subj", "/CN=doorpass-test-ca", "-addext", "basicConstraints=critical,CA:TRUE",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    for name in names:
        (folder / f"{name}.ext").write_text(
            "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n"
        )
        openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}")
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial",
                "-out", f"{name}.crt", "-days", "2", "-extfile", f"{name}.ext")


def tls_config(folder: Path, name: str, access_control: dict | None = None) -> dict:
    """A zenoh config (as a dict) for a peer presenting certificate ``name`` and requiring one
    signed by the test CA from its peers (mutual TLS), no endpoints, multicast scouting off."""
    tls = {
        "root_ca_certificate": str(folder / "ca.crt"),
        "enable_mtls": True,
        "listen_private_key": str(folder / f"{name}.key"),
        "listen_certificate": str(folder / f"{name}.crt"),
        "connect_private_key": str(folder / f"{name}.key"),
        "connect_certificate": str(folder / f"{name}.crt"),
    }
    config: dict = {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": []},
        "transport": {"link": {"tls": tls}},
    }
    if access_control is not None:
        config["access_control"] = access_control
    return config
