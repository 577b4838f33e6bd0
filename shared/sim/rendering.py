"""The world's cameras as images: offscreen renderers made on first use.

MuJoCo picks its OpenGL backend when it is first imported, from ``MUJOCO_GL``. This module is the
one place that chooses for doorpass: offscreen EGL unless the user set ``MUJOCO_GL`` (``osmesa``,
``glfw``, ...). The world imports it before MuJoCo, so a process that builds a world renders
headless; importing ``doorpass`` or its configuration modules sets nothing.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402

from doorpass.layout import CAMERAS  # noqa: E402
from doorpass.sim import names  # noqa: E402
from doorpass.sim.config import ImageConfig  # noqa: E402


class Cameras:
    """Renders the observation cameras and the overview of one model.

    Rendering contexts are created on first use, so make this (and the world) inside the worker
    process: a renderer made before a fork deadlocks the children.
    """

    def __init__(self, model: mujoco.MjModel, images: ImageConfig):
        self.model = model
        self.images = images
        self._renderer: mujoco.Renderer | None = None
        self._video_renderer: mujoco.Renderer | None = None

    def render(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        """(height, width, 3) uint8 image of an observation camera (``head``, ``left_wrist``, ``right_wrist``)."""
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.images.height, self.images.width)
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render()

    def render_overview(self, data: mujoco.MjData) -> np.ndarray:
        """(video_height, video_width, 3) uint8 third-person view for videos."""
        if self._video_renderer is None:
            self._video_renderer = mujoco.Renderer(self.model, self.images.video_height, self.images.video_width)
        self._video_renderer.update_scene(data, camera=names.OVERVIEW_CAMERA)
        return self._video_renderer.render()

    def close(self) -> None:
        for renderer in (self._renderer, self._video_renderer):
            if renderer is not None:
                renderer.close()
        self._renderer = self._video_renderer = None
