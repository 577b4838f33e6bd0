"""A scene's look applied to the model: geom colours, directional lights, headlight ambient."""

from __future__ import annotations

from typing import TYPE_CHECKING


from doorpass.sim import names
from doorpass.sim.scene import Scene

if TYPE_CHECKING:
    import mujoco  # types only: these parts work on the model's and data's arrays

_COLOURED_GEOMS: dict[str, tuple[str, ...]] = {
    "door": (names.DOOR_LEAF_GEOM,),
    "handle": names.HANDLE_GEOMS,
    "frame": names.FRAME_GEOMS,
    "wall": names.WALL_GEOMS,
    "floor": (names.FLOOR_GEOM,),
}
"""``Scene.<part>_rgb`` -> the geoms drawn in that colour."""


class Appearance:
    """Writes a :class:`Scene`'s colours and lights into ``model`` (no recompiling)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self._geom_ids = {part: [model.geom(n).id for n in geoms] for part, geoms in _COLOURED_GEOMS.items()}
        self._light_ids = [model.light(n).id for n in names.LIGHTS]

    def apply(self, scene: Scene) -> None:
        m = self.model
        for part, geom_ids in self._geom_ids.items():
            m.geom_rgba[geom_ids, :3] = getattr(scene, f"{part}_rgb")
        for i, light_id in enumerate(self._light_ids):
            on = i < len(scene.lights)
            m.light_active[light_id] = on
            if on:
                light = scene.lights[i]
                m.light_dir[light_id] = light.direction
                m.light_diffuse[light_id] = light.diffuse
            else:
                m.light_diffuse[light_id] = 0.0
        m.vis.headlight.ambient[:] = scene.ambient
