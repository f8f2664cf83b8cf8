"""One streaming pass over a capture: linearize, rectify the target, average the chart tiles.

:func:`sample_capture` reads every frame once and keeps, per frame ``t`` of the light passes:

* the target on its rectified texel grid (bilinear in the *linearized* frame: :class:`Rectifier`),
  pixel-major ``(R_y * R_x, T, 3)`` float32 relative linear values (1 = the top code value);
* every chart tile's **robust mean**: per channel, the mean of the central 50 % of its pixels'
  linear values (the interquartile mean: sort, drop the lowest and highest quarter), over the
  pixels whose centres lie inside the tile shrunk by 20 % of its size on each side
  (:func:`~pocketrefl.capture.geometry.tile_pixels`);
* saturation flags: a texel is saturated at ``t`` if any of its 4 bilinear taps has any channel
  at or above ``saturation_level`` (code value); a tile is saturated at ``t`` if more than 2 % of
  its pixels have a channel at or above it.

Frames are decoded and processed a few at a time in a small pool of threads
(:meth:`~pocketrefl.capture.frames.FrameSource.map`: the decoders and the numba kernels of
:mod:`._kernels` release the GIL; cv2's own thread pool is set to 1 thread meanwhile), and
written into the pixel-major arrays in blocks of frames; the results do not depend on the
thread count.

The light-off (ambient-only) frame is sampled the same way and kept apart. If the capture does
not name it, it is the frame whose Lambertian tile has the lowest robust mean (mean of the three
channels) over all frames; that frame is then dropped from the passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from . import _kernels
from .frames import open_frames
from .geometry import (
    as_resolution,
    homography_from_corners,
    native_resolution,
    rectify_maps,
    tile_pixels,
)
from .response import linearize_lut
from .spec import Capture, Pass

__all__ = [
    "Samples",
    "SampleSink",
    "LightOff",
    "sample_capture",
    "frame_rows",
    "robust_mean",
    "TILE_INSET",
    "TILE_SATURATED_FRACTION",
    "ROBUST_TRIM",
]

TILE_INSET = 0.2
"""Fraction of a tile's size dropped on each side before sampling (edges, misregistration)."""
TILE_SATURATED_FRACTION = 0.02
"""A tile is saturated at a frame when more than this fraction of its pixels is clipped."""
ROBUST_TRIM = 0.25
"""Fraction of the sorted values dropped at each end by :func:`robust_mean`."""


def robust_mean(
    values: NDArray[Any], trim: float = ROBUST_TRIM, *, dtype: Any = np.float32
) -> NDArray[Any]:
    """Per-channel trimmed mean: the mean of the central ``1 - 2 trim`` of the sorted values.

    Parameters
    ----------
    values
        ``(N, ...)`` samples (linear values), e.g. ``(N, C)``; the mean runs along axis 0.
    trim
        Fraction dropped at each end; 0.25 gives the interquartile mean (central 50 %).
    dtype
        The values are sorted in it and the float64 mean is returned in it (float32: the
        sampler's; float64: the light fit's model of it, :mod:`pocketrefl.geometry.light`).

    Returns
    -------
    ``values.shape[1:]`` of ``dtype``; NaN if ``N == 0``.
    """
    v = np.sort(np.asarray(values, dtype=dtype), axis=0)
    n = v.shape[0]
    if n == 0:
        return np.full(v.shape[1:], np.nan, dtype=dtype)
    k = int(np.floor(trim * n))
    if n - 2 * k < 1:
        k = (n - 1) // 2
    return v[k : n - k].mean(axis=0, dtype=np.float64).astype(dtype)


@dataclass
class LightOff:
    """Samples of the ambient-only (light-off) frame.

    Attributes
    ----------
    frame_index
        Its 0-based frame number.
    detected
        True when it was found (darkest Lambertian tile) rather than named by the capture.
    target
        ``(P, 3)`` float32 linear target texels.
    tiles
        ``(n_tiles, 3)`` float32 linear tile robust means.
    """

    frame_index: int
    detected: bool
    target: NDArray[np.float32]
    tiles: NDArray[np.float32]


