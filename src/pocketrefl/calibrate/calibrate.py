"""Calibration of every sequence (method.md §4, Eqs. 5–7 of Ren et al. 2011).

Per target texel and chart tile, per colour channel, with sequences of relative linear values
(already linearized by :func:`pocketrefl.capture.sample.sample_capture`):

1. :func:`subtract_ambient`: minus the light-off frame → *partially calibrated* r̃(t);
2. :func:`divide_lambertian`: ÷ the Lambertian tile's r̃_L(t) (Eq. 5) → *calibrated* r̄(t);
3. for matching only: :func:`luminance` (mean of the channels), :func:`repair_saturated`
   (Gaussian over clipped runs), :func:`normalize_robust` (Eq. 7).

:func:`calibrate` runs them on a :class:`~pocketrefl.capture.sample.Samples` and returns a
:class:`Calibrated`; for the target texels all the steps run fused in one parallel numba pass
per texel (``_kernels.calibrate_rows``), equal bit for bit to the array functions chained, with
no ``(P, T, 3)`` temporary. Array functions put time on the second-to-last axis for RGB data
``(..., T, 3)`` and on the last axis for scalar signals ``(..., T)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError, ShapeError
from . import _kernels

if TYPE_CHECKING:  # pragma: no cover
    from ..capture.sample import Samples

__all__ = [
    "Calibrated",
    "calibrate",
    "subtract_ambient",
    "divide_lambertian",
    "normalize_robust",
    "repair_saturated",
    "luminance",
    "matching_signal",
    "fill_invalid_frames",
    "check_chart_signal",
    "LAMBERTIAN_FLOOR",
    "TILES_ALIKE_SPREAD",
]

LAMBERTIAN_FLOOR = 1e-3
"""Default darkest usable Lambertian value r̃_L (relative linear units, 1 = top code value)."""

TILES_ALIKE_SPREAD = 0.1
"""Spread of the tiles' median calibrated luminances below which they count as all alike
(:func:`check_chart_signal`): the chart corners then point at one uniform surface."""


def _f32(a: ArrayLike) -> NDArray[np.float32]:
    return np.ascontiguousarray(a, dtype=np.float32)


def subtract_ambient(
    seq: ArrayLike,
    off: ArrayLike,
    *,
    out: NDArray[np.float32] | None = None,
    off_scale: ArrayLike | None = None,
) -> NDArray[np.float32]:
    """Remove ambient light: r̃(t) = max(r(t) − k(t) r_off, 0) (method.md §4, step 2).

    Parameters
    ----------
    seq
        ``(..., T, C)`` linear sequences r(t).
    off
        ``(..., C)`` linear values of the light-off frame, one per sequence.
    out
        Optional float32 output of ``seq``'s shape (may be ``seq`` itself for in-place).
    off_scale
        Optional ``(T, C)`` factors k(t) of the light-off values per frame: the exposure and
        white balance of frame t relative to the light-off frame's (e.g.
        :attr:`pocketrefl.geometry.LightEstimate.exposure_ratio`). ``None``: k = 1, the paper's
        plain subtraction, which removes too much ambient wherever auto-exposure darkened the
        frame (docs/research/locality).

    Returns
    -------
    ``(..., T, C)`` float32 partially calibrated sequences, clipped at 0.
    """
    s = np.asarray(seq)
    o = np.asarray(off, dtype=np.float32)
    if s.ndim < 2 or o.shape != s.shape[:-2] + s.shape[-1:]:
        raise ShapeError("off", f"{s.shape[:-2] + s.shape[-1:]} (seq {s.shape} without T)", o.shape)
    o = o[..., None, :]
    if off_scale is not None:
        k = _off_scale(off_scale, s.shape[-2:])
        o = np.multiply(o, k, dtype=np.float32)
    if out is None:
        out = np.empty(s.shape, dtype=np.float32)
    np.subtract(s, o, out=out, dtype=np.float32, casting="unsafe")
    np.maximum(out, 0.0, out=out)
    return out


def _off_scale(off_scale: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float32]:
    """``off_scale`` as a checked, contiguous float32 ``(T, C)`` array of finite values > 0."""
    k = np.ascontiguousarray(off_scale, dtype=np.float32)
    if k.shape != tuple(shape):
        raise ShapeError("off_scale", f"(T, C) = {tuple(shape)}", k.shape)
    if not np.all(np.isfinite(k) & (k > 0)):
        raise InputError(
            "the light-off scale factors must be finite and positive",
            field="off_scale",
            value=float(k[~(np.isfinite(k) & (k > 0))][0]),
            hint="Pass None for the plain light-off subtraction",
        )
    return k


def divide_lambertian(
    seq: ArrayLike, lambertian_seq: ArrayLike, *, floor: float = LAMBERTIAN_FLOOR
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Calibrated sequences r̄(t) = r̃(t) / r̃_L(t) (Eq. 5 of Ren et al. 2011).

    Division by the Lambertian tile's partially calibrated sequence, per channel and frame,
    cancels the unknown time-varying exposure, white balance, light distance and approximate
    cosine factor.

    Parameters
    ----------
    seq
        ``(..., T, C)`` partially calibrated sequences r̃(t) (linear).
    lambertian_seq
        ``(T, C)`` the Lambertian tile's r̃_L(t).
    floor
        Frames where any channel of r̃_L is below ``floor`` (or not finite) are *too dark*:
        flagged invalid and set to 0 instead of divided by almost 0.

    Returns
    -------
    calibrated : (..., T, C) float32
        r̄(t); 0 at invalid frames.
    valid : (T,) bool
        Frames where the Lambertian tile was bright enough.
    """
    s = np.asarray(seq)
    lam = np.asarray(lambertian_seq, dtype=np.float32)
    if s.ndim < 2 or lam.shape != s.shape[-2:]:
        raise ShapeError("lambertian_seq", f"(T, C) = {s.shape[-2:]}", lam.shape)
    if not floor > 0:
        raise InputError("floor must be positive", field="floor", value=floor)
    valid = np.all(np.isfinite(lam) & (lam >= floor), axis=-1)
    out = np.zeros(s.shape, dtype=np.float32)
    safe = np.where(valid[:, None], lam, np.float32(1.0))
    np.divide(
        s,
        safe,
        out=out,
        where=np.broadcast_to(valid[:, None], lam.shape),
        dtype=np.float32,
        casting="unsafe",
    )
    return out, valid


