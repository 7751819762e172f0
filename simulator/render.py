"""Cheap offscreen rendering for the simulator: persistent renderers, one per image size.

Rendering is software EGL on the CPU here, so every costly effect is off: no shadows, reflections,
skybox, fog or haze, and no multi-sampling (``offsamples="0"`` in the model). Renderers are made
on first use and kept, so a frame costs one scene update and one rasterisation.
"""

from __future__ import annotations

import os

# Headless by design; setdefault leaves an explicit choice (e.g. osmesa) alone. It must happen
# before mujoco is first imported, which picks its GL backend at import time.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

_EFFECTS_OFF = (
    mujoco.mjtRndFlag.mjRND_SHADOW,
    mujoco.mjtRndFlag.mjRND_REFLECTION,
    mujoco.mjtRndFlag.mjRND_SKYBOX,
    mujoco.mjtRndFlag.mjRND_FOG,
    mujoco.mjtRndFlag.mjRND_HAZE,
)
_MAX_SCENE_GEOMS = 2000
MIN_IMAGE_SIDE = 8
MAX_IMAGE_SIDE = 2048


def check_image_size(field: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{field}={value!r}: must be an integer number of pixels")
    if not MIN_IMAGE_SIDE <= int(value) <= MAX_IMAGE_SIDE:
        raise ValueError(
            f"{field}={value}: must be between {MIN_IMAGE_SIDE} and {MAX_IMAGE_SIDE} pixels"
        )
    return int(value)


class RendererPool:
    """Renders named cameras of one model at any size, keeping one renderer per (width, height)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self._model = model
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._option = mujoco.MjvOption()
        # Sensor sites, rangefinder rays and other decorations are not part of what a camera sees.
        self._option.sitegroup[:] = 0
        self._option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0
        self._option.flags[mujoco.mjtVisFlag.mjVIS_CONTACTPOINT] = 0
        self._option.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE] = 0

    def _renderer(self, width: int, height: int) -> mujoco.Renderer:
        key = (width, height)
        renderer = self._renderers.get(key)
        if renderer is None:
            # The offscreen buffer is allocated from these values when the context is created;
            # sizing it to this renderer keeps the software rasteriser from clearing a larger one.
            self._model.vis.global_.offwidth = width
            self._model.vis.global_.offheight = height
            renderer = mujoco.Renderer(self._model, height=height, width=width, max_geom=_MAX_SCENE_GEOMS)
            for flag in _EFFECTS_OFF:
                renderer.scene.flags[flag] = 0
            self._renderers[key] = renderer
        return renderer

    def render(self, data: mujoco.MjData, camera: str, width: int, height: int) -> np.ndarray:
        """(height, width, 3) uint8 RGB of ``camera``; ``data`` must be forward-computed."""
        renderer = self._renderer(width, height)
        renderer.update_scene(data, camera=camera, scene_option=self._option)
        image: np.ndarray = renderer.render()
        return image

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
