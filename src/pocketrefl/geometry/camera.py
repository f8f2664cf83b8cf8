"""The camera and the chart's placement from the capture's homographies alone.

World frame (docs/conventions.md): Z up, the target in the plane Z = 0 centred at the origin,
its millimetre frame ``x_mm = X + W/2``, ``y_mm = Y + H/2``. The camera is a pinhole with square
pixels and its principal point at the image centre; its focal length comes from the target
homography (Zhang 2000: the columns ``r1``, ``r2`` of ``K⁻¹ H`` are orthogonal and of equal
norm), its pose from ``K⁻¹ H``. The chart (in the same plane) is placed by back-projecting its
four corners onto Z = 0 and fitting a 2D rigid transform.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError
from ..capture.geometry import apply_homography, as_resolution

__all__ = ["Camera", "estimate_camera", "MAX_FOCAL_IMAGE_RATIO"]

MAX_FOCAL_IMAGE_RATIO = 50.0
"""A focal length above this many image widths means the view is too close to fronto-parallel
for the homography to fix it (the constraints then hold for any f)."""


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera over the plane Z = 0, and where the chart lies in that plane.

    Attributes
    ----------
    focal_px
        Focal length, pixels (square pixels).
    principal_px
        ``(2,)`` principal point, pixels (the image centre ``(W/2, H/2)``).
    R, t
        ``(3, 3)`` rotation and ``(3,)`` translation, world → camera: ``Xc = R Xw + t``
        (camera x right, y down in the image, z forward).
    image_shape
        ``(H, W)`` of the frames.
    size_mm
        ``(2,)`` target width and height ``(W, H)``, mm.
    chart_R2, chart_t2
        ``(2, 2)`` and ``(2,)``: chart mm → world ``(X, Y)``, ``xy = chart_R2 @ mm + chart_t2``.
    chart_fit_rms_mm
        RMS distance between the back-projected chart corners and the fitted rigid placement
        (mm); large values mean the two homographies disagree (bad corners).
    """

    focal_px: float
    principal_px: NDArray[np.float64]
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    image_shape: tuple[int, int]
    size_mm: NDArray[np.float64]
    chart_R2: NDArray[np.float64]
    chart_t2: NDArray[np.float64]
    chart_fit_rms_mm: float = field(default=0.0)

    @property
    def eye(self) -> NDArray[np.float64]:
        """``(3,)`` camera centre, world mm: ``-R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def K(self) -> NDArray[np.float64]:
        """``(3, 3)`` intrinsic matrix."""
        f = self.focal_px
        return np.array(
            [[f, 0.0, self.principal_px[0]], [0.0, f, self.principal_px[1]], [0.0, 0.0, 1.0]]
        )

    def project(self, Xw: ArrayLike) -> NDArray[np.float64]:
        """Image pixels ``(n, 2)`` of world points ``(n, 3)`` (or ``(n, 2)``: on Z = 0)."""
        X = np.atleast_2d(np.asarray(Xw, dtype=np.float64))
        if X.shape[1] == 2:
            X = np.c_[X, np.zeros(len(X))]
        if X.shape[1] != 3:
            raise InputError("world points must be (n, 2) or (n, 3)", field="Xw", value=X.shape)
        Xc = X @ self.R.T + self.t
        return Xc[:, :2] / Xc[:, 2:] * self.focal_px + self.principal_px

    def backproject(self, px: ArrayLike) -> NDArray[np.float64]:
        """World ``(X, Y)`` ``(n, 2)`` on Z = 0 seen at image pixels ``px`` ``(n, 2)``."""
        p = np.atleast_2d(np.asarray(px, dtype=np.float64))
        d = np.c_[(p - self.principal_px) / self.focal_px, np.ones(len(p))] @ self.R
        eye = self.eye
        s = -eye[2] / d[:, 2]
        return (eye[None] + s[:, None] * d)[:, :2]

    def chart_to_world(self, xy_mm: ArrayLike) -> NDArray[np.float64]:
        """World ``(X, Y)`` ``(n, 2)`` of chart millimetre coordinates ``(n, 2)``."""
        return np.atleast_2d(np.asarray(xy_mm, dtype=np.float64)) @ self.chart_R2.T + self.chart_t2

    def target_to_world(self, xy_mm: ArrayLike) -> NDArray[np.float64]:
        """World ``(X, Y)`` of target millimetre coordinates: ``(x_mm - W/2, y_mm - H/2)``."""
        return np.atleast_2d(np.asarray(xy_mm, dtype=np.float64)) - 0.5 * self.size_mm

    def texel_points(
        self,
        resolution: int | tuple[int, int],
        rows: ArrayLike | None = None,
        cols: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """World ``(X, Y)`` of the texel centres of a rectified ``(R_y, R_x)`` map.

        Texel ``(r, c)`` is at ``x_mm = (c + 0.5) W / R_x``, ``y_mm = (r + 0.5) H / R_y``
        (conventions.md). ``rows`` / ``cols`` select a sub-grid (default: all).

        Returns
        -------
        ``(len(rows), len(cols), 2)`` float64, world mm.
        """
        ry, rx = as_resolution(resolution)
        r = np.arange(ry) if rows is None else np.asarray(rows, dtype=np.float64).reshape(-1)
        c = np.arange(rx) if cols is None else np.asarray(cols, dtype=np.float64).reshape(-1)
        W, H = self.size_mm
        x = (c + 0.5) * W / rx - 0.5 * W
        y = (r + 0.5) * H / ry - 0.5 * H
        out = np.empty((len(y), len(x), 2))
        out[..., 0] = x[None, :]
        out[..., 1] = y[:, None]
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "focal_px": float(self.focal_px),
            "principal_px": self.principal_px.tolist(),
            "eye_mm": self.eye.tolist(),
            "R_world_to_camera": self.R.tolist(),
            "t": self.t.tolist(),
            "image_shape": list(self.image_shape),
            "chart_R2": self.chart_R2.tolist(),
            "chart_t2": self.chart_t2.tolist(),
            "chart_fit_rms_mm": float(self.chart_fit_rms_mm),
        }


def _inverse_f2(Hc: NDArray[np.float64]) -> float:
    """Least-squares ``1/f²`` from ``r1 · r2 = 0`` and ``|r1| = |r2|`` of ``K⁻¹ Hc`` (``Hc``:
    world → pixels relative to the principal point); 0 when the constraints say nothing about
    f (a fronto-parallel view)."""
    h1, h2 = Hc[:, 0], Hc[:, 1]
    A = np.array(
        [h1[0] * h2[0] + h1[1] * h2[1], (h1[0] ** 2 + h1[1] ** 2) - (h2[0] ** 2 + h2[1] ** 2)]
    )
    b = np.array([-h1[2] * h2[2], -(h1[2] ** 2 - h2[2] ** 2)])
    return float(A @ b / (A @ A)) if A @ A > 0 else 0.0


def _pose(Hc: NDArray[np.float64], f: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    Ki = np.diag([1.0 / f, 1.0 / f, 1.0])
    r1, r2, t = Ki @ Hc[:, 0], Ki @ Hc[:, 1], Ki @ Hc[:, 2]
    s = 2.0 / (np.linalg.norm(r1) + np.linalg.norm(r2))
    r1, r2, t = r1 * s, r2 * s, t * s
    if t[2] < 0:  # the plane lies in front of the camera
        r1, r2, t = -r1, -r2, -t
    U, _, Vt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], axis=1))
    R = U @ Vt
    if np.linalg.det(R) < 0:  # pragma: no cover - the cross product keeps it proper
        R = U @ np.diag([1.0, 1.0, -1.0]) @ Vt
    return R, t


def _rigid2d(
    a: NDArray[np.float64], b: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares rotation and translation with ``b ≈ R a + t`` (Kabsch, no reflection)."""
    ma, mb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((b - mb).T @ (a - ma))
    R = U @ np.diag([1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return R, mb - R @ ma


def _homography(h: Any, name: str) -> NDArray[np.float64]:
    H = np.asarray(h, dtype=np.float64)
    if H.shape != (3, 3) or not np.isfinite(H).all() or abs(np.linalg.det(H)) < 1e-300:
        raise InputError(
            f"the {name} homography is missing or singular",
            field=f"samples.{name}_homography",
            value=None if H.shape != (3, 3) else H.round(6).tolist(),
            hint="Check the capture's corners_px (four distinct corners in the frame order "
            "(0, 0), (W, 0), (W, H), (0, H))",
        )
    return H


def estimate_camera(samples: Any, chart: Any) -> Camera:
    """The camera and the chart's placement from a sampled capture's homographies.

    Parameters
    ----------
    samples
        :class:`pocketrefl.capture.sample.Samples`: ``target_homography`` and
        ``chart_homography`` (mm → px), ``size_mm`` (target ``(W, H)``) and ``image_shape``.
    chart
        :class:`pocketrefl.chart.Chart` (its ``size_mm``).

    Returns
    -------
    Camera

    Raises
    ------
    InputError
        When the focal length cannot be recovered (a view too close to fronto-parallel, or
        corners that no pinhole camera with a centred principal point explains).
    """
    Ht = _homography(samples.target_homography, "target")
    Hch = _homography(samples.chart_homography, "chart")
    h_img, w_img = (int(v) for v in samples.image_shape[:2])
    size = np.asarray(samples.size_mm, dtype=np.float64).reshape(2)
    principal = np.array([w_img / 2.0, h_img / 2.0])
    C = np.array([[1.0, 0.0, -principal[0]], [0.0, 1.0, -principal[1]], [0.0, 0.0, 1.0]])
    Sh = np.array([[1.0, 0.0, size[0] / 2], [0.0, 1.0, size[1] / 2], [0.0, 0.0, 1.0]])
    Hw = C @ Ht @ Sh  # world (X, Y) on Z = 0 -> pixels relative to the principal point
    Hw = Hw / np.linalg.norm(Hw)
    inv_f2 = _inverse_f2(Hw)
    f = 1.0 / np.sqrt(inv_f2) if inv_f2 > 0 else np.inf
    if not (np.isfinite(f) and f < MAX_FOCAL_IMAGE_RATIO * max(w_img, h_img)):
        raise InputError(
            "the focal length cannot be recovered from the target homography: the view is "
            "(close to) fronto-parallel or the corners are inconsistent",
            field="samples.target_homography",
            value=None if not np.isfinite(f) else round(float(f), 1),
            hint="Film the target obliquely (about 30-60 degrees from the normal, as the "
            "paper's setup), or check target.corners_px",
        )
    R, t = _pose(Hw, f)
    cam = Camera(f, principal, R, t, (h_img, w_img), size, np.eye(2), np.zeros(2))
    if not cam.eye[2] > 0:
        raise InputError(
            "the recovered camera lies below the target plane",
            field="samples.target_homography",
            hint="Check the order of target.corners_px: (0, 0), (W, 0), (W, H), (0, H)",
        )
    cw, chh = np.asarray(chart.size_mm, dtype=np.float64)
    cm = np.array([[0.0, 0.0], [cw, 0.0], [cw, chh], [0.0, chh]])
    pw = cam.backproject(apply_homography(Hch, cm))
    R2, t2 = _rigid2d(cm, pw)
    rms = float(np.sqrt(np.mean(np.sum((cm @ R2.T + t2 - pw) ** 2, axis=1))))
    return Camera(f, principal, R, t, (h_img, w_img), size, R2, t2, rms)
