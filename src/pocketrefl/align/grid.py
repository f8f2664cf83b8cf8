"""Alignment of a whole target grid with banded DTW about the neighbours' warps.

The warps of neighbouring target texels are nearly the same (the light and camera move smoothly
over a locally smooth surface), so most of the full n x m search of :func:`align_batch` is
spent on cells far from every pixel's path. :func:`align_grid`

1. runs the full search (exactly :func:`align_batch`'s kernel) on a coarse sub-grid: every
   ``step``-th row and column of the (Ry, Rx) grid, plus the last row and column;
2. gives every other texel a *centre path* c(i) (expected source index for reference index
   i): the bilinear interpolation over the grid of the four surrounding coarse texels'
   ``positions``;
3. searches, for those texels, only a band of the n x m grid (the band of
   :mod:`pocketrefl.align._band_kernels`, repaired to a connected staircase from (0, 0) to
   (n-1, m-1)): by default (``envelope=True``) the rows [min_i - band, max_i + band] of the
   four coarse neighbours' positions, else |j - round(c(i))| <= ``band`` about the centre
   path. The texels of one coarse cell run 64 at a time in lock-step over the union of their
   bands, so a texel's band is a superset of its own;
4. **falls back** to the full search for every texel whose optimal banded path visits an *edge
   cell* of its band (a band cell with a DTW predecessor or successor outside the band), has
   no banded path at all (the match-only rule), whose banded cost exceeds ``max_cost_ratio``
   (1.5) times the largest full-search cost of its four coarse neighbours (a texel unlike its
   neighbours: the banded optimum of a wrong band need not touch its edge), or -- optional,
   ``max_spread`` -- whose four coarse neighbours' warps disagree by more than ``max_spread``
   frames somewhere.

What the fallback does and does not guarantee
---------------------------------------------
Every fallback texel and every coarse texel is bit-identical to :func:`align_batch`. A banded
texel that did not fall back is identical to the full search *in practice* (the tests and the
benchmark measure it), but not provably:

* Plain DTW (``lam = 0``) is a shortest-path problem. If the full search's optimal path lies
  in the band, the banded search returns exactly it (same cost, same path, same tie-breaking:
  banded E >= full E everywhere, with equality along that path). But a banded optimum strictly
  inside the band need *not* be the global one: a cheaper path may run entirely outside the
  band (e.g. the band was centred on the wrong peak). ``tests/align/test_grid.py`` builds such
  a case.
* With ``lam > 0`` the sustained-run counters make the recurrence a greedy DP without optimal
  substructure: removing out-of-band predecessors can change counters, and so values, of
  cells further inside the band, and even a full-search path lying in the band is not
  guaranteed to be reproduced.

The edge test catches the common failure: a centre path that is off, so the true path pushes
against the band; the cost test catches a texel whose banded optimum sits comfortably inside a
wrong band. The rest rests on the smoothness of real warps (neighbouring texels with similar
warps). What remains in practice are near-ties: on flat, noisy stretches of the signals many
paths cost the same to ~1e-10 relative (down to 1 ulp), and which one the full search keeps is
decided by rounding; a band may keep another. On the 64 x 64 demo capture (benchmarks/dtw.py)
about 0.3% of texels differ from align_batch that way, all with |cost difference| < 1%.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pocketrefl._shared.errors import InputError, ShapeError

from . import _band_kernels, _kernels
from .dtw import AlignResult, _batch_inputs, _batch_outputs, _cubed, _options, _signal

__all__ = ["GridAlignResult", "align_grid", "dtw_path_centred", "band_rows", "coarse_axis"]

#: Below this many pixels the lanes of the full kernel cost more than scalar runs.
_SCALAR_BELOW = 24
#: The full kernel's shares (one per thread) hold at least this many pixels each.
_MIN_SHARE = 16


@dataclass(frozen=True)
class GridAlignResult(AlignResult):
    """:class:`AlignResult` of :func:`align_grid`, plus how each texel was aligned.

    Attributes
    ----------
    coarse
        (P,) bool: texel of the coarse sub-grid (full search, sets the centre paths).
    fallback
        (P,) bool: banded texel re-run with the full search (its banded path touched the band
        edge, no banded path existed, its cost was an outlier, or its neighbours disagreed).
    fallback_reason
        (P,) uint8: 0 not a fallback; 1 the banded path visited an edge cell; 2 no banded path
        (match-only rule); 3 banded cost > max_cost_ratio x the largest coarse neighbour's
        cost; 4 coarse neighbours' positions spread more than max_spread.
    cells
        Number of DP cells filled in all (coarse + banded + fallback), per pixel as counted
        (a banded texel counts its lane group's band).
    full_cells
        P * n * m: the cells of the full search of every texel.
    """

    coarse: NDArray[np.bool_] | None = None
    fallback: NDArray[np.bool_] | None = None
    fallback_reason: NDArray[np.uint8] | None = None
    cells: int = 0
    full_cells: int = 0

    @property
    def n_fallback(self) -> int:
        """Number of texels that fell back to the full search."""
        return int(np.count_nonzero(self.fallback))

    @property
    def fallback_fraction(self) -> float:
        """Fallback texels over the banded (non-coarse) texels."""
        banded = int(np.count_nonzero(~self.coarse))
        return self.n_fallback / banded if banded else 0.0


def coarse_axis(size: int, step: int) -> NDArray[np.int64]:
    """Coarse indices 0, step, 2 step, ... along one grid axis, plus the last index."""
    ax = np.arange(0, size, step, dtype=np.int64)
    if ax[-1] != size - 1:
        ax = np.append(ax, size - 1)
    return ax


def band_rows(centre: ArrayLike, width: int, m: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows lo[i]..hi[i] of the band |j - round(c_i)| <= width, repaired (module docstring)."""
    c = np.ascontiguousarray(np.asarray(centre, dtype=np.float64))
    n = c.shape[0]
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    off = np.empty(n + 1, np.int64)
    _band_kernels.band_from_centre(c, int(width), int(m), lo, hi, off)
    return lo, hi


def _int_option(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}", field=name, value=value)
    return int(value)


def _centre(centre: ArrayLike, n: int, m: int) -> NDArray[np.float64]:
    c = np.asarray(centre, dtype=np.float64)
    if c.shape != (n,):
        raise ShapeError("centre", f"(n,) = ({n},) like reference", c.shape)
    if not np.all(np.isfinite(c)):
        raise InputError("centre has non-finite values", field="centre")
    if np.any(np.diff(c) < 0):
        raise InputError("centre must be non-decreasing (a monotone warp)", field="centre")
    return np.ascontiguousarray(c)


def dtw_path_centred(
    reference: ArrayLike,
    source: ArrayLike,
    centre: ArrayLike,
    *,
    width: int,
    lam: float | None = None,
    tau: float | None = 0.5,
) -> tuple[NDArray[np.int64], NDArray[np.int64], float, bool]:
    """Adapted DTW restricted to a band about a centre path (the kernel of :func:`align_grid`).

    Parameters
    ----------
    reference, source, lam, tau
        As in :func:`pocketrefl.align.dtw_path`.
    centre
        (n,) non-decreasing: the source index expected for each reference index.
    width
        Half-width w >= 0: row i searches |j - round(centre[i])| <= w, widened where needed to
        hold (0, 0) and (n-1, m-1) and keep the band connected (:func:`band_rows`).

    Returns
    -------
    path_ref, path_src, total_cost
        As :func:`dtw_path`, of the banded optimum (empty paths and inf if none exists).
    touched
        True if the banded path visits an edge cell of the band (or no path exists): then the
        full search may differ and :func:`align_grid` re-runs it.
    """
    p = _signal(reference, "reference", 1, "(n,)")
    q = _signal(source, "source", 1, "(m,)")
    n, m = p.shape[0], q.shape[0]
    w = _int_option(width, "width", 0)
    c = _centre(centre, n, m)
    lam_f, use_tau, tau_f, _ = _options(p, m, lam, tau, None)
    p64 = p.astype(np.float64)
    p3 = np.ascontiguousarray(p64 * p64 * p64)
    path_i = np.empty(n + m, np.int64)
    path_j = np.empty(n + m, np.int64)
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    cost, h, touched = _band_kernels.dtw_band_pair(
        p3, q, c, w, use_tau, tau_f, lam_f, path_i, path_j, lo, hi
    )
    if h < 0:
        return np.empty(0, np.int64), np.empty(0, np.int64), float("inf"), True
    return path_i[:h].copy(), path_j[:h].copy(), float(cost), bool(touched)


def _full_subset(idx, p3, q, use_tau, tau, lam, x, f, out):
    """Full search of the pixels ``idx`` into the result arrays ``out`` (align_batch's kernel)."""
    warped, out_flags, pos, cost, relaxed = out
    if idx.size == 0:
        return
    # Lock-step lanes (balanced shares of equal groups, align_batch_kernel) unless there are
    # too few pixels to fill them; then one scalar search per pixel.
    head = idx.size if idx.size >= _SCALAR_BELOW else 0
    if head:
        h_idx = idx[:head]
        qs, xs, fs = q[h_idx], x[h_idx], f[h_idx]
        n, C = p3.shape[0], x.shape[2]
        w = np.empty((head, n, C), np.float32)
        of = np.empty((head, n), np.bool_)
        ps = np.empty((head, n), np.float32)
        cs = np.empty(head)
        rs = np.empty(head, np.bool_)
        nchunks = max(1, min(numba.get_num_threads(), head // _MIN_SHARE))
        width = max(n, q.shape[1])
        _kernels.align_batch_kernel(
            p3, qs, use_tau, tau, lam, width, xs, fs, w, of, ps, cs, rs, nchunks
        )
        warped[h_idx], out_flags[h_idx], pos[h_idx], cost[h_idx], relaxed[h_idx] = w, of, ps, cs, rs
    if head < idx.size:
        t_idx = np.ascontiguousarray(idx[head:])
        _band_kernels.full_pixels_kernel(
            t_idx, p3, q, use_tau, tau, lam, x, f, warped, out_flags, pos, cost, relaxed
        )


def _lane_groups(idx, rx, ys, xs):
    """Order pixels by coarse cell (they share the four coarse neighbours); lane groups.

    Returns the reordered pixels and gstart: group g is idx[gstart[g]:gstart[g + 1]], pixels
    of one coarse cell (row-major inside it): the whole cell if it has at most BAND_LANES_MAX
    pixels (the cells along a window's last row and column hold 70-77 at step 8: one group of
    up to 80 lanes instead of 64 lanes and a second group of 6-13), else groups of BAND_LANES.
    """
    y, x = idx // rx, idx % rx
    a = np.clip(np.searchsorted(ys, y, side="right") - 1, 0, max(ys.size - 2, 0))
    b = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, max(xs.size - 2, 0))
    cell = a * xs.size + b
    order = np.argsort(cell, kind="stable")
    idx, cell = idx[order], cell[order]
    L = _band_kernels.BAND_LANES
    L_max = _band_kernels.BAND_LANES_MAX
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    ends = np.r_[starts[1:], idx.size]
    gstart = [
        np.arange(s, e, L if e - s > L_max else L_max)
        for s, e in zip(starts.tolist(), ends.tolist(), strict=True)
    ]
    gstart = np.r_[np.concatenate(gstart), idx.size].astype(np.int64)
    return np.ascontiguousarray(idx), gstart


def _spread(idx, rx, ys, xs, coarse_pos):
    """Max over i of the spread of the four coarse neighbours' positions, per pixel of idx."""
    n = coarse_pos.shape[2]
    out = np.empty(idx.size)
    buf = np.empty(n)
    for t, k in enumerate(idx.tolist()):
        out[t] = _band_kernels.grid_centres(k, rx, ys, xs, coarse_pos, buf, True)
    return out


def align_grid(
    reference: ArrayLike,
    sources: ArrayLike,
    calibrated: ArrayLike,
    *,
    grid_shape: tuple[int, int],
    flags: ArrayLike | None = None,
    lam: float | None = None,
    tau: float | None = 0.5,
    band: int = 48,
    step: int = 8,
    envelope: bool = True,
    max_cost_ratio: float | None = 1.5,
    max_spread: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> GridAlignResult:
    """:func:`align_batch` of a texel grid, searching a band about the neighbours' warps.

    Parameters
    ----------
    reference, sources, calibrated, flags, lam, tau
        As in :func:`pocketrefl.align.align_batch`; the P = Ry * Rx sources are the texels of
        the grid in row-major order (texel (y, x) is row y * Rx + x).
    grid_shape
        (Ry, Rx).
    band
        Half-width w (frames) of the band about each texel's centre path.
    step
        Spacing of the coarse sub-grid of full searches (plus the last row and column).
    envelope
        True (default): the band of a texel is [min - band, max + band] of its four coarse
        neighbours' positions at each reference index (it holds all four warps); False:
        |j - round(c(i))| <= band about the bilinear centre path c. Either way the texels of
        one coarse cell share one band (the union of theirs; they run in lock-step).
    max_cost_ratio
        Fall back where the banded cost exceeds this many times the largest full-search cost
        of the four coarse neighbours (a texel unlike its neighbours, e.g. another material,
        whose banded optimum need not touch the band edge). None: no such test.
    max_spread
        If given, texels whose four coarse neighbours' positions differ by more than this many
        frames at some reference index go straight to the full search. Default: no such test.
    progress
        Called with the number of texels finished after each phase (they sum to P).

    Returns
    -------
    GridAlignResult
        The arrays of :func:`align_batch` (same shapes, dtypes and values for every coarse and
        fallback texel), plus ``coarse``, ``fallback``, ``cells``, ``full_cells`` and the
        properties ``n_fallback`` / ``fallback_fraction``. See the module docstring for what
        "identical" rests on.
    """
    p, q, x, f, squeeze = _batch_inputs(reference, sources, calibrated, flags)
    P, m = q.shape
    n = p.shape[0]
    try:
        ry, rx = (int(v) for v in grid_shape)
    except (TypeError, ValueError):
        raise InputError(
            "grid_shape must be (Ry, Rx)", field="grid_shape", value=grid_shape
        ) from None
    if ry < 1 or rx < 1 or ry * rx != P:
        raise ShapeError("grid_shape", f"(Ry, Rx) with Ry * Rx = P = {P}", (ry, rx))
    w = _int_option(band, "band", 0)
    stp = _int_option(step, "step", 1)
    for name, v in (("max_spread", max_spread), ("max_cost_ratio", max_cost_ratio)):
        if v is not None and not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a number >= 0 or None", field=name, value=v)
    lam_f, use_tau, tau_f, _ = _options(p, m, lam, tau, None)
    p3 = _cubed(p)
    C = x.shape[2]
    out = warped, out_flags, pos, cost, relaxed = _batch_outputs(P, n, C)
    report = progress or (lambda k: None)

    # 1. Full search on the coarse sub-grid.
    ys = coarse_axis(ry, stp)
    xs = coarse_axis(rx, stp)
    coarse_idx = (ys[:, None] * rx + xs[None, :]).ravel()
    coarse = np.zeros(P, np.bool_)
    coarse[coarse_idx] = True
    _full_subset(coarse_idx, p3, q, use_tau, tau_f, lam_f, x, f, out)
    report(coarse_idx.size)
    coarse_pos = np.ascontiguousarray(pos[coarse_idx].reshape(ys.size, xs.size, n))
    coarse_cost = np.ascontiguousarray(cost[coarse_idx].reshape(ys.size, xs.size))
    ratio = np.inf if max_cost_ratio is None else float(max_cost_ratio)
    cells = coarse_idx.size * n * m

    # 2. Banded search about the coarse neighbours' warps (one coarse cell per lane group).
    rest = np.flatnonzero(~coarse).astype(np.int64)
    fallback = np.zeros(P, np.bool_)
    reason = np.zeros(P, np.uint8)
    if max_spread is not None and rest.size:
        wide = _spread(rest, rx, ys, xs, coarse_pos) > max_spread
        fallback[rest[wide]] = True
        reason[rest[wide]] = 4
        rest = rest[~wide]
    touched = np.zeros(P, np.uint8)
    band_cells = np.zeros(P, np.int64)
    if rest.size:
        rest, gstart = _lane_groups(rest, rx, ys, xs)
        groups = gstart.size - 1
        nchunks = max(1, min(groups, 4 * numba.get_num_threads()))
        cap = n * (2 * w + 1) + n + m
        _band_kernels.band_grid_kernel(
            rest,
            gstart,
            rx,
            ys,
            xs,
            coarse_pos,
            coarse_cost,
            ratio,
            w,
            envelope,
            p3,
            q,
            use_tau,
            tau_f,
            lam_f,
            x,
            f,
            warped,
            out_flags,
            pos,
            cost,
            touched,
            band_cells,
            nchunks,
            cap,
        )
        cells += int(band_cells[rest].sum())
    reason[rest] = touched[rest]
    fallback |= touched > 0
    report(rest.size - int(np.count_nonzero(touched)))

    # 3. Full search where the band may have bound.
    fb_idx = np.flatnonzero(fallback).astype(np.int64)
    _full_subset(fb_idx, p3, q, use_tau, tau_f, lam_f, x, f, out)
    cells += fb_idx.size * n * m
    report(fb_idx.size)
    return GridAlignResult(
        warped=warped[:, :, 0] if squeeze else warped,
        flags=out_flags,
        positions=pos,
        cost=cost,
        relaxed=relaxed,
        coarse=coarse,
        fallback=fallback,
        fallback_reason=reason,
        cells=cells,
        full_cells=P * n * m,
    )
