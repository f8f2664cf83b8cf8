"""The tube's path per frame from the chart tiles' readings (the capture alone).

The chart tiles have known BRDFs and, with the :class:`~.camera.Camera`, known positions; each
frame's tile readings therefore fix where the tube was. The model fitted here is the *raw
ratio* of every specular tile ``j`` to the Lambertian tile ``L``, before any ambient
subtraction (the sampler's linear robust means ``v``; ``o`` those of the light-off frame):

``u_j,c(t) = d_L,c v_j,c(t) / v_L,c(t)``
``≈ d_L,c (g_j rad_j,c(t) + β_c o_j,c) / (rad_L,c(t) + β_c o_L,c)``

``rad`` is the model radiance of the tile for I0 = 1 (robust mean over the tile's sample
points, as the sampler's), ``g_j`` a gain per tile (model scale) and ``β_c = 1 / (I0 e(1)
wb_c(1))`` three ambient constants. The ratio is exact for a per-frame exposure and white
balance and a constant ambient, so no exposure model is needed (the paper's Eq. 5 subtracts the
light-off frame at its own exposure and leaves a time-varying bias that the geometry absorbs).

The path: the tube (length fixed, default 600 mm) has its centre at ``(x_c, y(t), z(t))`` and
its axis at yaw ``ψ(t)`` in the plane Z = const; ``y``, ``z`` and ``ψ`` are cubic B-splines of
the frame index, ``x_c`` a constant. Weak second-difference smoothing of the spline
coefficients and a prior on the amplitude of ``z`` (σ ``z_prior_mm``) regularise the one weakly
observed direction, the distance along the ray from the chart; the data term weighs
:data:`DATA_WEIGHT` times its robust noise model against them. Each tile is rendered at every
``step``-th pixel row and column, the points shifted onto the tile's centroid. Optionally one
log-roughness correction per specular tile is co-fitted (prior σ ``fit_roughness``): the fit is very
sensitive to wrong chart roughness, so the spec's roughness is a prior, not the truth.

Solver: :func:`scipy.optimize.least_squares` (trust region reflective). Frames are independent
given the tube's pose, so the Jacobian with respect to the per-frame ``(y, z, ψ, x_c)`` takes 4
extra renders, chained through the spline bases; tiles are independent too, so all the
roughness derivatives take 1 more. Initialisation: the sharp tiles' highlight frames give a
linear ``y(t)`` by the mirror condition for each height of a grid, the best height wins; then
three stages from coarse to fine.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import BSpline
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from .._shared.errors import InputError
from .._shared.progress import progress_bar
from ..brdf.split import split
from ..capture.geometry import tile_pixels
from ..capture.sample import TILE_INSET, robust_mean
from . import _kernels
from .camera import Camera
from .render import QUADRATURE_NODES, SKIP_TOL, _rule, lobe_widths

__all__ = [
    "LightEstimate",
    "estimate_light_path",
    "auto_step",
    "DEFAULT_KNOTS",
    "TILE_POINTS",
    "DATA_WEIGHT",
    "RETRY_INIT_SHARE",
    "ends_from_path",
]

DEFAULT_KNOTS = (15, 12, 12)
"""B-spline intervals of y(t), z(t) and yaw(t) over a pass (about 2 s each over 900 frames)."""
SHARP_ROUGHNESS = 0.05
"""Tiles with packed roughness below this give the highlight times of the initialisation."""
RETRY_INIT_SHARE = 0.1
"""``init_share`` of the second try where a fit fails its checks
(:func:`pocketrefl.pipeline.locality_setup`): the initialisation's highlight times then come
only from the sharp tiles whose highlight rises by at least this share of the strongest one's.
On the validation's 20 cm target at -1 EV the weak rises of tiles the tube barely or never
reaches (chrome, chrome-steel, silicon-nitrade, color-changing-paint1: 0.02-0.14 against the
strongest's 30.8) sent the first fit to a path 163 mm too high (rms), past every check but
chrome's gain; from the five strongest it converges 5.8 / 13.9 mm off in y / z (rms)."""
HEIGHT_GRID_MM = (500.0, 700.0, 900.0, 1100.0, 1300.0, 1600.0, 2000.0)
"""Constant tube heights tried by the initialisation."""
SMOOTHNESS = 0.1
"""Weight λ of the second-difference smoothing of the spline coefficients."""
_SMOOTH_SCALE = (20.0, 20.0, 0.02)  # mm, mm, rad: second differences of this size cost λ²
_STEPS = (0.5, 0.5, 1e-3, 1.0)  # finite-difference steps of y, z (mm), yaw (rad), x_c (mm)
_ROUGH_STEP = 0.02
GAIN_RANGE = (0.7, 1.4)
"""A tile's model gain outside this range means the model does not describe it (a wrong chart
file, a light path that is off): the fit is flagged, and so are the gains of the readings over
the fitted model (:mod:`pocketrefl.reconstruct.locality`)."""
_MAX_RESIDUAL_RMS = 2.0
DATA_WEIGHT = 4.0
"""Weight of the data term against the priors: the residuals are divided by σ / DATA_WEIGHT
(σ the robust noise model of :attr:`LightEstimate.residual_rms`, which stays in σ units). σ
is ~18 times the residual of a good fit (rms 0.055 on the 640 × 360 hold-out capture), so at
weight 1 the smoothness and height priors outweighed the data along the weakly observed
direction, the distance along the ray from the chart. Path error on that capture (y / z rms,
mm): 4.8 / 7.9 at weight 1, 2.8 / 5.6 at 4, 6.1 / 9.7 at 16."""
TILE_POINTS = 35
"""Points rendered per chart tile at least (median tile; :func:`auto_step`). A sharp tile's
reading is the mean of a highlight band that moves across it, so the model must sample the tile
as densely as the sensor does: before the points were centred on the tile (and at data weight
1), ~35 points (step 2 at 640 × 360) fitted the hold-out capture's path to 4.6 / 9.3 mm in
y / z, ~9 points (step 4 there) to 21 / 35 mm."""


def auto_step(samples: Any, chart: Any, inset: float = TILE_INSET) -> int:
    """The sampling step of the tiles' pixels that keeps at least :data:`TILE_POINTS` points
    on the median tile: ``max(1, floor(sqrt(n / TILE_POINTS)))`` for its ``n`` pixels.

    4 for the default chart at 1280 × 720 (~570 pixels a tile), 2 at 640 × 360, 1 at 320 × 180;
    a 4K capture gets 12, so the fit's cost stays that of ~35 points a tile.
    """
    H = np.asarray(samples.chart_homography, dtype=np.float64)
    shape = tuple(int(v) for v in samples.image_shape[:2])
    n = [
        tile_pixels(H, t.rect_mm, inset, image_shape=shape)[0].size
        for t in [chart.lambertian, *chart.specular]
    ]
    return max(1, math.floor(math.sqrt(float(np.median(n)) / TILE_POINTS)))


def _robust_mean_axis0(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """The sampler's interquartile mean along axis 0 (:func:`robust_mean`), in float64."""
    return robust_mean(v, dtype=np.float64)


def ends_from_path(
    x_c: float,
    y: NDArray[np.float64],
    z: NDArray[np.float64],
    yaw: NDArray[np.float64],
    length_mm: float,
) -> NDArray[np.float64]:
    """``(T, 2, 3)`` tube endpoints: centre ``(x_c, y, z)``, axis ``(cos yaw, sin yaw, 0)``."""
    y = np.asarray(y, dtype=np.float64)
    c = np.stack([np.broadcast_to(x_c, y.shape), y, np.broadcast_to(z, y.shape)], axis=1)
    yaw = np.broadcast_to(yaw, y.shape)
    a = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(y)], axis=1)
    return np.ascontiguousarray(np.stack([c - 0.5 * length_mm * a, c + 0.5 * length_mm * a], 1))


