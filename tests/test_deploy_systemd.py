"""``systemd-analyze verify`` passes on every systemd unit the project ships (``deploy/**/*.service``).

verify also checks that each ``ExecStart`` program exists and is executable, so each unit is
verified in a temporary root (``--root``) laid out as the install steps of ``docs/deploy.md`` lay
out a machine: ``/opt/doorpass/deploy/`` holds a copy of the repository's ``deploy/``, and
``/opt/doorpass/venv/bin/`` the console scripts of an environment with doorpass installed (this
test's own). The root also holds a copy of this machine's system units (``sysinit.target`` ...),
which verify loads as dependencies.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UNITS = sorted((REPO / "deploy").rglob("*.service"))
SYSTEMD_ANALYZE = shutil.which("systemd-analyze")
SYSTEM_UNITS = Path("/usr/lib/systemd/system")
INSTALLED = {
    "/opt/doorpass/deploy/": REPO / "deploy",
    "/opt/doorpass/venv/bin/": Path(sys.executable).parent,
}
"""Where the install steps put the programs units start: install path prefix -> its source here."""

pytestmark = pytest.mark.skipif(SYSTEMD_ANALYZE is None, reason="systemd-analyze is not installed (apt-get install systemd)")


def exec_programs(unit: Path) -> list[str]:
    """The programs of a unit's ``ExecStart=`` lines (less systemd's ``-@:+!`` prefixes)."""
    programs = []
    for line in unit.read_text().splitlines():
        if line.startswith("ExecStart="):
            programs.append(line.removeprefix("ExecStart=").lstrip("-@:+!").split()[0])
    return programs


def install_root(root: Path, units: list[Path]) -> None:
    """Fill ``root`` with the system units, ``units`` in ``/etc/systemd/system`` and their programs."""
    shutil.copytree(SYSTEM_UNITS, root / SYSTEM_UNITS.relative_to("/"), symlinks=True)
    (root / "etc/systemd/system").mkdir(parents=True)
    for unit in units:
        shutil.copy(unit, root / "etc/systemd/system" / unit.name)
        for program in exec_programs(unit):
            prefix = next((p for p in INSTALLED if program.startswith(p)), None)
            assert prefix is not None, f"{unit.name}: ExecStart {program} is not under an install path of docs/deploy.md"
            source = INSTALLED[prefix] / program.removeprefix(prefix)
            assert source.is_file(), f"{unit.name}: ExecStart {program}: nothing installs it ({source} is missing)"
            target = root / program.lstrip("/")
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(source, target)


def verify(root: Path, names: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [SYSTEMD_ANALYZE, "verify", f"--root={root}", "--man=no", *names],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip


def test_the_project_ships_units():
    names = {unit.name for unit in UNITS}
    assert {"doorpass-gateway.service", "mlflow-server.service"} <= names


def test_systemd_analyze_verify_passes_on_every_unit_without_a_warning(tmp_path):
    install_root(tmp_path, UNITS)
    result = verify(tmp_path, [unit.name for unit in UNITS])
    assert result.returncode == 0 and result.stdout + result.stderr == "", result.stdout + result.stderr


def test_verify_catches_a_misspelt_key_and_a_missing_program(tmp_path):
    """The check above can fail: a unit with a typo and one whose program is not installed."""
    gateway = REPO / "deploy/robot/doorpass-gateway.service"
    typo = tmp_path / "typo.service"
    typo.write_text(gateway.read_text().replace("RestartSec=", "RestartSecs="))
    missing = tmp_path / "missing.service"
    missing.write_text(gateway.read_text().replace("/opt/doorpass/venv/bin/doorpass", "/opt/doorpass/venv/bin/doorpas"))
    root = tmp_path / "root"
    install_root(root, [gateway])
    for unit in (typo, missing):
        shutil.copy(unit, root / "etc/systemd/system" / unit.name)
    typo_result, missing_result = verify(root, ["typo.service"]), verify(root, ["missing.service"])
    assert "Unknown key 'RestartSecs'" in typo_result.stderr
    assert missing_result.returncode != 0 and "doorpas is not executable" in missing_result.stderr
