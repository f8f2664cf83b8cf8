"""Per-pixel local linear reconstruction (method.md §6, Eqs. 12-16 of Ren et al. 2011).

For each target pixel with aligned, calibrated reflectance vectors ``r_c`` (c = r, g, b):

1. colours (Eq. 15): ``d0`` from the 10 least luminous, ``s0`` from the 10 most luminous valid
   samples (see :func:`solve_pixels` for the exact rule);
2. for every candidate neighbourhood F (:func:`~pocketrefl.reconstruct.neighbourhoods.
   candidate_neighbourhoods`), one joint NNLS over the three stacked channels with the colours
   fixed (Eq. 16)::

       min_{u >= 0} || [r_r; r_g; r_b] - u_0 [d_r a; d_g a; d_b a]
                                        - sum_{j in F} u_j [s_r b_j; s_g b_j; s_b b_j] ||^2

   over the components valid for the pixel and for every member of F;
3. keep the neighbourhood of least residual; ``d = u_0 d0``, ``s = (sum u_j) s0``, lobe weights
   ``u_j / sum u_j`` (Eq. 3).

Speed: the Gram matrix of Eq. 16 is ``G_00 = |d0|^2 (a.a)``, ``G_0j = (d0.s0) (a.b_j)``,
``G_jk = |s0|^2 (b_j.b_k)`` and its right-hand side ``h_0 = sum_c d0_c (a.r_c)``,
``h_j = sum_c s0_c (b_j.r_c)``; the dot products come from one chart Gram matrix per
neighbourhood and one GEMM of projections ``[a, b_1..b_J]^T r_c`` for all pixels, with exact
rank-1 downdates for the components a pixel drops (formed once per pixel over all J + 1 columns),
or a recomputation over the kept components for a pixel that drops more than half of T.
The kernels are in :mod:`pocketrefl.reconstruct._kernels`; the obviously-correct dense
version is ``tests/naive/nnls_naive.py``.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pocketrefl._shared.errors import InputError, ShapeError
from pocketrefl._shared.gpu import resolve_device

from . import _kernels

__all__ = [
    "CLIPPED_MODES",
    "SolveResult",
    "bounded_components",
    "check_clipped",
    "solve_pixels",
    "solve_pixels_local",
]

#: Pixels per chunk (bounds the float64 copy of R and the projections in memory).
CHUNK = 2048
#: Pixels per chunk on the GPU (one thread each: a GPU needs tens of thousands to be busy;
#: ~0.4 GB of host buffers and ~1.5 GB of device memory at 900 frames).
GPU_CHUNK = 16384


@dataclass(frozen=True)
class SolveResult:
    """Per-pixel result of :func:`solve_pixels` (Eqs. 14-16 of Ren et al. 2011).

    ``...`` is the pixel shape (the leading shape of ``R``, e.g. ``(P,)`` or ``(H, W)``); k is
    the neighbourhood size. Colours are linear RGB, in the calibrated units of ``R`` (Eq. 5).

    Attributes
    ----------
    u0 : (...,) float64
        Diffuse weight u_0 of Eq. 16 (the diffuse coefficient's length).
    neighbourhood : (...,) int64
        Row of the chosen neighbourhood in ``neighbourhoods``; -1 for a pixel without any valid
        component (all its outputs are then 0 and its colours grey).
    members : (..., k) int64
        Reference indices (rows of ``B``) of the chosen neighbourhood; -1 where none.
    weights : (..., k) float64
        Specular weights u_j >= 0 of the members (Eq. 16).
    diffuse : (..., 3) float64
        d = u_0 d0 (Eq. 3).
    specular : (..., 3) float64
        s = (sum_j u_j) s0 (Eq. 3).
    lobe_weights : (..., k) float64
        u_j / sum_j u_j (convex weights of Eq. 3); 0 where sum_j u_j = 0.
    diffuse_colour, specular_colour : (..., 3) float64
        Unit colours d0, s0 of Eq. 15.
    residual_rms : (...,) float64
        RMS of the Eq. 16 residual over the 3 * n_valid valid stacked components.
    residual_relative : (...,) float64
        ||residual|| / ||r|| over the same components (0 where ||r|| = 0).
    n_dropped : (...,) int64
        Components t (of T, each dropping all three channels) left out for the chosen
        neighbourhood: saturated/invalid in the pixel or saturated in any member.
    n_clipped_all : (...,) int64
        The pixel's flagged components t at which all three channels are clipped (each within
        0.75 of the brightest, ``_kernels.prepare_chunk``): no channel measures the sample,
        only a lower bound is known. Where a highlight clips white for a large share of its
        frames, its peak, and so the specular scale, is not identified by the data.
    """

    u0: NDArray[np.float64]
    neighbourhood: NDArray[np.int64]
    members: NDArray[np.int64]
    weights: NDArray[np.float64]
    diffuse: NDArray[np.float64]
    specular: NDArray[np.float64]
    lobe_weights: NDArray[np.float64]
    diffuse_colour: NDArray[np.float64]
    specular_colour: NDArray[np.float64]
    residual_rms: NDArray[np.float64]
    residual_relative: NDArray[np.float64]
    n_dropped: NDArray[np.int64]
    n_clipped_all: NDArray[np.int64]

    def dense_lobe_weights(self, n_references: int) -> NDArray[np.float64]:
        """Lobe weights scattered over all references: shape ``(..., J)``, rows sum to 1 or 0."""
        shape = self.members.shape
        out = np.zeros((int(np.prod(shape[:-1], dtype=np.int64)), n_references))
        m = self.members.reshape(-1, shape[-1])
        w = self.lobe_weights.reshape(-1, shape[-1])
        rows = np.repeat(np.arange(m.shape[0]), m.shape[1])
        ok = m.ravel() >= 0
        np.add.at(out, (rows[ok], m.ravel()[ok]), w.ravel()[ok])
        return out.reshape(shape[:-1] + (n_references,))


def _bool_mask(x: ArrayLike | None, name: str, shape: tuple[int, ...]) -> NDArray[np.bool_] | None:
    if x is None:
        return None
    m = np.asarray(x)
    if m.shape != shape:
        raise ShapeError(name, str(shape), m.shape)
    if m.dtype != np.bool_:
        if not (np.issubdtype(m.dtype, np.integer) and np.all((m == 0) | (m == 1))):
            raise InputError(
                "mask must be boolean (True = saturated/invalid)", field=name, value=m.dtype
            )
        m = m.astype(bool)
    return m


def _check_n_colour(n_colour: object) -> int:
    if isinstance(n_colour, bool) or not isinstance(n_colour, numbers.Integral) or n_colour < 1:
        raise InputError("n_colour must be an integer >= 1", field="n_colour", value=n_colour)
    return int(n_colour)


#: What the fit does with a pixel's flagged (clipped or invalid) components: ``"drop"`` leaves
#: them out (the paper), ``"bound"`` keeps the recorded value of a clipped one as a lower bound
#: on the model (:func:`solve_pixels`, Notes).
CLIPPED_MODES = ("drop", "bound")


def check_clipped(clipped: object) -> bool:
    """True for ``"bound"``; an InputError for anything but :data:`CLIPPED_MODES`."""
    if clipped not in CLIPPED_MODES:
        raise InputError(
            f"clipped must be one of {', '.join(CLIPPED_MODES)}",
            field="clipped",
            value=clipped,
            hint='"drop" (the paper) or "bound" (clipped samples as lower bounds)',
        )
    return clipped == "bound"


def bounded_components(R: ArrayLike, R_sat: ArrayLike) -> NDArray[np.bool_]:
    """The flagged components a ``clipped="bound"`` fit still reads: ``(..., T)`` bool.

    A flagged component t (``R_sat``) whose brightest channel is finite and > 0 carries a lower
    bound (or, in its dimmer channels, a measurement); one with no finite positive value is an
    invalid frame and says nothing. The fit's own rule: ``_kernels.clipped_values``, the
    kernel the bounded solve reads its bounds with.

    Parameters
    ----------
    R : array_like, shape (..., T, 3)
        The pixels' sequences, holding the recorded values at flagged components.
    R_sat : array_like of bool, shape (..., T)
        The flagged components.
    """
    Rr = np.asarray(R)
    if not np.issubdtype(Rr.dtype, np.floating):
        Rr = Rr.astype(np.float64)
    shape = Rr.shape[:-1]
    Rin = np.ascontiguousarray(Rr.reshape(-1, shape[-1], 3))
    sat = np.ascontiguousarray(np.broadcast_to(R_sat, shape).reshape(Rin.shape[:2]), np.uint8)
    values = np.empty(Rin.shape)
    kind = np.empty(Rin.shape, np.uint8)
    _kernels.clipped_values(Rin, sat, values, kind)
    return (kind != 0).any(axis=2).reshape(shape)


def _check_neighbourhoods(neighbourhoods: ArrayLike, J: int) -> NDArray[np.int64]:
    N = np.asarray(neighbourhoods)
    if N.ndim == 1:
        N = N[None, :]
    if N.ndim != 2 or N.shape[0] < 1 or N.shape[1] < 1:
        raise ShapeError("neighbourhoods", "(n_sets, k) with n_sets, k >= 1", N.shape)
    if not np.issubdtype(N.dtype, np.integer):
        raise InputError(
            "neighbourhoods must hold integer reference indices",
            field="neighbourhoods",
            value=N.dtype,
            hint="Use candidate_neighbourhoods(B, k=...)",
        )
    N = N.astype(np.int64)
    if N.min() < 0 or N.max() >= J:
        raise InputError(
            f"neighbourhood indices must lie in 0..{J - 1} (J = {J} references)",
            field="neighbourhoods",
            value=(int(N.min()), int(N.max())),
        )
    Ns = np.sort(N, axis=1)
    if np.any(Ns[:, 1:] == Ns[:, :-1]):
        row = int(np.nonzero((Ns[:, 1:] == Ns[:, :-1]).any(axis=1))[0][0])
        raise InputError(
            "a neighbourhood lists a reference twice",
            field=f"neighbourhoods[{row}]",
            value=N[row].tolist(),
        )
    return np.ascontiguousarray(N)


def _nonfinite(
    x: NDArray, mask: NDArray[np.bool_] | None, name: str, mask_name: str, offset: int = 0
) -> None:
    ok = np.isfinite(x)
    if mask is not None:
        ok |= mask if ok.ndim == mask.ndim else mask[..., None]
    if not np.all(ok):
        bad = int(ok.size - np.count_nonzero(ok))
        first = tuple(int(i) for i in np.argwhere(~ok)[0])
        first = (first[0] + offset,) + first[1:]
        count = f"{bad}" if offset == 0 else "some"
        raise InputError(
            f"{count} non-finite value(s) (NaN or inf) outside the {mask_name} components, "
            f"first at index {first}",
            field=name,
            hint=f"Flag invalid components in {mask_name} (they are then ignored)",
        )


def _frame_groups(Bs: NDArray[np.bool_] | None, nb: NDArray[np.int64]):
    """The frames where a reference saturates, grouped by which do; each candidate's groups.

    Returns CSR lists (gptr, gidx) of the groups' frames (increasing) and (fgptr, fgidx) of the
    groups whose saturated references meet each candidate F: their union is S_F.
    """
    empty = np.zeros(0, np.int64)
    if Bs is None or not Bs.any():
        return np.zeros(1, np.int64), empty, np.zeros(nb.shape[0] + 1, np.int64), empty
    frames = np.flatnonzero(Bs.any(axis=0))
    sigs, gid = np.unique(Bs[:, frames].T, axis=0, return_inverse=True)
    gid = gid.ravel()
    order = np.argsort(gid, kind="stable")
    gptr = np.zeros(len(sigs) + 1, np.int64)
    gptr[1:] = np.cumsum(np.bincount(gid, minlength=len(sigs)))
    gidx = np.ascontiguousarray(frames[order].astype(np.int64))
    hits = sigs[:, nb].any(axis=2).T  # (S, groups): group g saturates a member of F
    fgptr = np.zeros(nb.shape[0] + 1, np.int64)
    fgptr[1:] = np.cumsum(hits.sum(axis=1))
    fgidx = np.ascontiguousarray(np.nonzero(hits)[1].astype(np.int64))
    return gptr, gidx, fgptr, fgidx


def solve_pixels(
    a: ArrayLike,
    B: ArrayLike,
    R: ArrayLike,
    *,
    B_sat: ArrayLike | None = None,
    R_sat: ArrayLike | None = None,
    neighbourhoods: ArrayLike,
    n_colour: int = 10,
    prune: bool = True,
    clipped: str = "drop",
    progress: Callable[[int], None] | None = None,
    device: str = "cpu",
) -> SolveResult:
    """Reconstruct d, s and the local lobe weights of every pixel (Eqs. 14-16, Ren et al. 2011).

    Parameters
    ----------
    a : array_like, shape (T,)
        Normalized diffuse response a = r_L / d_L (Eq. 12; a constant vector after Eq. 5, but
        any vector works). Must be finite; never treated as saturated.
    B : array_like, shape (J, T)
        Normalized specular responses b_j of the chart's references (Eq. 13), aligned to the
        same reference as ``R``; one lobe shape shared by the three channels.
    R : array_like, shape (..., T, 3)
        Aligned, calibrated reflectance vectors r of the pixels (Eq. 12), linear RGB; float32 is
        fine (converted to float64 chunk by chunk).
    B_sat : array_like of bool, shape (J, T), optional
        Component t of reference j is saturated. Values of ``B`` there are ignored (may be NaN).
    R_sat : array_like of bool, shape (..., T), optional
        Component t of the pixel is saturated or invalid (all three channels). Values of ``R``
        there are ignored (may be NaN or anything).
    neighbourhoods : array_like of int, shape (n_sets, k)
        Candidate neighbourhoods F (rows of distinct reference indices), e.g. from
        :func:`~pocketrefl.reconstruct.neighbourhoods.candidate_neighbourhoods`.
    n_colour : int, default 10
        Number of least / most luminous samples averaged for the colours (Eq. 15; the paper's 10).
    prune : bool, default True
        Skip the NNLS of the candidates that a lower bound (their unconstrained least-squares
        residual) shows cannot win. The result is the same bit for bit; False solves every
        candidate, as the paper describes (a check, and a baseline for the benchmarks).
    clipped : {"drop", "bound"}, default "drop"
        The pixel's flagged components (``R_sat``): ``"drop"`` leaves them out of the fit (the
        paper); ``"bound"`` reads the values ``R`` holds there: a clipped channel's as a lower
        bound on the model (a clipped sample is at most the true one), the others' as
        measurements (Notes). Pixels without flagged components get the same result either
        way.
    progress : callable, optional
        Called with the number of pixels finished after each chunk of :data:`CHUNK` pixels
        (the calls sum to the pixel count). One call over all pixels equals, bit for bit, calls
        over consecutive slices of them (each pixel is solved on its own), and reuses one chunk
        buffer and the chart-side Gram matrices.
    device : {"cpu", "gpu", "auto"}, default "cpu"
        Where the per-pixel solves run (:data:`pocketrefl._shared.gpu.DEVICES`). On the GPU one
        thread per pixel runs the CPU kernel's own source (:mod:`pocketrefl.reconstruct._cuda`)
        over chunks of :data:`GPU_CHUNK` pixels; the results are the CPU's up to the rounding
        of the GPU's fused multiply-adds (:mod:`pocketrefl._shared.gpu`).

    Returns
    -------
    SolveResult
        See :class:`SolveResult`.

    Notes
    -----
    Colour (Eq. 15), per pixel over its valid components t (``R_sat`` false):
    luminance ``l(t) = (r_r + r_g + r_b) / 3``; ``m_lo`` / ``m_hi`` = per-channel means over the
    ``n_colour`` samples of least / greatest luminance (ties to the earlier t; all valid samples
    if fewer). ``d0 = max(m_lo, 0) / |max(m_lo, 0)|`` (grey ``(1,1,1)/sqrt 3`` if zero);
    ``s0 = max(m_hi - m_lo, 0) / |.|`` (``d0`` if zero). Note ``m_hi - m_lo`` subtracts the
    *unnormalized* dark mean, in the units of r.

    Saturation: for neighbourhood F the valid components are those with ``R_sat[t]`` false and
    ``B_sat[j, t]`` false for every j in F; the other components are dropped from all three
    stacked channels. Neighbourhoods are ranked by the mean squared residual per valid
    component (identical to ranking by ``||residual||^2`` when no reference is saturated);
    ties go to the earlier neighbourhood.

    Bounds (``clipped="bound"``): at every flagged t with a finite brightest channel > 0,
    that channel and every channel within 0.75 of it (``_kernels.CLIP_NEAR``; calibrated by
    the grey standard, the channels clip at nearly the same level) are taken as clipped, their
    recorded values y_tc as lower bounds; the dimmer channels as measurements (as one-sided
    bounds their noise would bias the fit up). For each neighbourhood F the objective is
    ``||r_V - X_V u||^2 + sum rho(y_tc - m_tc(u))`` over those components, t outside S_F, m
    the model of Eq. 16, ``rho(d) = d^2`` for a measurement and below a bound (d > 0), and
    ``3e-4 d^2`` above a bound (``_kernels.BOUND_OVERSHOOT``: a weak prior against
    overshooting; without it a lobe seen only in clipped frames could grow without limit at no
    cost). It is convex and is minimised over u >= 0 by an active-set iteration (every bound
    joins the fit as an observation at the bound, weighted by the side its model is on, until
    the sides repeat). It ranks the neighbourhoods (over nv, as above) and is the reported
    residual. A polished metal's clipped highlight then holds the lobe at least at the clip
    level over the whole clipped run, where dropping it leaves only the tails to fit.
    """
    aa = np.asarray(a, dtype=np.float64)
    if aa.ndim != 1 or aa.shape[0] < 1:
        raise ShapeError("a", "(T,)", aa.shape)
    T = aa.shape[0]
    if not np.all(np.isfinite(aa)):
        raise InputError("the diffuse response a holds NaN or inf", field="a")
    Ba = np.asarray(B, dtype=np.float64)
    if Ba.ndim != 2 or Ba.shape[1] != T or Ba.shape[0] < 1:
        raise ShapeError("B", f"(J, {T}) with J >= 1", Ba.shape)
    J = Ba.shape[0]
    Bs = _bool_mask(B_sat, "B_sat", (J, T))
    _nonfinite(Ba, Bs, "B", "B_sat")
    Rr = np.asarray(R)
    if not np.issubdtype(Rr.dtype, np.floating) and not np.issubdtype(Rr.dtype, np.integer):
        raise InputError("R must be a real array", field="R", value=Rr.dtype)
    if Rr.ndim < 2 or Rr.shape[-2:] != (T, 3):
        raise ShapeError("R", f"(..., {T}, 3)", Rr.shape)
    pix_shape = Rr.shape[:-2]
    P = int(np.prod(pix_shape, dtype=np.int64))
    Rr = Rr.reshape(P, T, 3)
    Rs = _bool_mask(R_sat, "R_sat", pix_shape + (T,))
    if Rs is not None:
        Rs = Rs.reshape(P, T)
    n_colour = _check_n_colour(n_colour)
    if not isinstance(prune, bool | np.bool_):
        raise InputError("prune must be True or False", field="prune", value=prune)
    prune = bool(prune)
    bounded = check_clipped(clipped)
    nb = _check_neighbourhoods(neighbourhoods, J)
    S, k = nb.shape
    on_gpu = resolve_device(device) == "gpu"
    chunk = GPU_CHUNK if on_gpu else CHUNK
    if on_gpu:
        from ._cuda import SolvePixelsGPU

    # chart side: masked basis X = [a; B], per-neighbourhood S_F masks and Gram matrices
    Bm = Ba if Bs is None else np.where(Bs, 0.0, Ba)
    X = np.ascontiguousarray(np.vstack([aa[None, :], Bm]))
    if Bs is None:
        smask = np.zeros((S, T), dtype=np.uint8)
    else:
        smask = np.ascontiguousarray(Bs[nb].any(axis=1).astype(np.uint8))
    MF = np.empty((S, k + 1, k + 1))
    rows = np.concatenate([np.zeros((S, 1), dtype=np.int64), nb + 1], axis=1)
    for f in range(S):
        XF = X[rows[f]][:, smask[f] == 0]
        MF[f] = XF @ XF.T
    # the candidates' bound factors (the quick lower bound of an unflagged pixel)
    factors = _bound_factors(MF)
    sptr = np.zeros(S + 1, dtype=np.int64)
    sptr[1:] = np.cumsum(smask.sum(axis=1, dtype=np.int64))
    sidx = np.ascontiguousarray(np.nonzero(smask)[1].astype(np.int64))
    gptr, gidx, fgptr, fgidx = _frame_groups(Bs, nb)

    u, best, dcol, scol, res, yty, nvalid = _outputs(P, k)
    nclip = np.zeros(P, np.int64)
    XT = np.ascontiguousarray(X.T)
    zero_sat = np.zeros((min(chunk, max(P, 1)), T), dtype=np.uint8)
    Rc_buf = np.empty((min(chunk, max(P, 1)), T, 3))
    Q_buf = np.empty((Rc_buf.shape[0], J + 1, 3))
    Yc_buf = np.empty((min(chunk, max(P, 1)) if bounded else 0, T, 3))
    Yk_buf = np.empty(Yc_buf.shape, np.uint8)
    solve = SolvePixelsGPU() if on_gpu else _kernels.solve_pixels_kernel
    for p0 in range(0, P, chunk):
        p1 = min(P, p0 + chunk)
        Rin = np.ascontiguousarray(Rr[p0:p1])
        if Rin.dtype not in (np.float32, np.float64):
            Rin = Rin.astype(np.float64)
        if Rs is None:
            sat = zero_sat[: p1 - p0]
        else:
            sat = np.ascontiguousarray(Rs[p0:p1]).view(np.uint8)
        Rc = Rc_buf[: p1 - p0]
        if _kernels.prepare_chunk(Rin, sat, Rc, nclip[p0:p1]):
            _nonfinite(Rin, sat.view(bool), "R", "R_sat", offset=p0)
        # the projections [a, b_1..b_J]^T r_c of all pixels and channels
        Q = Q_buf[: p1 - p0]
        _kernels.project_chunk(XT, Rc, Q)
        Yc, Yk = Yc_buf[: p1 - p0], Yk_buf[: p1 - p0]
        if bounded:
            _kernels.clipped_values(Rin, sat, Yc, Yk)
        solve(
            XT,
            nb,
            MF,
            *factors,
            smask,
            sptr,
            sidx,
            gptr,
            gidx,
            fgptr,
            fgidx,
            Rc,
            sat,
            Q,
            n_colour,
            prune,
            Yc,
            Yk,
            bounded,
            u[p0:p1],
            best[p0:p1],
            dcol[p0:p1],
            scol[p0:p1],
            res[p0:p1],
            yty[p0:p1],
            nvalid[p0:p1],
        )
        if progress is not None:
            progress(p1 - p0)

    return _result(u, best, dcol, scol, res, yty, nvalid, nclip, nb, pix_shape, T)


def _bound_factors(MF: NDArray[np.float64], use: bool = True) -> tuple[NDArray, ...]:
    """``(LC, LCinv, W, Wsq, fast)`` of the candidates' Gram blocks ``MF`` (S, k+1, k+1) for
    ``solve_pixels_kernel`` (:func:`~._kernels.chart_bound_factors`); ``use=False``: the same
    shapes with ``fast`` all 0 (every bound from the general factorisation)."""
    S, k1 = MF.shape[0], MF.shape[1]
    k = k1 - 1
    LC = np.zeros((S, k, k))
    LCinv = np.zeros((S, k))
    W = np.zeros((S, k))
    Wsq = np.zeros(S)
    fast = np.zeros(S, dtype=np.uint8)
    if use:
        _kernels.chart_bound_factors(np.ascontiguousarray(MF), LC, LCinv, W, Wsq, fast)
    return LC, LCinv, W, Wsq, fast


def _outputs(P: int, k: int) -> tuple[NDArray, ...]:
    """The kernel's per-pixel outputs: u, best, dcol, scol, res, yty, nvalid."""
    i64 = np.int64
    return (
        np.empty((P, k + 1)),
        np.empty(P, dtype=i64),
        np.empty((P, 3)),
        np.empty((P, 3)),
        np.empty(P),
        np.empty(P),
        np.empty(P, dtype=i64),
    )