@dataclass
class Samples:
    """What one pass over a capture keeps: linear target texels and tile means per frame.

    Attributes
    ----------
    target
        ``(P, T, 3)`` float32, ``P = R_y * R_x`` texels in row-major order (texel (r, c) is
        ``r * R_x + c``), ``T`` frames of the passes: relative linear RGB (code max → 1).
    target_saturated
        ``(P, T)`` bool: a bilinear tap of the texel is clipped.
    tiles
        ``(n_tiles, T, 3)`` float32 robust means of the chart tiles (chart file order).
    tiles_saturated
        ``(n_tiles, T)`` bool: more than 2 % of the tile's pixels are clipped.
    light_off
        The light-off frame's samples.
    frame_indices
        ``(T,)`` int64 frame numbers of the columns (passes in order, light-off excluded).
    pass_ids
        ``(T,)`` int32: index into :attr:`passes` of each column.
    passes
        The light passes.
    resolution
        ``(R_y, R_x)`` texels.
    size_mm
        ``(W, H)`` of the target, mm.
    target_homography, chart_homography
        ``(3, 3)`` float64 mm → px.
    tile_names, tile_roles
        Per tile, chart order.
    lambertian_index
        Row of the Lambertian tile in :attr:`tiles`.
    tile_pixel_counts
        ``(n_tiles,)`` pixels averaged per tile.
    image_shape
        ``(H, W)`` of the frames.
    max_code, saturation_level
        Top code value of the frames and the clipping threshold used (code values).
    extra
        More about the capture; :func:`sample_capture` sets ``"capture"``, the resolved
        ``capture.json`` (named in the errors of later stages).
    """

    target: NDArray[np.float32]
    target_saturated: NDArray[np.bool_]
    tiles: NDArray[np.float32]
    tiles_saturated: NDArray[np.bool_]
    light_off: LightOff
    frame_indices: NDArray[np.int64]
    pass_ids: NDArray[np.int32]
    passes: list[Pass]
    resolution: tuple[int, int]
    size_mm: NDArray[np.float64]
    target_homography: NDArray[np.float64]
    chart_homography: NDArray[np.float64]
    tile_names: list[str]
    tile_roles: list[str]
    lambertian_index: int
    tile_pixel_counts: NDArray[np.int64]
    image_shape: tuple[int, int]
    max_code: int
    saturation_level: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.frame_indices.shape[0])

    @property
    def n_pixels(self) -> int:
        return int(self.target.shape[0])

    def target_map(self) -> NDArray[np.float32]:
        """The target as a ``(R_y, R_x, T, 3)`` view."""
        return self.target.reshape(*self.resolution, *self.target.shape[1:])


_FrameSamples = tuple[
    NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32], NDArray[np.bool_]
]

_BLOCK_FRAMES = 32
"""Frames gathered before they are written into the pixel-major ``(P, T, 3)`` arrays: one row
then receives ``32 * 12`` contiguous bytes instead of 12 bytes per frame (and per page)."""
_BLOCK_BYTES = 64 * 2**20
"""Upper bound of that gathering buffer (fewer frames per block for very large maps)."""


