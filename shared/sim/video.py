"""Episode videos: the three cameras side by side above a third-person view, as an mp4.

    with EpisodeVideo("episode.mp4", fps=10) as video:
        for each control step:
            video.capture(world)          # renders head, left_wrist, right_wrist and overview

Frames already rendered (e.g. an episode read from the store) go in through ``add_frame``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

import cv2
import imageio.v2 as imageio
import numpy as np

from doorpass.layout import CAMERAS

LABEL_COLOR = (255, 255, 255)


class EpisodeVideo:
    """Writes one episode's frames to ``path`` (H.264 mp4 through imageio-ffmpeg).

    Each video frame is (h_cam + h_overview, 3 * w_cam, 3) uint8: ``head | left_wrist | right_wrist``
    on top, the overview centred below (black bars where it is narrower). Without an overview the
    frame is the camera row alone.
    """

    def __init__(self, path: str | Path, fps: float = 10.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = fps
        self.frames = 0
        self._writer = imageio.get_writer(
            str(self.path), fps=fps, codec="libx264", quality=7, macro_block_size=2, ffmpeg_log_level="error"
        )

    def capture(self, world) -> None:
        """Render the world's three cameras and its overview, and add them as one frame."""
        self.add_frame({camera: world.render(camera) for camera in CAMERAS}, world.render_overview())

    def add_frame(self, cameras: Mapping[str, np.ndarray], overview: np.ndarray | None = None) -> None:
        """Add one frame from camera images (each (H, W, 3) uint8) and an optional overview."""
        missing = [c for c in CAMERAS if c not in cameras]
        if missing:
            raise ValueError(f"frame lacks cameras {missing}; expected {CAMERAS}")
        row = np.concatenate([_labelled(np.asarray(cameras[c]), c) for c in CAMERAS], axis=1)
        if overview is not None:
            row = np.concatenate([row, _centred(np.asarray(overview), row.shape[1])], axis=0)
        self._writer.append_data(row)
        self.frames += 1

    def close(self) -> Path:
        """Finish the file; returns its path."""
        self._writer.close()
        return self.path

    def __enter__(self) -> "EpisodeVideo":
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()


def _labelled(image: np.ndarray, label: str) -> np.ndarray:
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"camera '{label}': expected (H, W, 3) uint8, got {image.shape} {image.dtype}")
    out = np.ascontiguousarray(image).copy()
    cv2.putText(out, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, LABEL_COLOR, 1, cv2.LINE_AA)
    return out


def _centred(image: np.ndarray, width: int) -> np.ndarray:
    h, w = image.shape[:2]
    if w > width:
        image = cv2.resize(image, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
        h, w = image.shape[:2]
    out = np.zeros((h, width, 3), dtype=np.uint8)
    left = (width - w) // 2
    out[:, left : left + w] = image
    return out
