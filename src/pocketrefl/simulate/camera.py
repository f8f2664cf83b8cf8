"""The fixed phone camera: a pinhole with a look-at pose (method.md §1, conventions.md).

Camera frame: x right, y down, z forward (right-handed). A world point ``X`` maps to
``p = R (X - eye)`` and to pixels ``(f p_x / p_z + cx, f p_y / p_z + cy)``; pixel (col, row) has
its centre at ``(col + 0.5, row + 0.5)`` (image origin at the top-left corner of the top-left
pixel).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError
from .._shared.validation import as_vectors

__all__ = ["Camera", "default_camera", "look_at_rotation", "GROUP_SPAN", "DEFAULT_EYE_MM"]

#: Fraction of the image width the target + chart group spans with the default camera.
GROUP_SPAN = 0.6
#: The default camera's distance along +Y from the group's centre and its height (mm).
DEFAULT_EYE_MM = (400.0, 500.0)


def look_at_rotation(eye: ArrayLike, target: ArrayLike, up: ArrayLike) -> NDArray[np.float64]:
    """World → camera rotation (rows: right, down, forward) for a camera at ``eye`` looking at
    ``target`` with image-up towards ``up`` (need not be orthogonal to the view)."""
    eye = np.asarray(eye, float)
    fwd = np.asarray(target, float) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, float))
    n = np.linalg.norm(right)
    if n < 1e-9:
        raise InputError(
            "the up vector is parallel to the view direction", field="up", value=list(up)
        )
    right /= n
    down = np.cross(fwd, right)
    return np.stack([right, down, fwd])


@dataclass
class Camera:
    """A pinhole camera.

    Parameters
    ----------
    width, height
        Image size in pixels.
    focal_px
        Focal length in pixels (square pixels).
    eye, target
        Position and look-at point (world mm).
    up
        Direction that appears upwards in the image (default −Y: the far side, conventions.md).
    principal
        Principal point (px); default the image centre ``(width/2, height/2)``.
    """

    width: int
    height: int
    focal_px: float
    eye: NDArray[np.float64]
    target: NDArray[np.float64]
    up: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))
    principal: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        self.eye = np.asarray(self.eye, float).reshape(3)
        self.target = np.asarray(self.target, float).reshape(3)
        self.up = np.asarray(self.up, float).reshape(3)
        if not (self.focal_px > 0 and np.isfinite(self.focal_px)):
            raise InputError("focal length must be positive", field="focal_px", value=self.focal_px)
        if self.eye[2] <= 0:
            raise InputError(
                "the camera must be above the plane Z = 0", field="eye", value=self.eye.tolist()
            )
        if self.principal is None:
            self.principal = np.array([self.width / 2.0, self.height / 2.0])
        self.principal = np.asarray(self.principal, float).reshape(2)
        self.R = look_at_rotation(self.eye, self.target, self.up)

    @property
    def K(self) -> NDArray[np.float64]:
        """3 × 3 intrinsic matrix."""
        cx, cy = self.principal
        return np.array([[self.focal_px, 0, cx], [0, self.focal_px, cy], [0, 0, 1.0]])

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Pixel positions of world points, ``(N, 3)`` mm → ``(N, 2)`` px."""
        X = as_vectors(points, "points")
        p = (X - self.eye) @ self.R.T
        if np.any(p[:, 2] <= 0):
            raise InputError("a point lies behind the camera", field="points")
        return p[:, :2] / p[:, 2:3] * self.focal_px + self.principal

    def rays(self, px: ArrayLike) -> NDArray[np.float64]:
        """Unit world directions of the rays through pixel positions ``(N, 2)`` → ``(N, 3)``."""
        q = as_vectors(px, "px", dim=2)
        d = np.empty((len(q), 3))
        d[:, :2] = (q - self.principal) / self.focal_px
        d[:, 2] = 1.0
        d = d @ self.R
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def intersect_plane(self, px: ArrayLike) -> NDArray[np.float64]:
        """World points ``(N, 3)`` where the rays through ``px`` meet Z = 0 (NaN: no hit)."""
        d = self.rays(px)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -self.eye[2] / d[:, 2]
        t = np.where(t > 0, t, np.nan)
        return self.eye + t[:, None] * d

    def pixel_centers(self) -> NDArray[np.float64]:
        """``(H * W, 2)`` centres of all pixels, row-major."""
        c, r = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        return np.stack([c.ravel(), r.ravel()], axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": "pinhole",
            "width": int(self.width),
            "height": int(self.height),
            "focal_px": float(self.focal_px),
            "principal_px": [float(v) for v in self.principal],
            "K": self.K.tolist(),
            "eye_mm": self.eye.tolist(),
            "look_at_mm": self.target.tolist(),
            "up": self.up.tolist(),
            "R_world_to_camera": self.R.tolist(),
            "camera_frame": "x right, y down, z forward; pixel centres at +0.5",
        }


def default_camera(
    scene: Any,
    width: int = 1280,
    height: int = 720,
    *,
    distance_y: float = DEFAULT_EYE_MM[0],
    height_mm: float = DEFAULT_EYE_MM[1],
    span: float = GROUP_SPAN,
) -> Camera:
    """The default camera of conventions.md for a :class:`~pocketrefl.simulate.scene.Scene`.

    At ``(x_c, distance_y, height_mm)`` looking at ``(x_c, 0, 0)``, image up towards −Y, the
    focal length chosen so that the target + chart group spans ``span`` of the image width.
    """
    xc = scene.x_center
    eye = np.array([xc, distance_y, height_mm])
    look = np.array([xc, 0.0, 0.0])
    unit = Camera(width, height, 1.0, eye, look, principal=np.zeros(2))
    p = unit.project(scene.group_corners_world())
    extent = p[:, 0].max() - p[:, 0].min()
    return Camera(width, height, span * width / extent, eye, look)