def _bspline_basis(T: int, n_intervals: int, degree: int = 3) -> NDArray[np.float64]:
    """``(T, n_intervals + degree)`` cubic B-spline design matrix over frames 0 .. T-1."""
    if n_intervals <= 0:
        return np.ones((T, 1))
    u = np.linspace(0.0, 1.0, T)
    kn = np.r_[np.zeros(degree), np.linspace(0.0, 1.0, n_intervals + 1), np.ones(degree)]
    return BSpline.design_matrix(u, kn, degree).toarray()


@dataclass(frozen=True, eq=False)
class LightEstimate:
    """The fitted light path and what the fit learnt about the capture.

    Attributes
    ----------
    ends
        ``(T, 2, 3)`` float64 tube endpoints, world mm, one per column of the samples (lit
        frames, ``samples.frame_indices`` order).
    beta
        ``(3,)`` ambient constants β_c of the raw-ratio model (``1 / (I0 e(1) wb_c(1))``).
    gains
        ``(J,)`` model gains g_j of the specular tiles (``chart.specular`` order).
    log_roughness
        ``(J,)`` fitted log-roughness corrections (0 when not fitted).
    brdf_params
        ``(J, PACK_SIZE)`` packed specular tile BRDFs with the corrected roughness (index 7).
    exposure_ratio
        ``(T, 3)`` ``k_c(t) = v_L,c(t) β_c / (rad_L,c(t) + β_c o_L,c)``: the frame's exposure
        times white balance relative to the light-off frame's. Its overall scale is β's, which
        the ratios fix only weakly (the ambient is a few % of the readings; it is set by the
        sharp tiles' baseline between highlights): median 5-8 % high on the validation's main
        capture (1280 × 720; 16-18 % at data weight 1), 17-21 % low on the 320 × 180 test
        capture (5-9 % at weight 1); its variation over the sweep is right to a few %.
    lambertian_irradiance
        ``(T,)`` E_L(t): robust mean irradiance over the Lambertian tile's points, for I0 = 1.
    tile_specular
        ``(J, T)`` model b_j of each specular tile: ``π robust-mean(Σ_c S_c) / E_L / Σ_c s_j,c``
        (``s`` of the chart spec's BRDF, :func:`pocketrefl.brdf.split.split`), for I0 = 1.
    residual_rms
        Weighted RMS of the data residual (1 ≈ the assumed noise: 1 % of the Lambertian's
        reading + 2 % of the tile's peak + 5 % of the reading).
    tile_residual
        ``(J,)`` the same per specular tile.
    seconds
        Wall time of the estimate.
    converged
        False when the fit looks unreliable (see :attr:`reason`); callers should then fall back
        to the paper's path (DTW-aligned shared references).
    reason
        Why :attr:`converged` is False ('' when it is True).
    x_center_mm
        ``(n_passes,)`` fitted x_c per pass.
    nfev, renders
        Solver function evaluations and tile-model renders, all stages and passes.
    stage_costs
        Final cost of every stage (passes in order).
    n_points
        Tile sample points rendered (all tiles).
    step
        The sampling step of the tiles' pixels those points were taken at (:func:`auto_step`).
    data_weight
        The data term's weight against the priors (:data:`DATA_WEIGHT`).
    """

    ends: NDArray[np.float64]
    beta: NDArray[np.float64]
    gains: NDArray[np.float64]
    log_roughness: NDArray[np.float64]
    brdf_params: NDArray[np.float64]
    exposure_ratio: NDArray[np.float64]
    lambertian_irradiance: NDArray[np.float64]
    tile_specular: NDArray[np.float64]
    residual_rms: float
    tile_residual: NDArray[np.float64]
    seconds: float
    converged: bool = True
    reason: str = ""
    x_center_mm: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    nfev: int = 0
    renders: int = 0
    stage_costs: list[float] = field(default_factory=list)
    n_points: int = 0
    tile_names: list[str] = field(default_factory=list)
    step: int = 0
    data_weight: float = 1.0

    @property
    def ok(self) -> bool:
        """Alias of :attr:`converged`."""
        return self.converged

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready diagnostics (the small fields only)."""
        return {
            "converged": bool(self.converged),
            "reason": self.reason,
            "beta": self.beta.tolist(),
            "gains": dict(zip(self.tile_names, self.gains.round(5).tolist(), strict=False)),
            "log_roughness": dict(
                zip(self.tile_names, self.log_roughness.round(5).tolist(), strict=False)
            ),
            "residual_rms": float(self.residual_rms),
            "tile_residual": dict(
                zip(self.tile_names, self.tile_residual.round(5).tolist(), strict=False)
            ),
            "x_center_mm": self.x_center_mm.tolist(),
            "height_mm": {
                "min": float(self.ends[:, :, 2].min()),
                "max": float(self.ends[:, :, 2].max()),
            },
            "n_frames": int(self.ends.shape[0]),
            "n_points": int(self.n_points),
            "step": int(self.step),
            "data_weight": float(self.data_weight),
            "nfev": int(self.nfev),
            "renders": int(self.renders),
            "stage_costs": [float(c) for c in self.stage_costs],
            "seconds": float(self.seconds),
        }


class _TileModel:
    """The tiles' model radiance for a light path (the sampler's robust means, I0 = 1)."""

    def __init__(self, camera: Camera, chart: Any, samples: Any, step: int, inset: float):
        self.spec = list(chart.specular)
        self.lam = chart.lambertian
        self.P0 = np.ascontiguousarray(
            np.stack([np.asarray(t.brdf.pack(), dtype=np.float64) for t in self.spec])
        )
        self.P = self.P0.copy()
        self.width = lobe_widths(self.P)
        self.d = np.array([np.asarray(t.brdf.diffuse, dtype=np.float64) for t in self.spec])
        self.dL = np.asarray(self.lam.brdf.diffuse, dtype=np.float64)
        self.chart_size = np.asarray(chart.size_mm, dtype=np.float64)
        H = np.asarray(samples.chart_homography, dtype=np.float64)
        shape = tuple(int(v) for v in samples.image_shape[:2])
        pts, jid, self.slices = [], [], []
        n0 = 0
        for j, t in enumerate([self.lam, *self.spec]):
            rr, cc = tile_pixels(H, t.rect_mm, inset, image_shape=shape)
            if rr.size == 0:
                raise InputError(
                    f"chart tile {t.name!r} covers no image pixel",
                    field="samples.chart_homography",
                    hint="Check the chart corners",
                )
            ur, uc = np.unique(rr), np.unique(cc)
            keep = np.isin(rr, ur[(ur - ur[0]) % step == step // 2]) & np.isin(
                cc, uc[(uc - uc[0]) % step == step // 2]
            )
            if not keep.any():
                keep[:] = True
            # The kept lattice's centroid is up to half a step off the tile's (the parity of
            # its rows and columns): shift the points onto the tile's centroid, or the model's
            # highlight crosses the tile a fraction of a frame late or early.
            dr = rr.mean() - rr[keep].mean()
            dc = cc.mean() - cc[keep].mean()
            p = camera.backproject(np.c_[cc[keep] + 0.5 + dc, rr[keep] + 0.5 + dr])
            pts.append(p)
            jid.append(np.full(len(p), j - 1, dtype=np.int64))
            self.slices.append(slice(n0, n0 + len(p)))
            n0 += len(p)
        self.pts = np.ascontiguousarray(np.concatenate(pts))
        self.jid = np.ascontiguousarray(np.concatenate(jid))
        self.eye = np.ascontiguousarray(camera.eye)
        self.glx, self.glw = _rule(QUADRATURE_NODES)
        self.n_render = 0

    def set_log_roughness(self, lm: NDArray[np.float64]) -> None:
        self.P[:, 7] = self.P0[:, 7] * np.exp(lm)
        self.width[:] = lobe_widths(self.P)

    def render(self, ends: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """Point-wise ``E (n, T)`` and own-reference ``S (n, T, 3)``."""
        T = ends.shape[0]
        E = np.empty((self.pts.shape[0], T))
        S = np.empty((self.pts.shape[0], T, 3))
        _kernels.render_own(
            self.pts, self.jid, self.eye, self.P, self.width, np.ascontiguousarray(ends),
            self.glx, self.glw, SKIP_TOL, E, S,
        )  # fmt: skip
        self.n_render += 1
        return E, S

    def __call__(self, ends: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """``rad (J, T, 3)`` of the specular tiles and ``rad_L (T, 3)``, robust means."""
        E, S = self.render(ends)
        radL = self.dL[None, :] * _robust_mean_axis0(E[self.slices[0]])[:, None] / np.pi
        rad = np.empty((len(self.spec), E.shape[1], 3))
        for j in range(len(self.spec)):
            sl = self.slices[j + 1]
            rad[j] = _robust_mean_axis0(
                self.d[j][None, None, :] * E[sl][:, :, None] / np.pi + S[sl]
            )
        return rad, radL


class _PathFit:
    """Least squares of the raw-ratio model for one pass.

    Parameters ``p = [c_y (n_y), c_z (n_z), c_yaw (n_w), x_c, log g (J), log β (3), log m (J)?]``.
    """

    tr_solver = "lsmr"  # the iterative TR solver: the same steps here, no dense SVD per step

    def __init__(
        self,
        model: _TileModel,
        u: NDArray[np.float64],
        w: NDArray[np.float64],
        o: NDArray[np.float64],
        oL: NDArray[np.float64],
        length_mm: float,
        *,
        knots: tuple[int, int, int],
        fit_x: bool,
        z_prior_mm: float | None,
        rough_prior: float | None,
    ) -> None:
        self.m, self.u, self.w, self.o, self.oL = model, u, w, o, oL
        self.dL = model.dL
        self.L = length_mm
        self.J, self.T = u.shape[0], u.shape[1]
        self.B = [_bspline_basis(self.T, k) for k in knots]
        self.nb = [b.shape[1] for b in self.B]
        self.fit_x = fit_x
        self.rough_prior = rough_prior if rough_prior else None
        n0 = sum(self.nb)
        self.i_x = n0
        self.i_g = n0 + 1
        self.i_b = self.i_g + self.J
        self.i_m = self.i_b + 3
        self.n = self.i_m + (self.J if self.rough_prior else 0)
        self.Lreg = self._regulariser(knots, z_prior_mm)
        self._key: bytes | None = None
        self._outs: list[Any] = []
        self.nfev = 0

    def _regulariser(self, knots: tuple[int, int, int], z_prior_mm: float | None) -> NDArray:
        rows = []
        off = 0
        for k, (nb, scale) in enumerate(zip(self.nb, _SMOOTH_SCALE, strict=True)):
            if knots[k] > 0 and nb > 2:
                D = np.zeros((nb - 2, self.n))
                for i in range(nb - 2):
                    D[i, off + i : off + i + 3] = np.array([1.0, -2.0, 1.0]) * SMOOTHNESS / scale
                rows.append(D)
            if k == 1 and z_prior_mm:
                D = np.zeros((nb, self.n))
                D[:, off : off + nb] = (np.eye(nb) - 1.0 / nb) / z_prior_mm
                rows.append(D)
            off += nb
        if self.rough_prior:
            D = np.zeros((self.J, self.n))
            D[:, self.i_m :] = np.eye(self.J) / self.rough_prior
            rows.append(D)
        return np.concatenate(rows, 0) if rows else np.zeros((0, self.n))

    # -- parameters ------------------------------------------------------------------------
    def path(self, p: NDArray) -> tuple[Any, ...]:
        off = 0
        curves = []
        for B, nb in zip(self.B, self.nb, strict=True):
            curves.append(B @ p[off : off + nb])
            off += nb
        return p[self.i_x], curves[0], curves[1], curves[2]

    def ends(self, p: NDArray) -> NDArray[np.float64]:
        return ends_from_path(*self.path(p), self.L)

    def pack(self, x_c, y, z, yaw, lg=None, lb=None, lm=None) -> NDArray[np.float64]:
        cs = [
            np.linalg.lstsq(B, np.broadcast_to(v, (self.T,)), rcond=None)[0]
            for B, v in zip(self.B, (y, z, yaw), strict=True)
        ]
        p = np.concatenate([*cs, [x_c], np.zeros(self.J) if lg is None else lg,
                            np.zeros(3) if lb is None else lb])  # fmt: skip
        if self.rough_prior:
            p = np.concatenate([p, np.zeros(self.J) if lm is None else lm])
        return p

    def log_roughness(self, p: NDArray) -> NDArray[np.float64]:
        return p[self.i_m :] if self.rough_prior else np.zeros(self.J)

    # -- model -----------------------------------------------------------------------------
    def _render(self, p: NDArray, derivatives: bool) -> list[Any]:
        key = p.tobytes()
        if key != self._key or (derivatives and len(self._outs) == 1):
            if key != self._key:
                self._outs = []
            lm = self.log_roughness(p)
            self.m.set_log_roughness(lm)
            x_c, y, z, yaw = self.path(p)
            if not self._outs:
                self._outs = [self.m(ends_from_path(x_c, y, z, yaw, self.L))]
            if derivatives:
                base = self._outs[0]
                args = [(x_c, y + _STEPS[0], z, yaw), (x_c, y, z + _STEPS[1], yaw),
                        (x_c, y, z, yaw + _STEPS[2]), (x_c + _STEPS[3], y, z, yaw)]  # fmt: skip
                for i, a in enumerate(args):
                    if i == 3 and not self.fit_x:
                        self._outs.append((np.zeros_like(base[0]), np.zeros_like(base[1])))
                        continue
                    m2 = self.m(ends_from_path(*a, self.L))
                    self._outs.append(
                        ((m2[0] - base[0]) / _STEPS[i], (m2[1] - base[1]) / _STEPS[i])
                    )
                if self.rough_prior:
                    self.m.set_log_roughness(lm + _ROUGH_STEP)
                    m2 = self.m(ends_from_path(x_c, y, z, yaw, self.L))
                    self.m.set_log_roughness(lm)
                    self._outs.append(((m2[0] - base[0]) / _ROUGH_STEP, None))
            self._key = key
        return self._outs

    def _pred(self, p: NDArray, mod: tuple[Any, ...]) -> tuple[NDArray, ...]:
        rad, radL = mod
        g = np.exp(p[self.i_g : self.i_b])
        b = np.exp(p[self.i_b : self.i_m])
        N = g[:, None, None] * rad + b[None, None] * self.o[:, None, :]
        D = radL + b[None] * self.oL[None]
        return N, D, g, b

    def data_residual(self, p: NDArray) -> NDArray[np.float64]:
        N, D, _, _ = self._pred(p, self._render(p, False)[0])
        return (self.u - self.dL * N / D[None]) * self.w

    def fun(self, p: NDArray) -> NDArray[np.float64]:
        self.nfev += 1
        return np.concatenate([self.data_residual(p).ravel(), self.Lreg @ p])

    def _gain_columns(self, p: NDArray, mod: tuple[Any, ...]) -> list[NDArray]:
        N, D, g, b = self._pred(p, mod)
        W = -self.dL * self.w
        Jg = np.zeros((self.J, self.T, 3, self.J))
        for j in range(self.J):
            Jg[j, :, :, j] = W[j] * g[j] * mod[0][j] / D
        Jb = np.zeros((self.J, self.T, 3, 3))
        for c in range(3):
            Jb[:, :, c, c] = W[:, :, c] * (
                b[c] * self.o[:, None, c] / D[None, :, c]
                - N[:, :, c] * b[c] * self.oL[c] / D[None, :, c] ** 2
            )
        return [Jg.reshape(-1, self.J), Jb.reshape(-1, 3)]

    def jac(self, p: NDArray) -> NDArray[np.float64]:
        outs = self._render(p, True)
        N, D, g, _ = self._pred(p, outs[0])
        W = -self.dL * self.w

        def du(drad: NDArray, dradL: NDArray | None) -> NDArray:
            out = g[:, None, None] * drad / D[None]
            if dradL is not None:
                out = out - N * dradL[None] / D[None] ** 2
            return W * out

        cols = [
            np.einsum("jtc,tk->jtck", du(*outs[1 + k]), self.B[k]).reshape(-1, self.nb[k])
            for k in range(3)
        ]
        cols.append(du(*outs[4]).reshape(-1, 1))
        cols += self._gain_columns(p, outs[0])
        if self.rough_prior:
            dm = du(*outs[5])
            Jm = np.zeros((self.J, self.T, 3, self.J))
            for j in range(self.J):
                Jm[j, :, :, j] = dm[j]
            cols.append(Jm.reshape(-1, self.J))
        return np.concatenate([np.concatenate(cols, 1), self.Lreg], 0)

    def best_gains(self, p: NDArray, iterations: int = 8) -> NDArray[np.float64]:
        """Gains and β by Gauss–Newton with the geometry held (one render)."""
        q = p.copy()
        mod = self._render(p, False)[0]
        for _ in range(iterations):
            N, D, _, _ = self._pred(q, mod)
            r = ((self.u - self.dL * N / D[None]) * self.w).ravel()
            A = np.concatenate(self._gain_columns(q, mod), 1)
            step = np.linalg.lstsq(A, -r, rcond=None)[0]
            q[self.i_g : self.i_m] += np.clip(step, -1.0, 1.0)
        self._key = q.tobytes()  # the render does not depend on the gains
        return q

    def cost(self, p: NDArray) -> float:
        return 0.5 * float(np.sum(self.fun(p) ** 2))

    def solve(self, p0: NDArray, max_nfev: int) -> tuple[NDArray[np.float64], Any]:
        # a trial step that overflows (a gain's exp) is rejected by the solver (it shrinks its
        # trust region on a non-finite residual): no warning for it
        with np.errstate(over="ignore", invalid="ignore"):
            r = least_squares(
                self.fun, p0, jac=self.jac, method="trf", x_scale="jac", max_nfev=max_nfev,
                ftol=1e-6, xtol=1e-6, tr_solver=self.tr_solver,
            )  # fmt: skip
        return r.x, r


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """BLAS limited to one thread (:mod:`threadpoolctl`).

    The solver's matrix-vector products are small (``3 J T`` x ~100); a multi-threaded BLAS
    spin-waits on a busy machine and was 15x slower than one thread here (the parallelism
    that pays is the renderer's ``prange``)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _check_finite(a: NDArray, name: str) -> None:
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0].tolist()
        raise InputError(
            "the samples hold NaN or infinity",
            field=name,
            value=bad,
            hint="Re-sample the capture (pocketrefl.capture.sample.sample_capture)",
        )