def luminance(seq: ArrayLike) -> NDArray[np.float32]:
    """The matching signal of an RGB sequence: the mean of its channels.

    ``(..., C)`` → ``(...)`` float32 (same encoding as the input: linear in, linear out).
    """
    x = np.asarray(seq, dtype=np.float32)
    if x.shape[-1:] == (3,):  # explicit sum: much faster than a reduction over a short axis
        return (x[..., 0] + x[..., 1] + x[..., 2]) * np.float32(1.0 / 3.0)
    return x.mean(axis=-1, dtype=np.float32)


def _finite_or_zero(x: NDArray[np.float32]) -> NDArray[np.float32]:
    """Replace NaN and infinities by 0, in place (fast path when all are finite)."""
    if not np.isfinite(x).all():
        np.nan_to_num(x, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    return x


def _rows(a: NDArray[Any]) -> NDArray[Any]:
    return a.reshape(-1, a.shape[-1]) if a.ndim else a.reshape(1, 1)


def normalize_robust(
    seq: ArrayLike, *, n: int = 10, valid: ArrayLike | None = None
) -> NDArray[np.float32]:
    """Normalized sequences r̂ = (r̄ − r̄_min) / (r̄_max − r̄_min) (Eq. 7 of Ren et al. 2011).

    Parameters
    ----------
    seq
        ``(..., T)`` calibrated signals r̄(t).
    n
        r̄_min / r̄_max are the means of the ``n`` smallest / largest valid values (the paper:
        10), robust to noise; fewer valid values → all of them.
    valid
        Optional ``(..., T)`` or ``(T,)`` bool: the samples used for r̄_min and r̄_max.

    Returns
    -------
    ``(..., T)`` float32. Every sample is normalized (values may leave [0, 1] slightly; the
    robust extremes are means); a flat sequence (or one with no valid value) gives zeros; non-
    finite samples give 0.
    """
    x = np.asarray(seq, dtype=np.float32)
    if x.ndim == 0:
        raise ShapeError("seq", "(..., T)", x.shape)
    if int(n) < 1:
        raise InputError("n must be at least 1", field="n", value=n)
    if valid is None:
        v = np.ones(x.shape, dtype=np.uint8)
    else:
        v = np.asarray(valid, dtype=bool)
        try:
            v = np.broadcast_to(v, x.shape)
        except ValueError:
            raise ShapeError("valid", f"{x.shape} or ({x.shape[-1]},)", v.shape) from None
        v = v.astype(np.uint8)
    xr = _f32(_rows(x))
    out = np.empty_like(xr)
    _kernels.normalize_rows(xr, np.ascontiguousarray(_rows(v)), int(n), out)
    return out.reshape(x.shape)


def repair_saturated(
    seq: ArrayLike, saturated: ArrayLike, *, n_side: int = 15, max_gain: float = 10.0
) -> NDArray[np.float32]:
    """Replace clipped runs by a fitted 1-D Gaussian, for matching only (method.md §4.5).

    Each maximal run of saturated samples is replaced by a·exp(−(t−μ)²/(2σ²)) fitted to the
    nearest ``n_side`` unsaturated samples on each side (the paper: 10–20), by weighted linear
    least squares on ln r (weights r², Guo 2011). The repaired value is the larger of the fit and
    the clipped value (a clipped sample is a lower bound), capped at ``max_gain`` times the run's
    largest clipped value. Fallbacks: with one side missing (a run at either end of the
    sequence) the fit uses the other side alone and its peak may lie beyond the missing side; a
    failed fit (too few positive samples, a non-concave log fit, a peak outside the run) leaves
    the clipped values. Never produces NaN.

    Parameters
    ----------
    seq
        ``(..., T)`` calibrated signals (e.g. :func:`luminance` of r̄).
    saturated
        ``(..., T)`` bool clipping flags.
    n_side
        Unsaturated samples used on each side.
    max_gain
        Cap of the repaired peak relative to the clipped level.

    Returns
    -------
    ``(..., T)`` float32.
    """
    x = np.asarray(seq, dtype=np.float32)
    s = np.asarray(saturated, dtype=bool)
    if s.shape != x.shape:
        raise ShapeError("saturated", str(x.shape), s.shape)
    if int(n_side) < 2:
        raise InputError("n_side must be at least 2", field="n_side", value=n_side)
    xr = _f32(_rows(x))
    out = np.empty_like(xr)
    _kernels.repair_rows(
        xr, np.ascontiguousarray(_rows(s), dtype=np.uint8), int(n_side), float(max_gain), out
    )
    return _finite_or_zero(out).reshape(x.shape)


def fill_invalid_frames(seq: ArrayLike, valid: ArrayLike) -> NDArray[np.float32]:
    """Fill the invalid frames of ``(..., T)`` signals by linear interpolation in t.

    ``valid`` is ``(T,)`` (shared by every sequence); before the first / after the last valid
    frame the nearest valid value is held. No valid frame → zeros.
    """
    x = np.array(seq, dtype=np.float32)
    v = np.asarray(valid, dtype=bool)
    if v.shape != x.shape[-1:]:
        raise ShapeError("valid", f"({x.shape[-1]},)", v.shape)
    if v.all():
        return x
    good = np.nonzero(v)[0]
    if good.size == 0:
        return np.zeros_like(x)
    bad = np.nonzero(~v)[0]
    k = np.searchsorted(good, bad)
    lo = good[np.clip(k - 1, 0, good.size - 1)]
    hi = good[np.clip(k, 0, good.size - 1)]
    w = np.where(hi != lo, (bad - lo) / np.maximum(hi - lo, 1), 0.0).astype(np.float32)
    w = np.where(bad < good[0], 1.0, w).astype(np.float32)  # before the first valid: hold
    x[..., bad] = (1 - w) * x[..., lo] + w * x[..., hi]
    return x


def matching_signal(
    calibrated: ArrayLike,
    saturated: ArrayLike,
    frame_valid: ArrayLike,
    *,
    n: int = 10,
    n_side: int = 15,
) -> NDArray[np.float32]:
    """The signal DTW matches: normalized luminance with Gaussian repair (method.md §4.4–5).

    luminance of r̄ → invalid frames filled by interpolation (:func:`fill_invalid_frames`) →
    clipped runs repaired (:func:`repair_saturated`) → Eq. 7 (:func:`normalize_robust`, extremes
    over the valid frames).

    Parameters
    ----------
    calibrated
        ``(..., T, 3)`` calibrated sequences r̄.
    saturated
        ``(..., T)`` bool clipping flags of the sequences.
    frame_valid
        ``(T,)`` bool: frames where Eq. 5 was defined.

    Returns
    -------
    ``(..., T)`` float32.
    """
    lum = _finite_or_zero(luminance(calibrated))
    fv = np.asarray(frame_valid, dtype=bool)
    lum = fill_invalid_frames(lum, fv)
    sat = np.asarray(saturated, dtype=bool) & fv
    rep = repair_saturated(lum, sat, n_side=n_side)
    return normalize_robust(rep, n=n, valid=fv)


@dataclass
class Calibrated:
    """Calibrated sequences of a capture (method.md §4).

    Attributes
    ----------
    target_partial
        ``(P, T, 3)`` float32 partially calibrated r̃ (ambient removed; linear); ``None`` when
        :func:`calibrate` was called with ``keep_partial=False``.
    target
        ``(P, T, 3)`` float32 calibrated r̄ = r̃ / r̃_L (Eq. 5); 0 at invalid frames.
    target_valid
        ``(P, T)`` bool: not saturated, Lambertian tile usable, finite.
    target_match
        ``(P, T)`` float32 matching signal (normalized luminance, clipped runs repaired).
    tiles_partial, tiles, tiles_valid, tiles_match
        The same for the chart tiles, ``(n_tiles, T, ...)``, chart order (the Lambertian tile's
        calibrated sequence is 1 wherever valid).
    target_saturated, tiles_saturated
        The clipping flags of the samples.
    frame_valid
        ``(T,)`` bool: the Lambertian tile is bright enough (>= floor) and not saturated.
    lambertian_index
        Row of the Lambertian tile.
    tile_names, tile_roles, frame_indices, pass_ids, resolution, size_mm
        Copied from the samples.
    """

    target_partial: NDArray[np.float32] | None
    target: NDArray[np.float32]
    target_valid: NDArray[np.bool_]
    target_match: NDArray[np.float32]
    tiles_partial: NDArray[np.float32]
    tiles: NDArray[np.float32]
    tiles_valid: NDArray[np.bool_]
    tiles_match: NDArray[np.float32]
    target_saturated: NDArray[np.bool_]
    tiles_saturated: NDArray[np.bool_]
    frame_valid: NDArray[np.bool_]
    lambertian_index: int
    tile_names: list[str]
    tile_roles: list[str]
    frame_indices: NDArray[np.int64]
    pass_ids: NDArray[np.int32]
    resolution: tuple[int, int]
    size_mm: NDArray[np.float64]
    extra: dict[str, Any] = field(default_factory=dict)


def calibrate(
    samples: Samples,
    chart: Any = None,
    *,
    floor: float = LAMBERTIAN_FLOOR,
    n: int = 10,
    n_side: int = 15,
    keep_partial: bool = True,
    scale: ArrayLike | None = None,
    overwrite: bool = False,
    off_scale: ArrayLike | None = None,
    unlit: Sequence[str] = (),
) -> Calibrated:
    """Calibrate every target texel and chart tile of a sampled capture (method.md §4).

    ``keep_partial=False`` does not keep the target's partially calibrated sequences (the
    reconstruction does not need them; at 256 × 256 × 900 they take 708 MB).

    ``scale`` (``(3,)``, e.g. the Lambertian standard's albedo d_L) multiplies the calibrated
    sequences ``target`` and ``tiles`` per channel, at no extra pass over the data: bit for bit
    ``cal.target *= scale; cal.tiles *= scale`` after an unscaled call. Everything else (the
    matching signals, validity, the partial sequences) is computed from the unscaled r̄ as
    without it.

    ``overwrite=True`` writes the calibrated target over ``samples.target`` (when that is a
    C-contiguous float32 array; else over its converted copy) instead of a new ``(P, T, 3)``
    array: ``cal.target`` is then ``samples.target``, and the samples no longer hold the linear
    values. For a caller that does not need the samples afterwards (the pipeline); it saves the
    allocation and first touch of 708 MB at 256 × 256 × 900.

    ``off_scale`` (``(T, 3)``) scales the light-off values per frame before they are
    subtracted, for tiles and target alike (:func:`subtract_ambient`); ``None``: Eq. 5 as the
    paper.

    ``unlit`` names specular tiles a light model says the sweep never reaches
    (:func:`pocketrefl.reconstruct.locality.unlit_tiles`): :func:`check_chart_signal` does not
    refuse them for staying dark.

    Parameters
    ----------
    samples
        From :func:`pocketrefl.capture.sample.sample_capture`.
    chart
        Optional chart; its Lambertian tile is looked up by name (else the samples' index).
    floor
        Darkest usable Lambertian value (:func:`divide_lambertian`).
    n
        Count of extremes averaged by Eq. 7 (:func:`normalize_robust`).
    n_side
        Unsaturated samples per side of the Gaussian repair (:func:`repair_saturated`).

    Returns
    -------
    :class:`Calibrated`. Validity: a sample is valid if it is not saturated, the Lambertian tile
    is bright enough and unsaturated at that frame, and the calibrated value is finite.

    Raises
    ------
    InputError
        When the chart tiles carry no usable signal (:func:`check_chart_signal`): the
        Lambertian tile never usable, a specular reference never lit, or every tile alike.
    """
    sc = None
    if scale is not None:
        sc = np.asarray(scale, dtype=np.float32)
        if sc.shape != (3,):
            raise ShapeError("scale", "(3,)", sc.shape)
    lamb = samples.lambertian_index
    if chart is not None:
        lamb = samples.tile_names.index(chart.lambertian.name)
    T = samples.tiles.shape[1]
    k = np.ones((T, 3), np.float32) if off_scale is None else _off_scale(off_scale, (T, 3))
    tiles_partial = subtract_ambient(samples.tiles, samples.light_off.tiles, off_scale=k)
    lam = tiles_partial[lamb]
    tiles_cal, ok = divide_lambertian(tiles_partial, lam, floor=floor)
    frame_valid = ok & ~samples.tiles_saturated[lamb]
    bad = np.nonzero(~frame_valid)[0]
    if bad.size:  # Lambertian tile clipped: Eq. 5 is undefined there too
        tiles_cal[:, bad] = 0.0
    check_chart_signal(
        samples, tiles_partial, tiles_cal, frame_valid, chart, floor=floor, unlit=unlit
    )
    tiles_valid = ~samples.tiles_saturated & frame_valid[None, :]
    tiles_valid &= np.isfinite(luminance(tiles_cal))
    target_partial, target_cal, target_valid, target_match = _calibrate_target(
        samples.target,
        samples.light_off.target,
        k,
        lam,
        frame_valid,
        samples.target_saturated,
        n=n,
        n_side=n_side,
        keep_partial=keep_partial,
        scale=sc,
        overwrite=overwrite,
    )
    tiles_match = matching_signal(
        tiles_cal, samples.tiles_saturated, frame_valid, n=n, n_side=n_side
    )
    if scale is not None:
        tiles_cal *= sc
    return Calibrated(
        target_partial=target_partial,
        target=target_cal,
        target_valid=target_valid,
        target_match=target_match,
        tiles_partial=tiles_partial,
        tiles=tiles_cal,
        tiles_valid=tiles_valid,
        tiles_match=tiles_match,
        target_saturated=samples.target_saturated,
        tiles_saturated=samples.tiles_saturated,
        frame_valid=frame_valid,
        lambertian_index=int(lamb),
        tile_names=list(samples.tile_names),
        tile_roles=list(samples.tile_roles),
        frame_indices=samples.frame_indices,
        pass_ids=samples.pass_ids,
        resolution=samples.resolution,
        size_mm=samples.size_mm,
    )


def _fill_plan(
    valid: NDArray[np.bool_],
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.float32], bool]:
    """The interpolation of :func:`fill_invalid_frames` for ``(T,)`` ``valid``: the invalid
    frames, their two neighbours and float32 weights (computed as there), and "no valid frame"."""
    e = np.zeros(0, dtype=np.int64)
    if valid.all():
        return e, e, e, np.zeros(0, dtype=np.float32), False
    good = np.nonzero(valid)[0]
    if good.size == 0:
        return e, e, e, np.zeros(0, dtype=np.float32), True
    bad = np.nonzero(~valid)[0]
    k = np.searchsorted(good, bad)
    lo = good[np.clip(k - 1, 0, good.size - 1)]
    hi = good[np.clip(k, 0, good.size - 1)]
    w = np.where(hi != lo, (bad - lo) / np.maximum(hi - lo, 1), 0.0).astype(np.float32)
    w = np.where(bad < good[0], 1.0, w).astype(np.float32)
    i64 = np.int64
    return bad.astype(i64), lo.astype(i64), hi.astype(i64), np.ascontiguousarray(w), False