@dataclass
class Rectifier:
    """The target's samples of one frame from the codes of its image window (the crop).

    ``crop`` = ``frame[y0:y1, x0:x1]`` (every bilinear tap of the map's texels): each texel is
    the bilinear blend of its 4 taps ``(ty0 | ty1, tx0 | tx1)`` in the crop (edge-clamped:
    replicated borders) at the fractions ``ax``, ``ay``, through the linearizing table ``lut``
    (:func:`~pocketrefl.capture._kernels.rectify_frame`), and flagged where a channel of one of
    its taps is at or above ``sat``. A :class:`SampleSink` with ``wants_codes`` stores the crops
    and resamples a window of the map later with :meth:`window`, bit for bit what
    :meth:`__call__` gives those texels.
    """

    x0: int
    y0: int
    x1: int
    y1: int
    #: (Ry, Rx) float64: the texels' positions between their taps, in [0, 1).
    ax: NDArray[np.float64]
    ay: NDArray[np.float64]
    tx0: NDArray[np.int64]
    tx1: NDArray[np.int64]
    ty0: NDArray[np.int64]
    ty1: NDArray[np.int64]
    lut: NDArray[np.float32]
    sat: int

    @classmethod
    def from_maps(
        cls,
        map_x: NDArray[np.float64],
        map_y: NDArray[np.float64],
        image_shape: tuple[int, int],
        lut: NDArray[np.float32],
        sat: int,
    ) -> Rectifier:
        """The rectifier of the rectification maps (image pixel coordinates of every texel)."""
        fx, fy = np.floor(map_x), np.floor(map_y)
        x0, y0, x1, y1 = _target_window(fx, fy, *image_shape)
        wc, hc = x1 - x0, y1 - y0
        ix, iy = fx.astype(np.int64) - x0, fy.astype(np.int64) - y0

        def taps(i: NDArray[np.int64], top: int) -> NDArray[np.int64]:
            return np.ascontiguousarray(np.clip(i, 0, top - 1).ravel())

        return cls(
            x0,
            y0,
            x1,
            y1,
            np.ascontiguousarray(map_x - fx, dtype=np.float64),
            np.ascontiguousarray(map_y - fy, dtype=np.float64),
            taps(ix, wc),
            taps(ix + 1, wc),
            taps(iy, hc),
            taps(iy + 1, hc),
            np.ascontiguousarray(lut, dtype=np.float32),
            int(sat),
        )

    @property
    def crop_shape(self) -> tuple[int, int]:
        return (self.y1 - self.y0, self.x1 - self.x0)

    @property
    def codes_dtype(self) -> np.dtype[Any]:
        """The codes' type: uint8 for a 256-entry table, else uint16."""
        return np.dtype(np.uint8 if self.lut.shape[0] == 256 else np.uint16)

    def __call__(self, crop: NDArray[Any]) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """``(P, 3)`` linear samples and ``(P,)`` clipping flags of every texel of the map."""
        rect = np.empty((self.ty0.shape[0], 3), dtype=np.float32)
        _kernels.rectify_frame(
            crop, self.lut, self.ty0, self.ty1, self.tx0, self.tx1, self.ax.ravel(),
            self.ay.ravel(), rect,
        )  # fmt: skip
        rsat = np.empty(self.ty0.shape[0], dtype=np.bool_)
        _kernels.texel_clipped(crop, self.ty0, self.ty1, self.tx0, self.tx1, self.sat, rsat)
        return rect, rsat

    def window(self, r0: int, r1: int, c0: int, c1: int) -> WindowRectifier:
        """The same for the texels ``[r0:r1, c0:c1]`` of the map only (row-major)."""
        return WindowRectifier(self, r0, r1, c0, c1)


class WindowRectifier:
    """:class:`Rectifier` of a window of the map, from the crop's pixels that window reads.

    ``box`` = (ya, yb, xa, xb): the crop rows and columns holding every tap of the window's
    texels. :meth:`resample` takes those pixels of many frames and evaluates the window's taps
    (relative to the box) with the same kernel expressions as the whole map's: the results are
    the whole map's at those texels, bit for bit.
    """

    def __init__(self, rect: Rectifier, r0: int, r1: int, c0: int, c1: int) -> None:
        self.rect = rect
        rx = rect.ax.shape[1]
        pix = (np.arange(r0, r1)[:, None] * rx + np.arange(c0, c1)[None, :]).ravel()
        self.ax = np.ascontiguousarray(rect.ax[r0:r1, c0:c1].ravel())
        self.ay = np.ascontiguousarray(rect.ay[r0:r1, c0:c1].ravel())
        ya, yb = int(rect.ty0[pix].min()), int(rect.ty1[pix].max()) + 1
        xa, xb = int(rect.tx0[pix].min()), int(rect.tx1[pix].max()) + 1
        self.box = (ya, yb, xa, xb)
        self.ty0, self.ty1 = rect.ty0[pix] - ya, rect.ty1[pix] - ya
        self.tx0, self.tx1 = rect.tx0[pix] - xa, rect.tx1[pix] - xa

    def resample(
        self,
        box: NDArray[Any],
        pos: NDArray[np.int64],
        out: NDArray[np.float32],
        out_sat: NDArray[np.bool_],
    ) -> None:
        """The window's samples and clipping flags of many frames: ``out[:, t]`` (``(n, T, 3)``)
        and ``out_sat[:, t]`` (``(n, T)``), texel-major, from the box codes ``box[pos[t]]``
        (``box`` ``(F, yb - ya, xb - xa, 3)``)."""
        r = self.rect
        _kernels.rectify_frames(
            box, pos, r.lut, self.ty0, self.ty1, self.tx0, self.tx1, self.ax, self.ay, r.sat,
            out, out_sat,
        )  # fmt: skip


