"""Everything Mitsuba: variant set-up, the light field and coded capture sensors, scenes,
the render cache.

>>> from lfsim.render import render_lightfield, render_capture   # doctest: +SKIP
>>> lf = render_lightfield("cards", views=5, size=(120, 68), spp=16)  # doctest: +SKIP
>>> cap = render_capture("cards", "random", views=5, size=(120, 68), spp=16)  # doctest: +SKIP
"""

from __future__ import annotations

from .core import camera, disparity, render_capture, render_lightfield
from .scenes import Scene, get_scene, scene_names

__all__ = ["render_lightfield", "render_capture", "camera", "disparity",
           "Scene", "get_scene", "scene_names"]
