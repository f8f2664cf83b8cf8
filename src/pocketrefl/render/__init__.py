"""Renderers for previews and comparisons.

* :func:`render`: the data-driven SVBRDF (Eq. 3) on a plane, cylinder or sphere through a
  pinhole camera, under a point light, the tube or an environment (``renderer``);
* :func:`render_map` / :func:`side_by_side`: a texel-grid view under a point light (``flat``),
  used by the demo to compare a ground truth with a reconstruction.
"""

from .flat import NOVEL_CAMERA_MM, NOVEL_LIGHT_MM, render_map, side_by_side, texel_geometry
from .lights import Environment, PointLight, TubeLight, load_environment, sky
from .renderer import render, write_image
from .scene import Camera, make_surface

__all__ = [
    "NOVEL_CAMERA_MM",
    "NOVEL_LIGHT_MM",
    "Camera",
    "Environment",
    "PointLight",
    "TubeLight",
    "load_environment",
    "make_surface",
    "render",
    "render_map",
    "side_by_side",
    "sky",
    "texel_geometry",
    "write_image",
]
