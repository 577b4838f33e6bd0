"""``doorpass gateway serve``: serve a model to one robot over zenoh until stopped (SIGINT, SIGTERM)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from doorpass.services.robot_gateway.gateway import Gateway, GatewayConfig
from doorpass.services.robot_gateway.models import ModelError, ModelSource, ModelSpec
from doorpass.tracking import resolve_tracking_uri
from doorpass.wire import DEFAULT_GATEWAY_ENDPOINT, SessionConfig, check_robot_id

REGISTRY_HTTP_DEFAULTS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_TIMEOUT": "10"}
"""MLflow's HTTP retries and timeout (s) for the gateway unless the environment sets them: with
MLflow's own (7 retries, 120 s) a look at a registry that went away takes minutes; with these about
5 s when the server is down, 35 s when its host does not answer, so status tells the truth soon."""


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass gateway serve``; returns the summary once stopped."""
    robot_id = check_robot_id(args.robot)
    spec = ModelSpec.parse(args.model)
    check_device(args.device)
    for name, value in REGISTRY_HTTP_DEFAULTS.items():
        os.environ.setdefault(name, value)
    tracking_uri = resolve_tracking_uri(args.tracking_uri) if spec.alias is not None else ""
    session = SessionConfig(
        listen=tuple(args.listen or ()),
        connect=tuple(args.connect or ()),
        file=args.config,
        default_listen=(DEFAULT_GATEWAY_ENDPOINT,),
    )
    config = GatewayConfig(
        robot_id, session, watchdog_ms=args.watchdog_ms, prediction_timeout_ms=args.prediction_timeout_ms,
        poll_alias_s=args.poll_alias_s,
    )
    started = time.perf_counter()
    stop = threading.Event()
    with tempfile.TemporaryDirectory(prefix="doorpass-gateway-") as scratch:
        gateway = Gateway(config, ModelSource(spec, tracking_uri, Path(scratch), args.device))
        gateway.open()
        try:
            model = gateway.status()["model"]
            print(
                f"gateway: serving {model['name']} (version {model['version']}) to robot {robot_id} "
                f"on {session.describe()}",
                file=sys.stderr,
                flush=True,
            )
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, lambda *_: stop.set())
            gateway.serve(stop)
            status = gateway.status()
        finally:
            gateway.close()
    return {
        "robot": robot_id,
        "model_uri": args.model,
        "model_version": status["model"]["version"],
        "observations": status["observations"],
        "chunks_sent": status["chunks_sent"],
        "safe_stops_sent": status["safe_stops_sent"],
        "rejected": status["rejected_total"],
        "latency_ms": status["latency_ms"],
        "seconds": time.perf_counter() - started,
    }


def check_device(device: str) -> None:
    """Refuse a ``--device`` that is not ``cpu``, ``cuda`` or ``cuda:N`` of a GPU this machine has."""
    import torch

    try:
        parsed = torch.device(device)
    except RuntimeError:
        raise ModelError(f"--device {device!r}: not a device (cpu, cuda, cuda:N)") from None
    if parsed.type == "cpu":
        return
    if parsed.type != "cuda":
        raise ModelError(f"--device {device!r}: the gateway runs models on cpu or cuda")
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if (parsed.index or 0) >= count:
        raise ModelError(f"--device {device!r}: this machine has {count} CUDA device(s)")