class _TileSampler:
    """Robust means and clipping flags of every chart tile of a frame (one kernel call).

    Equal, bit for bit, to :func:`robust_mean` of each tile's linear values and to the fraction
    of its pixels with a channel at or above the saturation level (> 2 %)."""

    def __init__(
        self,
        tile_rc: list[tuple[NDArray[Any], NDArray[Any]]],
        lut: NDArray[np.float32],
        sat: int,
        max_code: int,
    ) -> None:
        self.rows = np.ascontiguousarray(np.concatenate([r for r, _ in tile_rc]), dtype=np.int64)
        self.cols = np.ascontiguousarray(np.concatenate([c for _, c in tile_rc]), dtype=np.int64)
        self.counts = np.array([r.size for r, _ in tile_rc], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(np.int64)
        ks = []
        for n in self.counts.tolist():  # as robust_mean
            k = int(np.floor(ROBUST_TRIM * n))
            if n - 2 * k < 1:
                k = (n - 1) // 2
            ks.append(max(k, 0))
        self.ks = np.array(ks, dtype=np.int64)
        self.lut = np.ascontiguousarray(lut, dtype=np.float32)
        self.sat = int(sat)
        self.order = (
            np.ascontiguousarray(np.argsort(self.lut, axis=0, kind="stable").T, dtype=np.int64)
            if max_code == 255
            else None
        )

    def __call__(self, img: NDArray[Any]) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        n_t = self.counts.shape[0]
        means = np.empty((n_t, 3), dtype=np.float32)
        nclip = np.empty(n_t, dtype=np.int64)
        args = (img, self.rows, self.cols, self.starts, self.counts, self.ks, self.lut)
        if self.order is not None:
            _kernels.tile_means_hist(*args, self.order, self.sat, means, nclip)
        else:
            _kernels.tile_means_sort(*args, self.sat, means, nclip)
        return means, nclip / self.counts > TILE_SATURATED_FRACTION


class _FrameBlock:
    """Per-frame arrays gathered into ``buffers`` (one row per frame), then emitted block-wise:
    each frame is filed under the columns of the passes that use it."""

    def __init__(self, buffers: list[NDArray[Any]]) -> None:
        self.buffers = buffers
        self.slots: list[int] = []
        self.cols: list[int] = []
        self.n = 0

    def _put(self, values: tuple[NDArray[Any], ...], cols: list[int]) -> None:
        if self.n == self.buffers[0].shape[0]:
            self.flush()
        for buf, v in zip(self.buffers, values, strict=True):
            buf[self.n] = v
        self.slots += [self.n] * len(cols)
        self.cols += cols
        self.n += 1

    def _emit(self, slots: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        if self.slots:
            self._emit(np.array(self.slots, dtype=np.int64), np.array(self.cols, dtype=np.int64))
        self.slots, self.cols, self.n = [], [], 0


class _ColumnBlock(_FrameBlock):
    """Frames' target samples gathered, then written column-block-wise into ``(P, T, ...)``
    (or handed to a :class:`SampleSink`)."""

    def __init__(
        self,
        target: NDArray[np.float32],
        target_sat: NDArray[np.bool_],
        k: int,
        sink: SampleSink | None = None,
        P: int | None = None,
    ):
        self.target, self.target_sat, self.sink = target, target_sat, sink
        P = target.shape[0] if P is None else P
        super().__init__(
            [np.empty((max(k, 1), P, 3), dtype=np.float32), np.empty((max(k, 1), P), np.bool_)]
        )

    def add(self, rect: NDArray[np.float32], rsat: NDArray[np.bool_], cols: list[int]) -> None:
        self._put((rect, rsat), cols)

    def _emit(self, slots: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        rects, rsats = self.buffers
        if self.sink is not None:
            self.sink.write(rects[slots], rsats[slots], cols)
        else:
            _kernels.scatter_columns(self.target, self.target_sat, rects, rsats, slots, cols)


class _CodeBlock(_FrameBlock):
    """Frames' crops (their codes) gathered, then handed to a ``wants_codes`` sink."""

    def __init__(self, sink: Any, k: int, shape: tuple[int, int, int], dtype: Any) -> None:
        self.sink = sink
        super().__init__([np.empty((max(k, 1), *shape), dtype=dtype)])

    def add(self, crop: NDArray[Any], _: Any, cols: list[int]) -> None:
        self._put((crop,), cols)

    def _emit(self, slots: NDArray[np.int64], cols: NDArray[np.int64]) -> None:
        self.sink.write_codes(self.buffers[0][slots], cols)


class SampleSink(Protocol):
    """Where :func:`sample_capture` puts the target samples instead of ``(P, T, 3)`` arrays.

    ``start`` is called once before the pass with the map's ``(R_y, R_x)`` and the number of
    columns ``T_all``; ``write`` receives blocks of columns in increasing column order:
    ``rect`` ``(n, P, 3)`` float32 and ``sat`` ``(n, P)`` bool of columns ``cols`` ``(n,)``
    (indices into the columns of the passes, the light-off frame included). ``finish``
    receives the ``(T_all,)`` mask of the columns kept (False only at a detected light-off
    frame) once every block is written.

    A sink with a true ``wants_codes`` attribute gets the frames' codes instead:
    ``start_codes(resolution, n_columns, rectifier)`` (a :class:`Rectifier`, which turns the
    codes into the samples) replaces ``start``, and ``write_codes(crops, cols)`` with ``crops``
    ``(n, h, w, 3)`` (each column's ``frame[y0:y1, x0:x1]``) replaces ``write``. The codes of
    the target's image window are a fraction of its float samples when the map is finer than
    the image (1280 x 720 texels of a 400 x 298-pixel target: 0.32 GB against 10.8 GB).
    """

    def start(self, resolution: tuple[int, int], n_columns: int) -> None: ...

    def write(
        self, rect: NDArray[np.float32], sat: NDArray[np.bool_], cols: NDArray[np.int64]
    ) -> None: ...

    def finish(self, keep: NDArray[np.bool_]) -> None: ...


def _need_corners(c: Any, capture: Capture, fld: str) -> NDArray[np.float64]:
    if c is None:
        raise InputError(
            "no corners given, and marker detection is not available",
            file=capture.path,
            field=fld,
            hint="Give the four image corners (0, 0), (W, 0), (W, H), (0, H) in pixels",
        )
    return np.asarray(c, dtype=np.float64)


def _drop_columns(a: NDArray[Any], keep: NDArray[np.bool_], chunk: int = 4096) -> NDArray[Any]:
    """Remove columns (axis 1) in place, chunk by chunk; returns a view of the kept columns."""
    nk = int(keep.sum())
    if nk == a.shape[1]:
        return a
    idx = np.nonzero(keep)[0]
    for r0 in range(0, a.shape[0], chunk):
        a[r0 : r0 + chunk, :nk] = a[r0 : r0 + chunk][:, idx]
    return a[:, :nk]


def _sampling_geometry(
    capture: Capture, chart: Any, shape: tuple[int, ...], resolution: Any, inset: float
) -> tuple[Any, ...]:
    """The target's size, homographies (target, chart), resolution and rectification maps, and
    every tile's pixels (rows, cols)."""
    size = np.asarray(capture.target_size_mm, dtype=np.float64)
    Ht = homography_from_corners(
        _need_corners(capture.target_corners_px, capture, "target.corners_px"),
        size,
        file=capture.path,
        field="target.corners_px",
        image_shape=shape,
    )
    Hc = homography_from_corners(
        _need_corners(capture.chart_corners_px, capture, "chart.corners_px"),
        chart.size_mm,
        file=capture.path,
        field="chart.corners_px",
        image_shape=shape,
    )
    res = native_resolution(Ht, size) if resolution is None else as_resolution(resolution)
    map_x, map_y = rectify_maps(Ht, size, res)
    tile_rc = []
    for i, t in enumerate(chart.tiles):
        rr, cc = tile_pixels(Hc, t.rect_mm, inset, image_shape=shape)
        if rr.size == 0:
            raise InputError(
                f"chart tile {t.name!r} covers no image pixel",
                file=capture.path,
                field="chart.corners_px",
                value=capture.chart_corners_px.tolist(),
                hint=f"Check the chart corners (tile {i}, rect_mm {list(t.rect_mm)})",
            )
        tile_rc.append((rr, cc))
    return size, Ht, Hc, res, map_x, map_y, tile_rc


def _target_window(
    fx: NDArray[np.float64], fy: NDArray[np.float64], h_img: int, w_img: int
) -> tuple[int, int, int, int]:
    """x0, y0, x1, y1 (end-exclusive) of the image window holding every bilinear tap of the
    target texels (``fx``, ``fy``: the floors of the rectification maps)."""
    x0 = int(min(max(0, fx.min()), w_img - 1))
    y0 = int(min(max(0, fy.min()), h_img - 1))
    x1 = int(max(min(w_img, fx.max() + 2), x0 + 1))
    y1 = int(max(min(h_img, fy.max() + 2), y0 + 1))
    return x0, y0, x1, y1


def _rows_read(y1: int, tile_rc: list[Any]) -> int:
    """The frame rows sampling reads: the target's window (rows < y1) and the tiles' pixels."""
    return max(y1, max(int(r.max()) + 1 for r, _ in tile_rc))


def frame_rows(capture: Capture, chart: Any = None, resolution: Any = None) -> int:
    """How many rows of each frame :func:`sample_capture` reads (from the top): a frame folder's
    PNGs are decoded only that far (:mod:`.png`); benchmarks time bare decoding with it."""
    from ..chart.spec import load_chart

    chart = load_chart(capture.chart_spec) if chart is None else chart
    shape = open_frames(capture).shape
    *_, map_x, map_y, tile_rc = _sampling_geometry(capture, chart, shape, resolution, TILE_INSET)
    y1 = _target_window(np.floor(map_x), np.floor(map_y), shape[0], shape[1])[3]
    return _rows_read(y1, tile_rc)


def sample_capture(
    capture: Capture,
    *,
    chart: Any = None,
    resolution: int | tuple[int, int] | None = None,
    progress: bool = True,
    inset: float = TILE_INSET,
    sink: SampleSink | None = None,
) -> Samples:
    """Sample a capture in one streaming pass over its frames (method.md §4, step 1).

    Parameters
    ----------
    capture
        A loaded capture (:func:`~pocketrefl.capture.spec.load_capture`).
    chart
        The chart (:class:`pocketrefl.chart.Chart`); default: ``capture.chart_spec`` loaded.
    resolution
        Target texels ``(R_y, R_x)`` or one int; default
        :func:`~pocketrefl.capture.geometry.native_resolution` (≈ the image pixels covered).
    progress
        Show one rich progress bar over the frames.
    inset
        Fraction of each tile's size left out on every side.
    sink
        Optional :class:`SampleSink` that receives the target samples block by block (e.g. the
        tile store of :mod:`pocketrefl.scale.store`); the returned ``target`` and
        ``target_saturated`` are then empty ``(0, T, 3)`` and ``(0, T)`` arrays, and memory
        stays bounded whatever the capture size. The values the sink gets are bit for bit the
        ones the arrays would hold.

    Returns
    -------
    :class:`Samples`; float32 relative linear values (through the capture's camera response).
    """
    from ..chart.spec import load_chart

    if chart is None:
        chart = load_chart(capture.chart_spec)
    src = open_frames(capture)
    n_all = len(src)
    h_img, w_img = src.shape[:2]
    max_code = src.max_code
    sat = capture.saturation_for(max_code)
    lut = linearize_lut(capture.camera_response, max_code)

    size, Ht, Hc, res, map_x, map_y, tile_rc = _sampling_geometry(
        capture, chart, src.shape, resolution, inset
    )
    P = res[0] * res[1]
    tiles = list(chart.tiles)
    n_t = len(tiles)

    # Region of interest of the target (every bilinear tap): the crop each frame hands over;
    # the tile pixels are gathered from the frame directly.
    rectifier = Rectifier.from_maps(map_x, map_y, (h_img, w_img), lut, sat)
    x0, y0, x1, y1 = rectifier.x0, rectifier.y0, rectifier.x1, rectifier.y1
    hc, wc = rectifier.crop_shape
    counts = np.array([r.size for r, _ in tile_rc], dtype=np.int64)
    # the frame rows anything reads: the frames below them need not be decoded (PNG folders)
    rows = _rows_read(y1, tile_rc)
    tstate = _TileSampler(tile_rc, lut, sat, max_code)
    # A sink that stores the crops' codes (the tile store) gets them instead of the samples.
    codes = bool(getattr(sink, "wants_codes", False))

    def work(idx: int, img: NDArray[Any]) -> _FrameSamples:
        """Everything of one frame (runs in a worker thread: the kernels drop the GIL)."""
        crop = img[y0:y1, x0:x1]
        means, tclip = tstate(img)
        if codes:
            return crop.copy(), None, means, tclip  # its own memory: kept past the frame
        rect, rsat = rectifier(crop)
        return rect, rsat, means, tclip

    # Frame selection.
    light_off = capture.light_off_frame
    passes = capture.resolve_passes(n_all, light_off)
    cols: list[tuple[int, int]] = []
    for k, p in enumerate(passes):
        cols += [(f, k) for f in range(p.first_frame, p.last_frame + 1) if f != light_off]
    if not cols:
        raise InputError(
            "the passes hold no frame besides the light-off one", file=capture.path, field="passes"
        )
    frame_cols: dict[int, list[int]] = {}
    for j, (f, _) in enumerate(cols):
        frame_cols.setdefault(f, []).append(j)
    needed = set(frame_cols)
    needed |= set(range(n_all)) if light_off is None else {light_off}
    T = len(cols)

    P_kept = P if sink is None else 0
    target = np.empty((P_kept, T, 3), dtype=np.float32)
    target_sat = np.zeros((P_kept, T), dtype=np.bool_)
    tvals = np.empty((n_t, T, 3), dtype=np.float32)
    tsat = np.zeros((n_t, T), dtype=np.bool_)
    lamb = chart.index(chart.lambertian.name)
    off: tuple[float, int, NDArray[np.float32], NDArray[np.float32]] | None = None
    if codes:
        crop_bytes = hc * wc * 3 * src.dtype.itemsize
        block: _ColumnBlock | _CodeBlock = _CodeBlock(
            sink, min(T, max(1, _BLOCK_BYTES // crop_bytes)), (hc, wc, 3), src.dtype
        )
        sink.start_codes(res, T, rectifier)
    else:
        k_block = min(_BLOCK_FRAMES, T, max(1, _BLOCK_BYTES // (13 * P)))
        block = _ColumnBlock(target, target_sat, k_block, sink, P)
        if sink is not None:
            sink.start(res, T)
    seen = 0

    from rich.progress import Progress

    n_cv = cv2.getNumThreads()
    cv2.setNumThreads(1)  # the frame workers are the parallelism; no nested cv2 pools
    try:
        with Progress(disable=not progress, transient=True) as bar:
            task = bar.add_task("sampling frames", total=len(needed))
            for idx, (rect, rsat, means, tclip) in src.map(work, sorted(needed), rows=rows):
                fcols = frame_cols.get(idx, ())
                if fcols:
                    block.add(rect, rsat, fcols)
                for j in fcols:
                    tvals[:, j] = means
                    tsat[:, j] = tclip
                if light_off is None:
                    level = float(means[lamb].mean())
                    if off is None or level < off[0]:
                        off = (level, idx, rect, means)
                elif idx == light_off:
                    off = (0.0, idx, rect, means)
                seen += 1
                bar.advance(task)
            block.flush()
    finally:
        cv2.setNumThreads(n_cv)
    if seen != len(needed) or off is None:  # pragma: no cover - sources raise first
        raise InputError(f"only {seen} of {len(needed)} frames could be read", file=src.path)
    if codes:  # the light-off frame's samples, from its crop
        off = (off[0], off[1], rectifier(off[2])[0], off[3])

    frame_indices = np.array([f for f, _ in cols], dtype=np.int64)
    pass_ids = np.array([k for _, k in cols], dtype=np.int32)
    keep = np.ones(T, dtype=np.bool_)
    if light_off is None:
        keep = frame_indices != off[1]
        if not keep.any():
            raise InputError(
                "the passes hold no frame besides the (detected) light-off one",
                file=capture.path,
                field="passes",
            )
        target = _drop_columns(target, keep)
        target_sat = _drop_columns(target_sat, keep)
        tvals = _drop_columns(tvals, keep)
        tsat = _drop_columns(tsat, keep)
        frame_indices, pass_ids = frame_indices[keep], pass_ids[keep]
    if sink is not None:
        sink.finish(keep)

    return Samples(
        target=target,
        target_saturated=target_sat,
        tiles=tvals,
        tiles_saturated=tsat,
        light_off=LightOff(int(off[1]), light_off is None, off[2], off[3]),
        frame_indices=frame_indices,
        pass_ids=pass_ids,
        passes=passes,
        resolution=res,
        size_mm=size,
        target_homography=Ht,
        chart_homography=Hc,
        tile_names=[t.name for t in tiles],
        tile_roles=[t.role for t in tiles],
        lambertian_index=int(lamb),
        tile_pixel_counts=counts,
        image_shape=(int(h_img), int(w_img)),
        max_code=int(max_code),
        saturation_level=int(sat),
        extra={"capture": capture.path},
    )
