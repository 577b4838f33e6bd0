"""``doorpass expert``: the expert alone from the command line, its JSON summary and its errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from doorpass.expert.stages.machine import STAGES
from doorpass.seeding import TUNING_SEEDS

SEED = 6
"""Collection seed of the episodes here, one the expert was never tuned on."""


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL="egl", OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-m", "doorpass.cli", "expert", *args], capture_output=True, text=True, timeout=300, env=env
    )


def test_summary_reports_success_failures_and_statistics(tmp_path: Path):
    assert SEED not in TUNING_SEEDS
    video = tmp_path / "first.mp4"
    result = run_cli(
        "--episodes", "2", "--seed", str(SEED), "--set", "episode.time_limit=4", "--video", str(video), "--json"
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["successes"] == 0 and summary["success_rate"] == 0.0
    assert summary["seed"] == SEED
    # 4 s is too short to get through: each failure says where and why
    assert summary["failures"] == {"approach: time limit of 4 s": 2}
    assert summary["failures_by_stage"] == {"approach": 2}
    assert summary["failed_indices"] == [0, 1]
    assert summary["episode_seconds"]["max"] <= 4.0 + 1e-9
    for key in ("joint_limit_events", "collision_events", "max_lateral_slip", "recoveries", "seconds"):
        assert key in summary
    assert summary["max_lateral_slip"] < 0.05
    assert summary["max_contact_force"] == 0.0  # nothing of the robot reached the door in 4 s
    assert video.is_file() and video.stat().st_size > 1000


def test_summary_counts_recoveries_by_stage_and_cause():
    # a push far stronger than the scenario's shuts the door under the hands: the expert starts again
    result = run_cli(
        "--scenario", "disturbance", "--episodes", "2", "--seed", str(SEED), "--set", "episode.time_limit=20",
        "--set", "disturbance.force=[200, 250]", "--json",
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    causes = summary["recovery_causes"]
    assert summary["recoveries"] >= 2
    assert sum(causes.values()) == summary["recoveries"]
    assert all(cause.split(": ", 1)[0] in STAGES and ": " in cause for cause in causes)


def test_unknown_scenario_is_one_line_and_exit_2():
    result = run_cli("--episodes", "1", "--scenario", "windy", "--json")
    assert result.returncode == 2
    assert "unknown scenario 'windy'" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_unknown_override_is_refused():
    result = run_cli("--episodes", "1", "--set", "door.colour=red")
    assert result.returncode == 2
    assert "door.colour" in result.stderr
