"""Progress of long commands: a live bar on a terminal, plain lines (no carriage returns) off one."""

from __future__ import annotations

import fcntl
import io
import os
import pty
import re
import struct
import subprocess
import sys
import termios
import threading
from pathlib import Path

import pytest

from doorpass.progress import ProgressMeter
from train_support import STATE_TINY, sets, write_store


def test_off_a_terminal_a_line_comes_first_then_at_most_one_per_interval_then_the_last():
    log = io.StringIO()  # not a TTY, like a log file
    with ProgressMeter("collect", 5, "episodes", initial=1, every_s=3600, stream=log) as meter:
        for done in range(4):
            meter.advance(note=f"{done + 1} successful")
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 2, log.getvalue()
    assert re.fullmatch(r"collect: 2/5 episodes, 1 successful, [0-9.e+]+ episodes/(s|min), ~\d+ (s|min|h) left", lines[0])
    assert re.fullmatch(r"collect: 5/5 episodes, 4 successful, [0-9.e+]+ episodes/(s|min), done in \d+ s", lines[1])


def test_with_no_interval_every_item_gets_its_line_and_an_unknown_total_shows_no_time_left():
    log = io.StringIO()
    with ProgressMeter("export", None, "episodes", every_s=0, stream=log) as meter:
        for _ in range(3):
            meter.advance()
        meter.message("store grew")
    lines = log.getvalue().splitlines()
    assert [line.split(",")[0] for line in lines] == ["export: 1 episodes", "export: 2 episodes", "export: 3 episodes", "store grew"]
    assert not any("left" in line or "done in" in line for line in lines)


def _train_command(tmp_path: Path, run_name: str) -> list[str]:
    """A 6-step ``doorpass train`` of a tiny state policy; each run name makes a run of its own."""
    store = tmp_path / "store.zarr"
    if not store.exists():
        write_store(store, episodes=2, image=(24, 32))
    return [
        sys.executable, "-m", "doorpass.cli", "train", "--store", str(store), "--config", "state",
        "--steps", "6", "--batch-size", "8", "--checkpoint-every", "6", *sets(STATE_TINY),
        "--run-name", run_name, "--tracking-uri", f"sqlite:///{tmp_path / 'mlflow.db'}",
    ]  # fmt: skip


def _stderr_on_a_terminal(command: list[str], cwd: Path) -> tuple[int, str]:
    """Run ``command`` with stderr on a pseudo-terminal 100 columns wide; its exit code and stderr."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    chunks: list[bytes] = []

    def read() -> None:  # drain as it comes, so a full pty buffer never blocks the command
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the last writer closed
                return
            if not data:
                return
            chunks.append(data)

    env = dict(os.environ, OMP_NUM_THREADS="1")
    process = subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    reader = threading.Thread(target=read)
    reader.start()
    code = process.wait(timeout=180)
    reader.join(timeout=30)
    os.close(master)
    return code, b"".join(chunks).decode(errors="replace")


@pytest.mark.slow  # two training commands: about 8 s of CPU each, mostly imports
def test_train_draws_a_bar_on_a_terminal_and_writes_plain_lines_into_a_log(tmp_path):
    code, on_terminal = _stderr_on_a_terminal(_train_command(tmp_path, "terminal"), tmp_path)
    assert code == 0, on_terminal[-3000:]
    redrawn = [part for part in on_terminal.split("\r") if part.startswith("train:")]
    assert len(redrawn) >= 2, on_terminal[-3000:]  # the bar is redrawn in place
    assert re.search(r"train: 100%\|.*\| 6/6 \[.*(steps/s|s/steps).*loss", on_terminal), on_terminal[-3000:]

    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(_train_command(tmp_path, "log"), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "\r" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("train:")]
    assert re.fullmatch(r"train: 1/6 steps, loss [-0-9.e+]+, [0-9.e+]+ steps/(s|min), ~\d+ (s|min) left", lines[0]), lines
    assert re.fullmatch(r"train: 6/6 steps, loss [-0-9.e+]+, [0-9.e+]+ steps/(s|min), done in \d+ s", lines[-1]), lines
