"""Waiting for a real ``mlflow server`` process that a test started."""

from __future__ import annotations

import subprocess
import time
import urllib.request
from pathlib import Path


def wait_healthy(url: str, server: subprocess.Popen, log_path: Path, timeout: float = 240) -> None:
    """Return once ``url``'s ``/health`` answers ``OK``; fail with the server's log if ``server``
    exits first or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as response:
                if response.read().strip() == b"OK":
                    return
        except OSError:
            pass
        if server.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"mlflow server did not come up: {log_path.read_text()[-3000:]}")
        time.sleep(0.5)
