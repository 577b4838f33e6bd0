"""Episode videos: three cameras side by side plus the third-person view, written as mp4."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest

from doorpass.layout import CAMERAS
from doorpass.sim import DoorWorld, draw_scene, load_sim_config
from doorpass.sim.video import EpisodeVideo


def test_episode_video_has_one_frame_per_step_with_all_views(tmp_path):
    config = load_sim_config("paper")
    world = DoorWorld(config)
    world.reset(draw_scene(config, 2))
    path = tmp_path / "episode.mp4"
    with EpisodeVideo(path, fps=config.control.control_hz) as video:
        for _ in range(6):
            world.apply_action(world.hold_action())
            world.step()
            video.capture(world)
    world.close()
    frames = [frame for frame in imageio.get_reader(str(path))]
    assert len(frames) == 6
    h, w = config.images.height, config.images.width
    assert frames[0].shape == (h + config.images.video_height, 3 * w, 3)
    assert frames[0][:h].std() > 1.0 and frames[0][h:].std() > 1.0


def test_episode_video_refuses_a_frame_missing_a_camera(tmp_path):
    image = np.zeros((180, 240, 3), np.uint8)
    with EpisodeVideo(tmp_path / "bad.mp4") as video:
        with pytest.raises(ValueError, match="right_wrist"):
            video.add_frame({c: image for c in CAMERAS[:2]})
        video.add_frame({c: image for c in CAMERAS})
    assert video.frames == 1