def _calibrate_target(
    seq: ArrayLike,
    off: ArrayLike,
    off_scale: NDArray[np.float32],
    lam: NDArray[np.float32],
    frame_valid: NDArray[np.bool_],
    saturated: ArrayLike,
    *,
    n: int,
    n_side: int,
    max_gain: float = 10.0,
    keep_partial: bool = True,
    scale: NDArray[np.float32] | None = None,
    overwrite: bool = False,
) -> tuple[NDArray[np.float32] | None, NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32]]:
    """``(partial, calibrated, valid, match)`` of ``(P, T, 3)`` sequences in one fused kernel.

    Equal, bit for bit, to :func:`subtract_ambient` → :func:`divide_lambertian` (zeroed at the
    invalid frames) → the validity of :func:`calibrate` → :func:`matching_signal`, without their
    ``(P, T, 3)`` and ``(P, T)`` temporaries: only the four outputs are allocated. ``scale``
    (3,) then multiplies the stored calibrated values (as ``calibrated *= scale``);
    ``overwrite`` writes them over ``seq`` (its float32 contiguous form) instead of a new array."""
    s = _f32(seq)
    o = _f32(off)
    if s.ndim != 3 or s.shape[-1] != 3 or o.shape != (s.shape[0], 3):
        raise ShapeError("off", f"{(s.shape[0], 3)} (seq {s.shape} without T)", o.shape)
    P, T = s.shape[:2]
    fv = np.ascontiguousarray(frame_valid, dtype=np.bool_)
    sat = np.ascontiguousarray(saturated, dtype=np.bool_)
    if fv.shape != (T,) or lam.shape != (T, 3):
        raise ShapeError("frame_valid", f"({T},)", fv.shape)
    if sat.shape != (P, T):
        raise ShapeError("saturated", str((P, T)), sat.shape)
    if int(n) < 1:
        raise InputError("n must be at least 1", field="n", value=n)
    if int(n_side) < 2:
        raise InputError("n_side must be at least 2", field="n_side", value=n_side)
    fill_t, fill_lo, fill_hi, fill_w, fill_zero = _fill_plan(fv)
    partial = np.empty((P, T, 3) if keep_partial else (1, 1, 3), dtype=np.float32)
    cal = s if overwrite and s.flags.writeable else np.empty((P, T, 3), dtype=np.float32)
    sc = np.ones(3, np.float32) if scale is None else np.ascontiguousarray(scale, np.float32)
    valid = np.empty((P, T), dtype=np.bool_)
    match = np.empty((P, T), dtype=np.float32)
    _kernels.calibrate_rows(
        s, o, _f32(off_scale), _f32(lam), fv, sat, fill_t, fill_lo, fill_hi, fill_w,
        bool(fill_zero), int(n), int(n_side), float(max_gain), bool(keep_partial), sc, partial,
        cal, valid, match,
    )  # fmt: skip
    return (partial if keep_partial else None), cal, valid, match