def _result(u, best, dcol, scol, res, yty, nvalid, nclip, nb, pix_shape, T) -> SolveResult:
    """The :class:`SolveResult` of the kernel's per-pixel outputs."""
    P = u.shape[0]
    k = nb.shape[1]
    u0 = u[:, 0].copy()
    uj = np.ascontiguousarray(u[:, 1:])
    ssum = uj.sum(axis=1)
    lobe = np.divide(uj, ssum[:, None], out=np.zeros_like(uj), where=ssum[:, None] > 0)
    members = np.where(best[:, None] >= 0, nb[np.maximum(best, 0)], -1)
    rms = np.sqrt(np.divide(res, 3.0 * nvalid, out=np.zeros(P), where=nvalid > 0))
    rel = np.sqrt(np.divide(res, yty, out=np.zeros(P), where=yty > 0))

    def sh(x: NDArray, *tail: int) -> NDArray:
        return x.reshape(pix_shape + tail)

    return SolveResult(
        u0=sh(u0),
        neighbourhood=sh(best),
        members=sh(members, k),
        weights=sh(uj, k),
        diffuse=sh(u0[:, None] * dcol, 3),
        specular=sh(ssum[:, None] * scol, 3),
        lobe_weights=sh(lobe, k),
        diffuse_colour=sh(dcol, 3),
        specular_colour=sh(scol, 3),
        residual_rms=sh(rms),
        residual_relative=sh(rel),
        n_dropped=sh(T - nvalid),
        n_clipped_all=sh(nclip),
    )


