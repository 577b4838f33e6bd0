"""Joining Ray: a running cluster (``--ray-address`` or ``$RAY_ADDRESS``) or a new local one.

Every command that runs on Ray joins through :func:`ray_cluster`. An unreachable address is
refused within seconds (Ray itself would retry for a minute), and Ray 2.61's token authentication
failures become one line saying where the token goes.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from urllib.parse import urlsplit

from doorpass.errors import DoorpassError

REACH_TIMEOUT_S = 3.0
"""How long to wait for a cluster's port to answer before calling the address unreachable."""

ROLLOUT_WORKER_ENV: dict[str, str] = {
    "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    "LP_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
}
"""Environment of the Ray workers that simulate (the collector's and the evaluator's): offscreen GL,
and one thread each (one worker per core)."""

DEFAULT_GCS_PORT = 6379
DEFAULT_CLIENT_PORT = 10001


class RayConnectionError(DoorpassError):
    """Ray could not be started or the given cluster could not be joined."""


def cluster_address(flag: str | None) -> str | None:
    """The address to join: the flag, else ``$RAY_ADDRESS``, else ``None`` (start a local Ray)."""
    return flag or os.environ.get("RAY_ADDRESS") or None


def check_reachable(address: str, default_port: int = DEFAULT_GCS_PORT, what: str = "the Ray cluster") -> None:
    """Raise :class:`RayConnectionError` unless ``address``'s port accepts a TCP connection.

    ``address`` is ``host:port``, ``ray://host:port`` or ``http://host:port``; ``auto`` and
    ``local`` are left to Ray (they name the cluster on this machine).
    """
    if address in ("auto", "local"):
        return
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    default_port = DEFAULT_CLIENT_PORT if parts.scheme == "ray" else default_port
    try:
        host, port = parts.hostname, parts.port or default_port
    except ValueError:
        raise RayConnectionError(f"Ray address '{address}' is not host:port") from None
    if not host:
        raise RayConnectionError(f"Ray address '{address}' is not host:port")
    try:
        with socket.create_connection((host, port), timeout=REACH_TIMEOUT_S):
            pass
    except OSError as error:
        reason = "timed out" if isinstance(error, socket.timeout) else (error.strerror or str(error))
        raise RayConnectionError(f"cannot reach {what} at {address}: {reason}") from None


@contextmanager
def ray_cluster(address: str | None, num_cpus: int) -> Iterator[str]:
    """Join the cluster at ``address`` or start a local Ray with ``num_cpus``; yields the address.

    Reuses a Ray this process already joined (tests, a driver script); shuts down only what it
    started or joined itself.
    """
    import ray

    if ray.is_initialized():
        yield ray.get_runtime_context().gcs_address
        return
    if address:
        check_reachable(address)
    try:
        if address:
            with _native_stderr_held():
                context = ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        else:
            # "local": a new Ray of our own, even where `ray start` left a cluster on this machine
            # (a bare ray.init() would join that one and then refuse num_cpus)
            context = ray.init(
                address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                logging_level=logging.WARNING,
            )
    except ray.exceptions.AuthenticationError:
        raise RayConnectionError(
            f"the Ray cluster at {address} refused this machine's token: copy the head's token "
            "(`ray get-auth-token` on the head) to ~/.ray/auth_token or set RAY_AUTH_TOKEN_PATH"
        ) from None
    except (ConnectionError, TimeoutError, RuntimeError) as error:
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise RayConnectionError(f"cannot start or join {where}: {first_line}") from None
    try:
        yield context.address_info.get("gcs_address") or address or "local"
    finally:
        ray.shutdown()


@contextmanager
def _native_stderr_held() -> Iterator[None]:
    """Hold what Ray's C++ client writes straight to file descriptor 2 while joining a cluster.

    A refused join (a wrong token, say) prints native warnings before Python sees the error, which
    we then say in one line; a join that works gets the held text replayed to stderr.
    """
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        joined = False
        try:
            yield
            joined = True
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if joined:
                held.seek(0)
                sys.stderr.write(held.read().decode(errors="replace"))