_CORNERS_HINT = (
    "Check that chart.corners_px points at the chart's corners (0, 0), (W, 0), (W, H), (0, H) "
    "and that the light sweeps over the chart"
)


def check_chart_signal(
    samples: Samples,
    tiles_partial: NDArray[np.float32],
    tiles_cal: NDArray[np.float32],
    frame_valid: NDArray[np.bool_],
    chart: Any = None,
    *,
    floor: float = LAMBERTIAN_FLOOR,
    unlit: Sequence[str] = (),
) -> None:
    """Refuse a capture whose chart tiles carry no usable signal (wrong corners, covered tiles).

    Raises :class:`InputError` (naming the capture file and ``chart.corners_px``) when

    * no frame has a usable Lambertian tile: r̃_L below ``floor`` or clipped in every frame, so
      Eq. 5 is undefined throughout;
    * a specular reference never lights up: its ambient-free luminance stays below ``floor`` in
      every frame (unless ``unlit`` names it: a light model then says the sweep never reaches
      its highlight, e.g. a near-mirror tile beside a large target at -1 EV);
    * (with ``chart``) the tiles all look alike: the medians over the valid frames of their
      calibrated luminances spread by less than :data:`TILES_ALIKE_SPREAD` although the chart's
      diffuse albedos relative to the Lambertian standard spread by more than 0.5, i.e. every
      tile samples the same surface.

    Parameters
    ----------
    samples
        The sampled capture (tile names and roles, saturation flags; ``extra["capture"]`` is the
        capture file named in errors).
    tiles_partial
        ``(n_tiles, T, 3)`` partially calibrated tile sequences r̃ (linear).
    tiles_cal
        ``(n_tiles, T, 3)`` calibrated tile sequences r̄ (Eq. 5).
    frame_valid
        ``(T,)`` bool: frames where the Lambertian tile is usable.
    chart
        Optional chart, for the expected albedos.
    floor
        Darkest usable value (relative linear units).
    unlit
        Names of specular tiles that may stay dark.
    """
    file = samples.extra.get("capture")
    lamb = samples.lambertian_index
    if chart is not None:
        lamb = samples.tile_names.index(chart.lambertian.name)
    lam_name = samples.tile_names[lamb]
    lum = luminance(tiles_partial)  # (n_tiles, T)
    lum = np.where(np.isfinite(lum), lum, np.float32(0.0))
    if not np.any(frame_valid):
        top = float(lum[lamb].max(initial=0.0))
        if np.all(samples.tiles_saturated[lamb]):
            problem = f"the Lambertian tile {lam_name!r} is clipped in every frame"
        else:
            problem = (
                f"the Lambertian tile {lam_name!r} never lights up: its ambient-free value stays "
                f"below {floor:g} in every frame (brightest {top:.3g})"
            )
        raise InputError(problem, file=file, field="chart.corners_px", hint=_CORNERS_HINT)
    for j, role in enumerate(samples.tile_roles):
        if role != "specular" or samples.tile_names[j] in unlit:
            continue
        top = float(lum[j].max(initial=0.0))
        if not top >= floor:
            raise InputError(
                f"chart tile {samples.tile_names[j]!r} never lights up: its ambient-free "
                f"value stays below {floor:g} in every frame (brightest {top:.3g})",
                file=file,
                field="chart.corners_px",
                hint=_CORNERS_HINT + ", and that nothing covers the tile",
            )
    if chart is None or len(samples.tile_names) < 3:
        return
    cal = luminance(tiles_cal[:, frame_valid])
    cal = np.where(np.isfinite(cal), cal, np.float32(0.0))
    med = np.median(cal, axis=1)
    if float(med.max() - med.min()) >= TILES_ALIKE_SPREAD:
        return
    from ..brdf.split import split  # only now: splitting every tile takes a moment

    d_lamb = float(np.mean(chart.lambertian.brdf.diffuse))
    if not d_lamb > 0:
        return
    expected = [float(np.mean(split(t.brdf).d)) / d_lamb for t in chart.specular] + [1.0]
    if max(expected) - min(expected) <= 0.5:
        return  # a chart of similar tiles: alike responses prove nothing
    raise InputError(
        f"all {len(med)} chart tiles respond alike (median calibrated values "
        f"{float(med.min()):.3g} … {float(med.max()):.3g}, expected from the chart "
        f"{min(expected):.3g} … {max(expected):.3g}): the chart corners do not seem to point "
        "at the chart",
        file=file,
        field="chart.corners_px",
        hint=_CORNERS_HINT,
    )
