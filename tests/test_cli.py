"""The ``doorpass`` command: help, one-line errors, honest 'not built yet'."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from doorpass.cli import build_parser, main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "doorpass.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_every_design_command():
    result = run_cli("--help")
    assert result.returncode == 0
    for command in ("demo", "expert", "collect", "dataset", "train", "eval", "evaluator", "promote",
                    "gateway", "robot", "jobs"):
        assert f"    {command}" in result.stdout


def test_building_the_command_line_imports_no_heavy_library():
    """Every sub-command registers without torch, MuJoCo, Ray or MLflow: ``--help`` stays fast."""
    probe = ("import sys; from doorpass.cli import build_parser; build_parser(); "
             "print(sorted(m for m in ('torch', 'mujoco', 'ray', 'mlflow') if m in sys.modules))")  # fmt: skip
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def _leaf_commands(parser, prefix=()):
    """Every runnable sub-command path, e.g. ("dataset", "info")."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _leaf_commands(sub, prefix + (name,))
            return
    yield prefix


@pytest.mark.parametrize("path", sorted(set(_leaf_commands(build_parser()))))
def test_every_subcommand_has_help(path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*path, "--help"])
    assert exit_info.value.code == 0
    assert "usage: doorpass" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, names",
    [
        (["collect", "--store", "x", "--episodes", "-3"], "--episodes"),
        (["collect", "--store", "x", "--episodes", "three"], "--episodes"),
        (["collect", "--episodes", "3"], "--store"),
        (["expert", "--seed", "-1"], "--seed"),
        (["train", "--store", "x", "--steps", "0"], "--steps"),
        (["no-such-command"], "no-such-command"),
    ],
)
def test_bad_input_is_one_line_naming_the_problem(args, names):
    result = run_cli(*args)
    assert result.returncode != 0
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert names in lines[0]
    assert result.stdout == ""


def test_promote_needs_a_model_name(capsys):
    code = main(["promote", "--run", "abc", "--json"])
    assert code != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--name" in err


def test_summary_is_last_line_json(capsys):
    from doorpass.commandline import print_summary

    print_summary({"episodes": 3, "success_rate": 0.5}, as_json=True)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert json.loads(last) == {"episodes": 3, "success_rate": 0.5}
