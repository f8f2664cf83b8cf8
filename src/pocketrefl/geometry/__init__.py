"""Camera and light path from the capture alone (locality-aware references).

:func:`estimate_camera` recovers the pinhole camera and the chart's placement from the
capture's homographies; :func:`estimate_light_path` fits the tube's path per frame to the chart
tiles' raw readings; :func:`render_points` renders the line-light model (irradiance and every
reference's specular radiance) at any plane points for that geometry.
"""

from .camera import Camera, estimate_camera
from .light import LightEstimate, ends_from_path, estimate_light_path
from .render import render_points

__all__ = [
    "Camera",
    "estimate_camera",
    "LightEstimate",
    "estimate_light_path",
    "ends_from_path",
    "render_points",
]
