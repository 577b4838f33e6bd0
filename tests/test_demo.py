"""``doorpass demo``'s choices before its stages run: the frames it collects, and refusals that
write nothing. (The demo itself runs for minutes; its figures are in docs/evaluation.md.)"""

from __future__ import annotations

import pytest

from doorpass.cli import main
from doorpass.demo import CAMERALESS_FRAMES, _frame_size


def test_a_cameraless_preset_collects_small_frames_and_a_visual_one_the_sim_presets():
    height, width = CAMERALESS_FRAMES
    assert _frame_size("state") == ["--set", f"images.height={height}", "--set", f"images.width={width}"]
    assert _frame_size("cpu-small") == []


@pytest.mark.parametrize(
    "flag, value, expected",
    [("--preset", "nope", "unknown sim preset 'nope'"), ("--config", "nope", "unknown train preset 'nope'")],
)
def test_an_unknown_preset_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys, flag, value, expected):
    workdir = tmp_path / "demo"
    assert main(["demo", "--workdir", str(workdir), flag, value]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1, err
    assert not workdir.exists()
