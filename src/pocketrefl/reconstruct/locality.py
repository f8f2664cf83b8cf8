"""Locality-aware references: the chart's references as they would respond at each texel.

The paper reconstructs every texel from the responses b_j measured on the chart tiles (Eq. 13),
aligned in time by DTW (§5). A tile sits elsewhere than the texel, so under a local light and a
local view its response differs from what material j would give at the texel: DTW fixes the
timing, not the gain (the light's distance) nor the lobe's shape (the view and the light's
direction). On the default demo that is most of the error (docs/research/locality).

With the camera and the light's path estimated from the capture itself
(:mod:`pocketrefl.geometry`), the references are rendered at the texel's own position with the
chart's known BRDFs, for the capture's own frames (so the texel needs no alignment):

* ``a(x, t) = E(x, t) / E_L(t)``: the texel's irradiance over the Lambertian tile's, the diffuse
  response of Eq. 12 (the paper's a = 1 assumes the two equal);
* ``b_j(x, t) = g_j π Σ_c S_j,c(x, t) / (E_L(t) Σ_c s_j,c)``: reference j's specular radiance
  towards the eye over the Lambertian tile's diffuse radiance, normalized as Eq. 13, times the
  gain g_j that matches the model of tile j to its measured b_j (:func:`reference_gains`).

The line-light responses vary slowly along the tube (x) and fast across it (y): each block of
texel rows is rendered at a few columns and interpolated linearly in x between them. Where the
mirror points of a sharp reference run off the tube's end the responses fall steeply in x, and
there the interval between two rendered columns is split until linear interpolation misses its
midpoint by less than :data:`TOLERANCE` (:meth:`LocalReferences.rows`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..brdf.split import split
from ..geometry import light as _light
from ..svbrdf.svbrdf import lobe_norms
from . import _kernels

__all__ = [
    "LocalReferences",
    "reference_gains",
    "gain_errors",
    "unlit_tiles",
    "leave_out_unobserved",
    "specular_fractions",
    "COLUMNS",
    "TOLERANCE",
    "GAIN_RANGE",
    "MAX_GAIN_ERROR",
    "PEAK_GRID",
    "SUPPORT",
]

#: Columns per texel row at which the references are rendered first (linear in x between them,
#: intervals split where :data:`TOLERANCE` asks).
COLUMNS = 5

#: An interval between two rendered columns is split at its middle column while linear
#: interpolation misses the response there by more than this fraction of its peak (a(x): its
#: largest over the block; b_j(x): its tile's peak or its largest over the block, whichever is
#: greater); 0 renders :data:`COLUMNS` columns only. Measured on the main validation capture at
#: -1 EV (1280 x 720 x 900, 128² map; ``docs/research/onchart/REPORT.md``): 9 columns alone miss
#: the directly rendered b_j(x) by up to 14 % of its peak (p95 1.9 %) on the target's left edge,
#: where the sharp references' mirror points run off the tube's end; 5 columns split to 0.01
#: miss by 0.33 % at most (p95 0.17 %) with 23 columns per row, 2.6 x the renders of 9.
TOLERANCE = 0.01

#: Texels per side of the grid over which :meth:`LocalReferences.map_peaks` looks for an
#: unlit reference's peak.
PEAK_GRID = 16

#: Gains g_j outside this range mean the model does not describe tile j (a wrong chart file, a
#: light path that is off): the caller falls back to the paper's references. The light fit's
#: own gate on its gains (:data:`pocketrefl.geometry.light.GAIN_RANGE`).
GAIN_RANGE = _light.GAIN_RANGE

#: A gain g_j whose relative standard error (:func:`gain_errors`) exceeds this is not measured
#: by the capture: tile j's highlight never rises above the noise in its unclipped frames (the
#: tube never reaches its mirror directions). Measured on the 20 cm validation target (640 x 360
#: x 900, the default chart), where the far end of the chart is never lit: the lit tiles' errors
#: are 0.00-0.6 %, silicon-nitrade's 13 %, chrome-steel's 35 % (gains 1.345 and 1.201 fitted to
#: noise) and chrome's infinite (its model is 0 in every frame).
MAX_GAIN_ERROR = 0.05

#: A reference whose rendered peak at a texel is below this fraction of its peak on its own
#: chart tile (the fitted model there, times its gain) is left out at that texel: its b_j(x) is
#: set to 0, so the texel's fit gives it no weight. Such a reference's highlight misses the
#: texel's frames (it falls outside the sweep, or between frames of a fast one); left in, a
#: tiny b_j(x) takes a huge weight from any mismatch of the model, which is invisible in the
#: observed slice but wrong everywhere else (measured in the validation sweeps: a specular
#: coefficient 26x too large for gold-polished with 225 frames, 90x for yellow-matte-plastic
#: with the camera 0.7x as far).
SUPPORT = 0.1

#: Floor of E_L (irradiance for I0 = 1, 1/mm²) below which a frame's model is not divided by
#: it (such frames are invalid in the calibration anyway: the Lambertian tile is dark there).
_EL_FLOOR = 1e-12


def reference_gains(
    model: NDArray[np.float64], measured: NDArray[np.float64], saturated: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """Least-squares gains g_j with ``g_j model_j ≈ measured_j`` over the unsaturated frames.

    Parameters
    ----------
    model
        ``(J, T)`` model b_j of the tiles (:attr:`pocketrefl.geometry.LightEstimate.
        tile_specular`).
    measured
        ``(J, T)`` measured b_j (Eq. 13 of the unaligned calibrated tiles).
    saturated
        ``(J, T)`` frames to leave out.

    Returns
    -------
    ``(J,)`` float64; NaN where the model is 0 at every usable frame.
    """
    ok = ~saturated & np.isfinite(measured)
    m = np.where(ok, model, 0.0)
    num = np.sum(m * np.where(ok, measured, 0.0), axis=1)
    den = np.sum(m * m, axis=1)
    return np.divide(num, den, out=np.full(len(den), np.nan), where=den > 0)


def gain_errors(
    model: NDArray[np.float64],
    measured: NDArray[np.float64],
    saturated: NDArray[np.bool_],
    gains: NDArray[np.float64],
    *,
    relative: bool = True,
) -> NDArray[np.float64]:
    """Relative standard errors of the gains of :func:`reference_gains`: ``σ_j / (|g_j| ‖m_j‖)``.

    ``σ_j`` is the robust spread (1.4826 × the median absolute deviation) of the residual
    ``measured_j − g_j model_j`` over the unsaturated frames and ``‖m_j‖`` the norm of the model
    there: the least-squares slope's standard error for noise of spread ``σ_j``, over the gain.
    ``relative=False``: the standard error itself, ``σ_j / ‖m_j‖`` (:func:`unlit_tiles`).

    Returns
    -------
    ``(J,)`` float64; ``inf`` where the model is 0 at every usable frame or the gain is not
    finite (or, relative, 0).
    """
    ok = ~saturated & np.isfinite(measured)
    out = np.full(len(gains), np.inf)
    for j, g in enumerate(gains):
        m = model[j][ok[j]]
        norm = float(np.sqrt(np.sum(m * m)))
        if not (np.isfinite(g) and norm > 0 and (g != 0 or not relative)):
            continue
        r = measured[j][ok[j]] - g * m
        sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        out[j] = sigma / ((abs(g) if relative else 1.0) * norm)
    return out


def unlit_tiles(
    model: NDArray[np.float64],
    measured: NDArray[np.float64],
    saturated: NDArray[np.bool_],
    gains: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """The tiles whose model highlight the sweep never brings above the measurement's noise.

    A tile is unlit when its gain's standard error (:func:`gain_errors` with
    ``relative=False``, in units of the model's own scale, g = 1) exceeds
    :data:`MAX_GAIN_ERROR`: the model itself predicts no measurable response, so a dark
    reading is what the light path says, not a sign of a covered tile or wrong corners, and
    the fitted gain is unconstrained. A covered tile differs: its model predicts a highlight
    the reading lacks, so it is not unlit, and the calibration still refuses it if it reads
    dark (:func:`pocketrefl.calibrate.calibrate.check_chart_signal`).

    Returns
    -------
    ``(J,)`` bool.
    """
    return ~(gain_errors(model, measured, saturated, gains, relative=False) <= MAX_GAIN_ERROR)


@dataclass(frozen=True)
class LocalReferences:
    """The per-texel responses a(x), b_j(x) of a map, generated block by block.

    Attributes
    ----------
    camera
        :class:`pocketrefl.geometry.Camera` of the capture.
    light
        :class:`pocketrefl.geometry.LightEstimate` (its ``ends``, ``brdf_params`` and
        ``lambertian_irradiance`` are used).
    gains
        ``(J,)`` g_j (:func:`reference_gains`).
    resolution
        ``(R_y, R_x)`` of the whole map.
    chart
        The chart (its specular tiles' Σ_c s_j,c normalize b_j as Eq. 13).
    columns
        Columns rendered first per texel row (:data:`COLUMNS`); at least 2, at most R_x.
    tolerance
        :data:`TOLERANCE`: split an interval between rendered columns while linear
        interpolation misses its middle column by more than this fraction of the response's
        peak (0: never, the columns alone).
    support
        :data:`SUPPORT`: the fraction of its tile's peak under which a reference is left out
        at a texel (0: never).
    unlit
        ``(J,)`` bool or None: the tiles whose highlight the sweep never reaches
        (:func:`unlit_tiles`). Their tile's peak is noise, so the support is taken against
        their largest response over the map instead (:meth:`map_peaks`).
    """

    camera: object
    light: object
    gains: NDArray[np.float64]
    resolution: tuple[int, int]
    chart: object
    columns: int = COLUMNS
    support: float = SUPPORT
    unlit: NDArray[np.bool_] | None = None
    tolerance: float = TOLERANCE

    def __post_init__(self) -> None:
        J = self.light.brdf_params.shape[0]
        if np.shape(self.gains) != (J,) or not np.all(np.isfinite(self.gains)):
            raise InputError(
                f"the reference gains must be {J} finite values", field="gains", value=self.gains
            )
        if not (isinstance(self.columns, int) and self.columns >= 2):
            raise InputError("columns must be an integer >= 2", field="columns", value=self.columns)
        if not (np.isfinite(self.tolerance) and self.tolerance >= 0):
            raise InputError(
                "tolerance must be a number >= 0 (0: no split)",
                field="tolerance",
                value=self.tolerance,
            )
        if self.unlit is not None and np.shape(self.unlit) != (J,):
            raise InputError(f"unlit must be {J} flags", field="unlit", value=self.unlit)

    @cached_property
    def _norms(self) -> NDArray[np.float64]:
        """Σ_c s_j,c of each reference (Eq. 13's normalization), once per instance."""
        return lobe_norms(self.chart)

    def _render(self, pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``a (n, T)`` and ``B (n, J, T)`` at target points ``pts`` (mm, ``(n, 2)``)."""
        from ..geometry import render_points

        E, S = render_points(pts, self.camera.eye, self.light.ends, self.light.brdf_params)
        EL = np.maximum(np.asarray(self.light.lambertian_irradiance, float), _EL_FLOOR)
        scale = np.pi * self.gains / self._norms
        return E / EL[None, :], S.sum(axis=3) * scale[None, :, None] / EL[None, None, :]

    @cached_property
    def map_peaks(self) -> NDArray[np.float64]:
        """``(J,)`` each reference's largest b_j(x, t) over a grid of :data:`PEAK_GRID` ²
        texels spanning the map (its corners included), every frame."""
        ry, rx = self.resolution
        rows = np.unique(np.linspace(0, ry - 1, min(PEAK_GRID, ry)).round().astype(np.int64))
        cols = np.unique(np.linspace(0, rx - 1, min(PEAK_GRID, rx)).round().astype(np.int64))
        pts = self.camera.texel_points(self.resolution, rows, cols).reshape(-1, 2)
        return self._render(pts)[1].max(axis=(0, 2))

    def support_peaks(self) -> NDArray[np.float64]:
        """``(J,)`` the peak each reference's support is measured against: its tile's (gain ×
        model), or for an unlit tile its largest over the map (:meth:`map_peaks`)."""
        peak = self.gains * np.max(self.light.tile_specular, axis=1)
        if self.unlit is not None and np.any(self.unlit):
            peak = np.where(self.unlit, self.map_peaks, peak)
        return peak

    def _render_columns(self, rows: NDArray, cols: NDArray) -> tuple[NDArray, NDArray]:
        """``a (nr, nc, T)`` and ``B (nr, nc, J, T)`` at the texels ``rows`` x ``cols``."""
        pts = self.camera.texel_points(self.resolution, rows, np.asarray(cols, float))
        a, B = self._render(pts.reshape(-1, 2))
        nr, nc = len(rows), len(cols)
        return a.reshape(nr, nc, -1), B.reshape(nr, nc, *B.shape[1:])

    def _columns(self, rows: NDArray, c0: int, c1: int) -> tuple[NDArray, NDArray, NDArray]:
        """The rendered columns of a block of rows (sorted) and their ``a``, ``B``.

        :data:`COLUMNS` columns first; then every interval holding a column of ``[c0, c1)``
        strictly inside is split at its middle column while interpolating its ends misses
        that column's responses by more than ``tolerance`` x their peak (any row, frame or
        reference of the block).
        """
        rx = self.resolution[1]
        cols = list(np.linspace(0.0, rx - 1.0, min(self.columns, rx)))
        a0, B0 = self._render_columns(rows, cols)
        if self.tolerance <= 0:
            return np.asarray(cols), a0, B0
        a_n, B_n = list(a0.swapaxes(0, 1)), list(B0.swapaxes(0, 1))
        # peaks: a's over the block, b_j's over the block or its support peak, if greater
        pa = max(float(a0.max()), _EL_FLOOR)
        pb = np.maximum(np.maximum(B0.max(axis=(0, 1, 3)), self.support_peaks()), _EL_FLOOR)

        def inside(lo: int, hi: int) -> float | None:
            """The column nearest the middle of (cols[lo], cols[hi]) strictly inside it and in
            the window, or None."""
            x0, x1 = cols[lo], cols[hi]
            first, last = max(np.floor(x0) + 1, c0), min(np.ceil(x1) - 1, c1 - 1)
            if first > last:
                return None
            return float(min(max(np.round(0.5 * (x0 + x1)), first), last))

        todo = [(i, i + 1) for i in range(len(cols) - 1)]
        while todo:
            todo = [(lo, hi, m) for lo, hi in todo if (m := inside(lo, hi)) is not None]
            if not todo:
                break
            am, Bm = self._render_columns(rows, [m for _, _, m in todo])
            split_next = []
            for k, (lo, hi, m) in enumerate(todo):
                w = (m - cols[lo]) / (cols[hi] - cols[lo])
                miss_a = np.abs(am[:, k] - (1 - w) * a_n[lo] - w * a_n[hi]).max() / pa
                miss_b = np.abs(Bm[:, k] - (1 - w) * B_n[lo] - w * B_n[hi]).max(axis=(0, 2)) / pb
                mid = len(cols)
                cols.append(m)
                a_n.append(am[:, k])
                B_n.append(Bm[:, k])
                if max(miss_a, float(miss_b.max())) > self.tolerance:
                    split_next += [(lo, mid), (mid, hi)]
            todo = split_next
        order = np.argsort(cols)
        return (
            np.asarray(cols)[order],
            np.stack(a_n, axis=1)[:, order],
            np.stack(B_n, axis=1)[:, order],
        )

    def rows(
        self, r0: int, r1: int, c0: int = 0, c1: int | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(a, B)`` of the texels of rows ``[r0, r1)`` and columns ``[c0, c1)`` of the map.

        Returns
        -------
        a : (n, T) float64
            a(x) per texel, row-major (``n = (r1 - r0) (c1 - c0)``).
        B : (n, J, T) float64
            b_j(x) per texel; 0 for the references a texel does not see (:data:`SUPPORT`).
        """
        ry, rx = self.resolution
        c1 = rx if c1 is None else c1
        if not (0 <= r0 < r1 <= ry and 0 <= c0 < c1 <= rx):
            raise InputError(
                f"texel block outside the {ry} x {rx} map", field="rows", value=(r0, r1, c0, c1)
            )
        rows = np.arange(r0, r1)
        nodes, a_n, B_n = self._columns(rows, c0, c1)
        nr, nn, J, T = len(rows), len(nodes), B_n.shape[2], B_n.shape[3]
        B_n = B_n.reshape(nr, nn, J * T)  # a_n is (nr, nn, T) already
        # linear interpolation along x between the rendered columns
        cols = np.arange(c0, c1, dtype=np.float64)
        i = np.clip(np.searchsorted(nodes, cols, side="right") - 1, 0, nn - 2).astype(np.int64)
        w = np.ascontiguousarray((cols - nodes[i]) / (nodes[i + 1] - nodes[i]))
        a = np.empty((nr, len(cols), T))
        B = np.empty((nr, len(cols), J * T))
        _kernels.lerp_columns(np.ascontiguousarray(a_n), i, w, a)
        _kernels.lerp_columns(np.ascontiguousarray(B_n), i, w, B)
        n = nr * len(cols)
        B = B.reshape(n, J, T)
        if self.support > 0:
            B[B.max(axis=2) < self.support * self.support_peaks()[None, :]] = 0.0
        return a.reshape(n, T), B


def leave_out_unobserved(
    B: NDArray[np.float64], valid: NDArray[np.bool_], support: float = SUPPORT
) -> NDArray[np.bool_]:
    """Zero, in place, each texel's references whose highlight it only has in invalid frames.

    A reference j whose largest b_j(x, t) over the texel's valid frames is below ``support``
    times its largest over all frames peaks where the texel is clipped (or dark): its valid
    frames see only its tails, and the fit, which drops the clipped frames (Eq. 14), could give
    it any weight (measured: gold-polished with 225 frames got chrome at 2046, a specular
    coefficient 26x too large). Such a reference is left out at that texel. A fit that reads
    the clipped frames as lower bounds (``clipped="bound"``) passes them as valid here
    (:func:`~pocketrefl.reconstruct.solve.bounded_components`): the bounds hold such a lobe at
    least at the clip level and the overshoot prior keeps it from growing without limit, and
    leaving it out took from the white metals exactly the sharp lobes their highlights need
    (main validation case, overshoot weight 1e-3: silver-polished 256.7 -> 227.5 %,
    copper-polished 47.4 -> 16.4 % observed when they are kept).

    Parameters
    ----------
    B
        ``(n, J, T)`` per-texel responses (:meth:`LocalReferences.rows`), changed in place.
    valid
        ``(n, T)`` the texels' frames the fit reads.
    support
        The fraction (0: nothing is left out).

    Returns
    -------
    ``(n, J)`` bool: the references left out.
    """
    if support <= 0:
        return np.zeros(B.shape[:2], bool)
    seen = np.max(np.where(valid[:, None, :], B, 0.0), axis=2)
    out = seen < support * B.max(axis=2)
    B[out] = 0.0
    return out


def specular_fractions(chart, tile_specular: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each specular tile's specular share of its peak reading: ``Σs_j max b_j / (Σd_j +
    Σs_j max b_j)`` (``tile_specular``: the model b_j of the tiles, ``(J, T)``)."""
    sp = [split(t.brdf) for t in chart.specular]
    sb = np.array([float(np.sum(x.s)) for x in sp]) * np.max(tile_specular, axis=1)
    d = np.array([float(np.sum(x.d)) for x in sp])
    return sb / np.maximum(d + sb, 1e-300)


def measured_tile_responses(
    samples, chart, off_scale: NDArray | None = None
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The specular tiles' measured b_j (Eq. 13) in the capture's own frames (no alignment).

    The tiles are calibrated as :func:`pocketrefl.calibrate.calibrate` does (light-off
    subtraction, scaled per frame by ``off_scale`` if given, division by the Lambertian tile,
    times its albedo d_L); then ``b_j = Σ_c (r_j,c − d_j,c) / Σ_c s_j,c``.

    Returns
    -------
    B : (J, T) float64
        In ``chart.specular`` order.
    saturated : (J, T) bool
        The tile or the Lambertian tile clipped, or the Lambertian tile too dark.
    """
    from ..calibrate.calibrate import divide_lambertian, subtract_ambient

    lam = samples.tile_names.index(chart.lambertian.name)
    part = subtract_ambient(samples.tiles, samples.light_off.tiles, off_scale=off_scale)
    cal, ok = divide_lambertian(part, part[lam])
    cal = cal.astype(np.float64) * np.asarray(chart.lambertian.brdf.diffuse, float)
    bad = ~ok | samples.tiles_saturated[lam]
    B, sat = [], []
    for t in chart.specular:
        i = samples.tile_names.index(t.name)
        sp = split(t.brdf)
        B.append((cal[i] - sp.d[None, :]).sum(axis=1) / float(np.sum(sp.s)))
        sat.append(samples.tiles_saturated[i] | bad)
    return np.array(B), np.array(sat)