def solve_pixels_local(
    a: ArrayLike,
    B: ArrayLike,
    R: ArrayLike,
    *,
    R_sat: ArrayLike | None = None,
    neighbourhoods: ArrayLike,
    n_colour: int = 10,
    prune: bool = True,
    clipped: str = "drop",
) -> SolveResult:
    """:func:`solve_pixels` with responses of their own for every pixel (locality-aware).

    Each pixel p is solved against its own ``a[p]`` and ``B[p]`` (e.g. the chart's references
    as they would respond at the pixel's position, :mod:`pocketrefl.reconstruct.locality`)
    instead of one set shared by all pixels; Eqs. 14-16 and every rule of :func:`solve_pixels`
    are otherwise the same, and a pixel whose responses equal the shared ones gets the same
    result bit for bit. The references are never saturated here (model responses).

    Parameters
    ----------
    a : array_like, shape (P, T)
        Each pixel's normalized diffuse response.
    B : array_like, shape (P, J, T)
        Each pixel's normalized specular responses of the J references.
    R, R_sat, neighbourhoods, n_colour, prune, clipped
        As :func:`solve_pixels`, with ``R`` of shape ``(P, T, 3)``.
    """
    aa = np.asarray(a, dtype=np.float64)
    if aa.ndim != 2 or aa.shape[0] < 1 or aa.shape[1] < 1:
        raise ShapeError("a", "(P, T)", aa.shape)
    P, T = aa.shape
    Ba = np.asarray(B, dtype=np.float64)
    if Ba.ndim != 3 or Ba.shape[0] != P or Ba.shape[2] != T or Ba.shape[1] < 1:
        raise ShapeError("B", f"({P}, J, {T}) with J >= 1", Ba.shape)
    J = Ba.shape[1]
    if not (np.all(np.isfinite(aa)) and np.all(np.isfinite(Ba))):
        raise InputError("the per-pixel responses a or B hold NaN or inf", field="B")
    Rr = np.asarray(R)
    if Rr.shape != (P, T, 3):
        raise ShapeError("R", f"({P}, {T}, 3)", Rr.shape)
    Rs = _bool_mask(R_sat, "R_sat", (P, T))
    n_colour = _check_n_colour(n_colour)
    bounded = check_clipped(clipped)
    nb = _check_neighbourhoods(neighbourhoods, J)
    S, k = nb.shape
    rows = np.concatenate([np.zeros((S, 1), dtype=np.int64), nb + 1], axis=1)
    # no reference saturates: empty S_F and frame groups
    smask = np.zeros((S, T), dtype=np.uint8)
    sptr = np.zeros(S + 1, dtype=np.int64)
    sidx = np.zeros(0, dtype=np.int64)
    gptr, gidx, fgptr, fgidx = _frame_groups(None, nb)
    sat = np.zeros((P, T), np.uint8) if Rs is None else np.ascontiguousarray(Rs).view(np.uint8)
    Rin = np.ascontiguousarray(Rr)
    if Rin.dtype not in (np.float32, np.float64):
        Rin = Rin.astype(np.float64)
    Rc = np.empty((P, T, 3))
    nclip = np.zeros(P, np.int64)
    if _kernels.prepare_chunk(Rin, sat, Rc, nclip):
        _nonfinite(Rin, sat.view(bool), "R", "R_sat")
    X = np.empty((P, J + 1, T))
    X[:, 0] = aa
    X[:, 1:] = Ba
    G = np.matmul(X, X.transpose(0, 2, 1))
    MF = np.ascontiguousarray(G[:, rows[:, :, None], rows[:, None, :]])
    Q = np.empty((P, J + 1, 3))
    Yc = np.empty((P if bounded else 0, T, 3))
    Yk = np.empty(Yc.shape, np.uint8)
    if bounded:
        _kernels.clipped_values(Rin, sat, Yc, Yk)
    u, best, dcol, scol, res, yty, nvalid = _outputs(P, k)
    # every pixel has its own Gram blocks: the kernel's general bound for all of them
    no_factors = _bound_factors(np.zeros((S, k + 1, k + 1)), use=False)

    def run(lo: int, hi: int) -> None:
        numba.set_num_threads(1)  # thread-local: one pixel per call, threads over pixels
        for p in range(lo, hi):
            q = slice(p, p + 1)
            XT = np.ascontiguousarray(X[p].T)
            _kernels.project_pixel(XT, Rc[p], Q[p])
            _kernels.solve_pixels_kernel(
                XT, nb, MF[p], *no_factors, smask, sptr, sidx, gptr, gidx,
                fgptr, fgidx, Rc[q], sat[q], Q[q], n_colour, bool(prune), Yc[q], Yk[q], bounded,
                u[q], best[q], dcol[q], scol[q], res[q], yty[q], nvalid[q],
            )  # fmt: skip

    n_threads = max(1, min(numba.get_num_threads(), P))
    edges = np.linspace(0, P, n_threads + 1).astype(int)
    with ThreadPoolExecutor(n_threads) as pool:
        for f in [pool.submit(run, lo, hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]:
            f.result()
    return _result(u, best, dcol, scol, res, yty, nvalid, nclip, nb, (P,), T)