def _knots(knots: Any, T: int) -> tuple[int, int, int]:
    if np.ndim(knots) == 0:
        spacing = float(knots)
        if not (np.isfinite(spacing) and spacing > 0):
            raise InputError("the knot spacing must be a positive number of frames",
                             field="knots", value=knots)  # fmt: skip
        k = (max(1, round(T / spacing)),) * 3
    else:
        k = tuple(int(v) for v in knots)
        if len(k) != 3 or min(k) < 1:
            raise InputError(
                "knots must be 3 positive interval counts (y, z, yaw) or a spacing in frames",
                field="knots",
                value=knots,
                hint=f"e.g. {DEFAULT_KNOTS}",
            )
    top = max(1, (T - 4) // 4)  # at least ~4 frames per interval
    return tuple(min(v, top) for v in k)  # type: ignore[return-value]


def _highlight_frames(
    u: NDArray, valid: NDArray, sharp: Sequence[int], share: float = 0.0
) -> tuple[list, list]:
    """Per sharp tile: the centroid frame of its highlight (above half its peak over the
    baseline); tiles without a clear highlight are dropped, and with ``share`` > 0 those whose
    rise is under ``share`` times the largest tile's."""
    rises = {}
    for j in sharp:
        if not valid[j].any():
            continue
        s = u[j].sum(-1)
        base = float(np.median(s[valid[j]]))
        mx = float(s[valid[j]].max())
        if mx - base > 0.05 * max(base, 1e-12):
            rises[j] = (s, base, mx)
    top = max((mx - base for _, base, mx in rises.values()), default=0.0)
    keep, frames = [], []
    for j, (s, base, mx) in rises.items():
        amp = mx - base
        if amp < share * top:
            continue
        s[~valid[j]] = mx  # clipped frames are the highlight's (s is a new array)
        k = np.nonzero(s - base > 0.5 * amp)[0]
        wk = s[k] - base
        keep.append(j)
        frames.append(float(np.sum(k * wk) / np.sum(wk)))
    return keep, frames


def _fit_pass(
    model: _TileModel,
    camera: Camera,
    u: NDArray,
    valid: NDArray,
    o: NDArray,
    oL: NDArray,
    *,
    length_mm: float,
    knots: tuple[int, int, int],
    z_prior_mm: float | None,
    rough_prior: float | None,
    data_weight: float,
    tick: Any,
    init_share: float = 0.0,
) -> dict[str, Any]:
    J, T, _ = u.shape
    peak = np.array([u[j][valid[j]].max() if valid[j].any() else 1.0 for j in range(J)])
    sigma = 0.01 + 0.02 * peak[:, None, None] + 0.05 * np.abs(u)
    w = np.where(valid[:, :, None], data_weight / sigma, 0.0)
    tt = np.arange(T, dtype=np.float64)

    # -- initialisation: highlight frames of the sharp tiles + a grid over a constant height
    m0 = model.P0[:, 7]
    sharp = [j for j in range(J) if m0[j] < SHARP_ROUGHNESS]
    if len(sharp) < 2:
        sharp = list(np.argsort(m0)[: min(J, 3)])
    sharp, tj = _highlight_frames(u, valid, sharp, init_share)
    if not sharp:
        raise InputError(
            "no sharp specular tile of the chart shows a highlight in this pass",
            field="samples.tiles",
            hint="The tube's reflection must cross the chart: sweep the light over the whole "
            "chart, or check the chart corners and the light-off frame",
        )
    cen = camera.chart_to_world([np.mean(np.reshape(model.spec[j].rect_mm, (2, 2)), 0)
                                 for j in sharp])  # fmt: skip
    eye = camera.eye
    corners = camera.chart_to_world([[0.0, 0.0], [model.chart_size[0], 0.0]])
    allx = np.r_[corners[:, 0], -camera.size_mm[0] / 2, camera.size_mm[0] / 2]
    x0 = 0.5 * (allx.min() + allx.max())
    A = np.c_[np.ones(len(tj)), np.asarray(tj)]
    fit0 = _PathFit(model, u, w, o, oL, length_mm, knots=(3, 1, 0), fit_x=False,
                    z_prior_mm=None, rough_prior=None)  # fmt: skip
    best = None
    for z0 in HEIGHT_GRID_MM:
        yL = cen[:, 1] - (eye[1] - cen[:, 1]) * z0 / eye[2]  # mirror condition, chart row
        c = np.linalg.lstsq(A, yL, rcond=None)[0]
        if len(tj) < 2 or np.ptp(tj) < 1:
            c = np.array([yL.mean() - 1.5 * tj[0], 1.5])  # one highlight: ~1.5 mm per frame
        y, z = c[0] + c[1] * tt, np.full(T, z0)
        p = fit0.best_gains(fit0.pack(x0, y, z, 0.0))
        cost = fit0.cost(p)
        if best is None or cost < best[0]:
            best = (cost, y, z, p)
    tick()
    _, y, z, p = best
    xc, yaw = x0, np.zeros(T)
    lg, lb = p[fit0.i_g : fit0.i_b], p[fit0.i_b : fit0.i_m]
    lm = None
    nfev, costs = fit0.nfev, []
    stages = [((6, 1, 0), False, 15, False), ((15, 3, 0), True, 15, False),
              (knots, True, 30, bool(rough_prior))]  # fmt: skip
    res = None
    for st_knots, fit_x, max_nfev, with_m in stages:
        st_knots = tuple(min(a, b) if b > 0 else 0 for a, b in zip(st_knots, knots, strict=True))
        f = _PathFit(
            model, u, w, o, oL, length_mm, knots=st_knots, fit_x=fit_x,
            z_prior_mm=z_prior_mm, rough_prior=rough_prior if with_m else None,
        )  # fmt: skip
        p = f.pack(xc, y, z, yaw, lg, lb, lm)
        p, res = f.solve(p, max_nfev)
        nfev += f.nfev
        costs.append(float(res.cost))
        xc, y, z, yaw = f.path(p)
        lg, lb = p[f.i_g : f.i_b], p[f.i_b : f.i_m]
        lm = f.log_roughness(p) if with_m else None
        tick()
    lm_final = f.log_roughness(p)
    model.set_log_roughness(lm_final)
    ends = ends_from_path(xc, y, z, yaw, length_mm)
    E, S = model.render(ends)
    r = f.data_residual(p) / data_weight  # in σ units
    return dict(ends=ends, x_c=float(xc), lg=lg, lb=lb, lm=lm_final, E=E, S=S, r=r, w=w,
                status=int(res.status), nfev=nfev, costs=costs)  # fmt: skip


def _tile_rows(samples: Any, chart: Any) -> tuple[list[int], int]:
    names = list(samples.tile_names)
    rows = []
    for t in chart.specular:
        if t.name not in names:
            raise InputError(
                f"the samples have no tile {t.name!r} of the chart",
                field="samples.tile_names",
                value=names,
                hint="Sample the capture with this chart (sample_capture(..., chart=chart))",
            )
        rows.append(names.index(t.name))
    lam = chart.lambertian.name
    if lam not in names:
        raise InputError(f"the samples have no Lambertian tile {lam!r}",
                         field="samples.tile_names", value=names)  # fmt: skip
    return rows, names.index(lam)


def estimate_light_path(
    samples: Any,
    chart: Any,
    camera: Camera,
    *,
    tube_length_mm: float = 600.0,
    step: int | None = None,
    fit_roughness: float | None = 0.2,
    z_prior_mm: float | None = 15.0,
    knots: tuple[int, int, int] | float = DEFAULT_KNOTS,
    inset: float = TILE_INSET,
    data_weight: float = DATA_WEIGHT,
    init_share: float = 0.0,
    progress: bool = False,
) -> LightEstimate:
    """Estimate the tube's endpoints per frame from the chart tiles' raw readings.

    Parameters
    ----------
    samples
        :class:`pocketrefl.capture.sample.Samples` of the capture: ``tiles`` ``(n_tiles, T, 3)``
        raw linear robust means, ``tiles_saturated``, ``light_off.tiles``, ``tile_names``,
        ``pass_ids`` and the homographies.
    chart
        :class:`pocketrefl.chart.Chart` the capture was sampled with (known tile BRDFs).
    camera
        From :func:`~.camera.estimate_camera`.
    tube_length_mm
        Emitting length of the tube (not observable from the chart; its nominal length).
    step
        Render every ``step``-th row and column of each tile's sampled pixels; ``None``:
        :func:`auto_step`, at least :data:`TILE_POINTS` points a tile (4 at 1280 × 720, 2 at
        640 × 360). Coarser steps under-sample the sharp tiles' area average and bias the path.
    fit_roughness
        Prior σ of one co-fitted log-roughness correction per specular tile (None or 0: the
        chart's roughness is taken as exact).
    z_prior_mm
        σ of the prior on the height's variation about its mean, mm (None: no prior).
    knots
        B-spline intervals of ``(y, z, yaw)`` over each pass, or one knot spacing in frames.
    inset
        The tile inset the samples were taken with (:data:`~pocketrefl.capture.sample.TILE_INSET`).
    data_weight
        Weight of the data term against the priors (:data:`DATA_WEIGHT`; 1 weighs the
        residuals by 1 / σ of the noise model, the fit of earlier versions).
    init_share
        In [0, 1): the initialisation's highlight times come only from the sharp tiles whose
        highlight rises by at least this share of the strongest one's (0: from every sharp
        tile with a clear highlight; :data:`RETRY_INIT_SHARE` for a second try).
    progress
        Show a progress bar (stderr).

    Returns
    -------
    LightEstimate
        With ``converged`` False (and a ``reason``) when the fit looks unreliable: large
        residuals, gains far from 1, roughness corrections beyond 4 σ, or a non-physical
        height. Several passes are fitted one by one and concatenated.

    Raises
    ------
    InputError
        NaN in the samples, every tile reading saturated, no highlight on the chart's sharp
        tiles, or a Lambertian tile that is not lit.
    """
    t0 = time.perf_counter()
    step = auto_step(samples, chart, inset) if step is None else int(step)
    if step < 1:
        raise InputError("step must be a positive integer", field="step", value=step)
    if not (np.isfinite(tube_length_mm) and tube_length_mm > 0):
        raise InputError("the tube length must be positive", field="tube_length_mm",
                         value=tube_length_mm)  # fmt: skip
    rough_prior = float(fit_roughness) if fit_roughness else None
    zp = float(z_prior_mm) if z_prior_mm else None
    dw = float(data_weight)
    if not (np.isfinite(dw) and dw > 0):
        raise InputError("data_weight must be positive", field="data_weight", value=data_weight)
    share = float(init_share)
    if not 0.0 <= share < 1.0:
        raise InputError("init_share must be in [0, 1)", field="init_share", value=init_share)
    rows, L = _tile_rows(samples, chart)
    tiles = np.asarray(samples.tiles, dtype=np.float64)
    sat = np.asarray(samples.tiles_saturated, dtype=bool)
    off = np.asarray(samples.light_off.tiles, dtype=np.float64)
    _check_finite(tiles, "samples.tiles")
    _check_finite(off, "samples.light_off.tiles")
    v, vL = tiles[rows], tiles[L]
    o, oL = off[rows], off[L]
    valid = (~sat[rows]) & (~sat[L])[None]
    if not valid.any():
        raise InputError(
            "every specular tile reading is saturated (or the Lambertian tile is)",
            field="samples.tiles_saturated",
            hint="Lower the exposure (or use a dimmer light) so the chart tiles stay below "
            "full scale most of the sweep",
        )
    if not (np.all(vL > 0) and np.all(oL > 0)):
        raise InputError(
            "the Lambertian tile reads zero in some frame or in the light-off frame",
            field="samples.tiles",
            hint="The ambient must light the chart a little; check the capture's exposure",
        )
    if np.median(vL.sum(-1)) < 1.05 * oL.sum():
        raise InputError(
            "the Lambertian tile is barely brighter with the light on than in the light-off "
            "frame: the tube does not light the chart",
            field="samples.tiles",
            value=round(float(np.median(vL.sum(-1)) / oL.sum()), 3),
            hint="Check which frame is the light-off frame (capture.json) and the sweep",
        )
    model = _TileModel(camera, chart, samples, step, inset)
    J, T = len(rows), v.shape[1]
    u = model.dL[None, None] * v / vL[None]
    pass_ids = np.asarray(samples.pass_ids)
    passes = [np.nonzero(pass_ids == k)[0] for k in np.unique(pass_ids)]

    ends = np.empty((T, 2, 3))
    E_L = np.empty(T)
    b_tile = np.empty((J, T))
    k_ratio = np.empty((T, 3))
    r_all = np.zeros((J, T, 3))
    w_all = np.zeros((J, T, 3))
    lgs, lbs, lms, xcs, costs, statuses = [], [], [], [], [], []
    nfev = 0
    s_sum = np.array([float(np.sum(split(t.brdf).s)) for t in model.spec])
    with progress_bar(progress) as bar, _one_blas_thread():
        task = bar.add_task("light path", total=4 * len(passes))
        for cols in passes:
            kn = _knots(knots, len(cols))
            model.set_log_roughness(np.zeros(J))
            fit = _fit_pass(
                model, camera, u[:, cols], valid[:, cols], o, oL, length_mm=tube_length_mm,
                knots=kn, z_prior_mm=zp, rough_prior=rough_prior, data_weight=dw,
                tick=lambda: bar.advance(task), init_share=share,
            )  # fmt: skip
            ends[cols] = fit["ends"]
            E, S = fit["E"], fit["S"]
            el = _robust_mean_axis0(E[model.slices[0]])
            E_L[cols] = el
            for j in range(J):
                b_tile[j, cols] = np.pi * _robust_mean_axis0(S[model.slices[j + 1]].sum(-1)) / el
            b_tile[:, cols] /= np.where(s_sum > 0, s_sum, 1.0)[:, None]
            beta = np.exp(fit["lb"])
            radL = model.dL[None] * el[:, None] / np.pi
            k_ratio[cols] = vL[cols] * beta[None] / (radL + beta[None] * oL[None])
            r_all[:, cols], w_all[:, cols] = fit["r"], fit["w"]
            lgs.append(fit["lg"])
            lbs.append(fit["lb"])
            lms.append(fit["lm"])
            xcs.append(fit["x_c"])
            costs += fit["costs"]
            statuses.append(fit["status"])
            nfev += fit["nfev"]
    weights = np.array([len(c) for c in passes], dtype=np.float64)
    weights /= weights.sum()
    gains = np.exp(np.average(np.array(lgs), axis=0, weights=weights))
    beta = np.exp(np.average(np.array(lbs), axis=0, weights=weights))
    lm = np.average(np.array(lms), axis=0, weights=weights)
    P = model.P0.copy()
    P[:, 7] *= np.exp(lm)
    used = w_all > 0
    resid_rms = float(np.sqrt(np.mean(r_all[used] ** 2))) if used.any() else float("nan")
    tile_res = np.array([
        np.sqrt(np.mean(r_all[j][used[j]] ** 2)) if used[j].any() else np.nan for j in range(J)
    ])  # fmt: skip
    reasons = []
    if not np.isfinite(ends).all():
        reasons.append("the path is not finite")
    if not resid_rms < _MAX_RESIDUAL_RMS:
        reasons.append(f"residual rms {resid_rms:.3g} above {_MAX_RESIDUAL_RMS}")
    bad_g = [n.name for n, g in zip(model.spec, gains, strict=True)
             if not GAIN_RANGE[0] <= g <= GAIN_RANGE[1]]  # fmt: skip
    if bad_g:
        reasons.append(f"tile gains outside {GAIN_RANGE}: {bad_g}")
    if rough_prior and np.any(np.abs(lm) > 4 * rough_prior):
        reasons.append(f"roughness corrections beyond 4 sigma ({np.abs(lm).max():.3g})")
    if np.isfinite(ends).all() and not (ends[:, :, 2].min() > camera.eye[2] * 0.2):
        reasons.append(f"non-physical tube height (min {ends[:, :, 2].min():.0f} mm)")
    if any(s < 0 for s in statuses):
        reasons.append("the solver failed")
    return LightEstimate(
        ends=ends,
        beta=beta,
        gains=gains,
        log_roughness=lm,
        brdf_params=np.ascontiguousarray(P),
        exposure_ratio=k_ratio,
        lambertian_irradiance=E_L,
        tile_specular=b_tile,
        residual_rms=resid_rms,
        tile_residual=tile_res,
        seconds=time.perf_counter() - t0,
        converged=not reasons,
        reason="; ".join(reasons),
        x_center_mm=np.array(xcs),
        nfev=nfev,
        renders=model.n_render,
        stage_costs=costs,
        n_points=int(model.pts.shape[0]),
        tile_names=[t.name for t in model.spec],
        step=step,
        data_weight=dw,
    )
