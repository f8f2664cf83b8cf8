"""Normal recovery from the spherical caps and two light sweeps (method.md §7, Eqs. 17–19).

Per target texel, with its partially calibrated sequence r over both sweeps (luminance):

1. **Eq. 17**: the initial normal n_d is that of the Lambertian-cap sample whose sequence best
   matches r by normalized inner product;
2. **diffuse or specular**: q = r / L(n_d) (L(n): the Lambertian cap's sequence at normal n,
   :class:`LambertianBank`); ``ratio`` = the peak of q over its slow trend in each sweep
   (:func:`peak_ratios`; the paper: over its average); the texel is refined when
   ratio > 1.05;
3. **Eq. 18**: iterate: q = r / L(n), DTW-align q to candidate specular-cap samples (each
   divided by the Lambertian cap at its own normal) on a window about q's highlight in each
   sweep, keep the candidate of least temporal distortion Σ (w(t) − t)² over the reference's
   peak, until the normal stops changing. Round 0's candidates are the specular-cap samples
   most like q by normalized inner product, later rounds' the nearest cap normals to the
   current one (a search confined to where the distortion can be small: DTW of every cap
   sample for every texel would take hours, the paper's 4);
3b. **sub-sample step** (pocketrefl's, ``subsample=True``; off: the paper's step 3): from the
   Eq. 18 sample, one Gauss–Newton step on the highlight times (:func:`subsample_normals`);
4. **Eq. 19**: n = normalize((1 − h) n_d + h n_s), h = sigmoid(λ (ratio − 1.1)), λ = 100;
5. the low-frequency part is rotated away (:mod:`.lowfreq`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._shared.errors import InputError
from . import _kernels as K
from .caps import CapSequences
from .lowfreq import remove_low_frequency

__all__ = [
    "LambertianBank",
    "NormalResult",
    "best_match",
    "specular_ratio",
    "peak_ratios",
    "blend_weight",
    "blend_normals",
    "highlight_times",
    "subsample_normals",
    "recover_normals",
    "SIGMOID_LAMBDA",
    "SPECULAR_THRESHOLD",
    "BLEND_LOW",
]

SIGMOID_LAMBDA = 100.0
"""λ of Eq. 19."""
SPECULAR_THRESHOLD = 1.1
"""Eq. 19's centre: a texel is specular when max/mean of r / L(n_d) exceeds 1.1 (10 %)."""
BLEND_LOW = 1.05
"""Texels with max/mean above this are refined against the specular cap (the blend's range
starts here: h(1.05) = 0.7 %)."""
LAMBERT_FLOOR = 0.1
"""Frames where L(n) is under this fraction of its peak do not count in the ratio and are
divided by the floor instead (near the tilted horizon r / L(n) is noise)."""
SUBSAMPLE_LEVEL = 0.5
"""Highlight times are centroids of the part of the highlight above half its height over the
pass's median (:func:`highlight_times`)."""
CHUNK = 2048


def _unit_rows(a: NDArray[np.floating]) -> NDArray[np.float32]:
    a = np.asarray(a, np.float32)
    nrm = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.where(nrm > 0, nrm, 1.0)


def best_match(
    r: ArrayLike, refs: ArrayLike, *, top: int = 1
) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
    """Eq. 17: the rows of ``refs`` (M, T) with the largest ``r·r_i / (|r| |r_i|)``.

    Parameters
    ----------
    r
        (P, T) sequences.
    refs
        (M, T) reference sequences (the cap samples).
    top
        How many best rows to return per sequence (best first).

    Returns
    -------
    indices (P, top) int64 and their normalized inner products (P, top) float32.
    """
    R = np.asarray(r, np.float32)
    A = _unit_rows(refs)
    if R.ndim != 2 or A.ndim != 2 or R.shape[1] != A.shape[1]:
        raise InputError("r and refs must be (P, T) and (M, T)", value=(R.shape, A.shape))
    top = int(min(max(top, 1), A.shape[0]))
    idx = np.empty((R.shape[0], top), np.int64)
    val = np.empty((R.shape[0], top), np.float32)
    for a in range(0, R.shape[0], CHUNK):
        c = _unit_rows(R[a : a + CHUNK]) @ A.T
        if top == 1:
            j = np.argmax(c, axis=1)[:, None]
        else:
            j = np.argpartition(-c, top - 1, axis=1)[:, :top]
            j = np.take_along_axis(j, np.argsort(-np.take_along_axis(c, j, 1), axis=1), 1)
        idx[a : a + CHUNK] = j
        val[a : a + CHUNK] = np.take_along_axis(c, j, 1)
    return idx, val


class LambertianBank:
    """The Lambertian cap's sequences by normal: L(n) interpolated between cap samples.

    ``L(n) = Σ_k w_k L_k`` over the ``k`` cap samples nearest to ``n`` (chord distance), with
    inverse-distance weights (the sample itself where ``n`` hits one).
    """

    def __init__(self, cap: CapSequences, k: int = 4) -> None:
        if cap.role != "cap_lambertian":
            raise InputError("the bank needs the cap_lambertian cap", value=cap.role)
        self.cap = cap
        self.k = int(min(k, len(cap.normals)))
        self.tree = cKDTree(cap.normals)
        self.lum = np.ascontiguousarray(cap.luminance())

    def weights(self, normals: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """(N, k) sample indices and weights (rows sum to 1) of normals (N, 3)."""
        d, i = self.tree.query(np.asarray(normals, np.float64).reshape(-1, 3), k=self.k)
        d = np.asarray(d).reshape(-1, self.k)
        i = np.asarray(i).reshape(-1, self.k)
        w = 1.0 / np.maximum(d, 1e-9)
        return i, w / w.sum(axis=1, keepdims=True)

    def luminance(self, normals: ArrayLike) -> NDArray[np.float32]:
        """(N, T) luminance L(n)."""
        i, w = self.weights(normals)
        return np.einsum("nk,nkt->nt", w.astype(np.float32), self.lum[i])

    def rgb(self, normals: ArrayLike) -> NDArray[np.float32]:
        """(N, T, 3) RGB L(n)."""
        i, w = self.weights(normals)
        return np.einsum("nk,nktc->ntc", w.astype(np.float32), self.cap.values[i])


def _floored(L: NDArray[np.float32]) -> NDArray[np.float32]:
    peak = L.max(axis=-1, keepdims=True)
    return np.maximum(L, LAMBERT_FLOOR * np.maximum(peak, 1e-12))


def _trend(q: NDArray[np.float64], ok: NDArray[np.bool_], degree: int) -> NDArray[np.float64]:
    """Per row, the least-squares polynomial of ``degree`` in time through the ``ok`` samples."""
    t = np.linspace(-1.0, 1.0, q.shape[1])
    d = degree + 1
    V = np.stack([t**k for k in range(d)], axis=1)  # (T, d)
    w = ok.astype(np.float64)
    G = (w @ (V[:, :, None] * V[:, None, :]).reshape(-1, d * d)).reshape(-1, d, d)
    b = np.where(ok, q, 0.0) @ V
    coef = np.linalg.solve(G + 1e-9 * np.eye(d), b[..., None])[..., 0]
    return coef @ V.T


def peak_ratios(
    r: ArrayLike,
    L: ArrayLike,
    ranges: list[tuple[int, int]],
    *,
    top: int = 3,
    degree: int = 2,
) -> NDArray[np.float64]:
    """Step 2's test value per sweep: the peak of ``q = r / L`` over its trend, ``(N, K)``.

    Per sweep k, the trend is a least-squares polynomial of ``degree`` in time through q (fitted
    twice, the second time without the frames more than 5 % above the first fit, i.e. without
    the highlight); the value is the mean of the ``top`` largest ``q / trend``. Frames where L
    is under :data:`LAMBERT_FLOOR` of its row's peak are left out. A Lambertian texel gives 1
    whatever slow drift q has; the paper compares with the plain average of q, which the
    locality of light and view (the caps lie up to 15 cm from a target texel) lifts to
    1.2–1.5 on diffuse texels.
    """
    r = np.asarray(r, np.float64)
    L = np.asarray(L, np.float64)
    out = np.ones((r.shape[0], len(ranges)))
    ok_all = L >= LAMBERT_FLOOR * L.max(axis=1, keepdims=True)
    q_all = np.where(ok_all, r / np.where(ok_all, L, 1.0), 0.0)
    for k, (a, b) in enumerate(ranges):
        q, ok = q_all[:, a:b], ok_all[:, a:b]
        base = _trend(q, ok, degree)
        base = _trend(q, ok & (q <= 1.05 * base), degree)
        with np.errstate(invalid="ignore", divide="ignore"):
            x = np.where(ok & (base > 0), q / base, -np.inf)
        x = np.sort(x, axis=1)[:, -top:]
        v = np.where(np.isfinite(x), x, np.nan)
        cnt = np.isfinite(x).sum(axis=1)
        out[:, k] = np.where(cnt > 0, np.nansum(v, axis=1) / np.maximum(cnt, 1), 1.0)
    return out


def specular_ratio(
    r: ArrayLike, L: ArrayLike, ranges: list[tuple[int, int]] | None = None, **kw: Any
) -> NDArray[np.float64]:
    """Step 2's ``max q / mean q`` of ``q = r / L`` (N, T): the largest of
    :func:`peak_ratios` over the sweeps ``ranges`` (default one sweep over every column)."""
    T = np.asarray(r).shape[1]
    return peak_ratios(r, L, ranges or [(0, T)], **kw).max(axis=1)


def blend_weight(ratio: ArrayLike, lam: float = SIGMOID_LAMBDA) -> NDArray[np.float64]:
    """Eq. 19's ``h = sigmoid(λ (ratio − 1.1))``, ``λ = 100``."""
    x = lam * (np.asarray(ratio, np.float64) - SPECULAR_THRESHOLD)
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # = 1 / (1 + exp(-x)), without overflow


def blend_normals(n_d: ArrayLike, n_s: ArrayLike, ratio: ArrayLike) -> NDArray[np.float64]:
    """Eq. 19: ``normalize((1 − h) n_d + h n_s)``; ``n_d`` where ``n_s`` is NaN."""
    n_d = np.asarray(n_d, np.float64)
    n_s = np.asarray(n_s, np.float64)
    h = blend_weight(ratio)[..., None]
    ok = np.isfinite(n_s).all(axis=-1, keepdims=True)
    n = np.where(ok, (1.0 - h) * n_d + h * np.where(ok, n_s, 0.0), n_d)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@dataclass
class NormalResult:
    """What :func:`recover_normals` found, all maps ``(R_y, R_x, ...)``.

    Attributes
    ----------
    normal
        Final tangent-space unit normals (float32): Eq. 19's blend with the low-frequency part
        removed.
    blended
        Before the low-frequency removal.
    diffuse_normal, specular_normal
        n_d (Eq. 17) and n_s (Eq. 18; NaN where not refined).
    ratio, blend
        Step 2's max/mean and Eq. 19's h.
    low_frequency
        The smooth field n_b that was rotated away.
    rounds
        Refinement rounds each texel took (0: not refined).
    diagnostics
        Counts and settings.
    """

    normal: NDArray[np.float32]
    blended: NDArray[np.float32]
    diffuse_normal: NDArray[np.float32]
    specular_normal: NDArray[np.float32]
    ratio: NDArray[np.float32]
    blend: NDArray[np.float32]
    low_frequency: NDArray[np.float32]
    rounds: NDArray[np.int16]
    diagnostics: dict[str, Any] = field(default_factory=dict)


def _pass_ranges(pass_ids: NDArray[np.integer]) -> list[tuple[int, int]]:
    out = []
    for k in np.unique(pass_ids):
        cols = np.flatnonzero(pass_ids == k)
        if not np.all(np.diff(cols) == 1):
            raise InputError("the frames of a pass must be contiguous columns", value=int(k))
        out.append((int(cols[0]), int(cols[-1]) + 1))
    return out


def _peaks(x: NDArray[np.floating], ranges: list[tuple[int, int]]) -> NDArray[np.int64]:
    return np.stack([a + np.argmax(x[:, a:b], axis=1) for a, b in ranges], axis=1)


def _specular_signals(bank: LambertianBank, spec: CapSequences) -> NDArray[np.float64]:
    """The specular cap's sequences, each divided by the Lambertian cap at its own normal."""
    S = spec.luminance().astype(np.float64) / _floored(bank.luminance(spec.normals))
    return np.ascontiguousarray(S)


def _refine(
    r: NDArray[np.float32],
    n0: NDArray[np.float64],
    bank: LambertianBank,
    spec: CapSequences,
    ranges: list[tuple[int, int]],
    *,
    candidates: int,
    max_rounds: int,
    window: float,
    window_samples: int,
    tau: float,
    progress: Any,
) -> tuple[NDArray[np.float64], NDArray[np.int16], NDArray[np.int64]]:
    """Step 3 (Eq. 18) for the texels ``r`` (N, T) from the normals ``n0``: the normals, the
    rounds taken and the specular-cap sample chosen (-1: none)."""
    S = _specular_signals(bank, spec)
    peak_s = np.ascontiguousarray(_peaks(S, ranges))
    tree = cKDTree(spec.normals)
    half = [max(4, int(round(window * (b - a)))) for a, b in ranges]
    dec = np.array([max(1, math.ceil(2 * h / window_samples)) for h in half], np.int64)
    nwin = np.array(
        [min(2 * h // d, (b - a) // d) for h, d, (a, b) in zip(half, dec, ranges, strict=True)],
        np.int64,
    )
    N = r.shape[0]
    n = n0.copy()
    best = np.full(N, -1, np.int64)
    rounds = np.zeros(N, np.int16)
    todo = np.arange(N)
    C = int(min(candidates, len(spec.normals)))
    d_nn, _ = tree.query(spec.normals, k=2)
    cos_tol = math.cos(1.5 * float(np.median(d_nn[:, 1])))  # 1.5 sample spacings (chord ≈ angle)
    for rnd in range(max_rounds):
        if len(todo) == 0:
            break
        nxt = []
        for a in range(0, len(todo), CHUNK):
            sel = todo[a : a + CHUNK]
            L = bank.luminance(n[sel])
            q = (r[sel] / _floored(L)).astype(np.float64)
            pq = _peaks(q, ranges)
            act = (peak_ratios(r[sel], L, ranges) > BLEND_LOW).astype(np.uint8)
            ws = np.empty_like(pq)
            for k, (lo, hi) in enumerate(ranges):
                span = int(nwin[k] * dec[k])
                ws[:, k] = np.clip(pq[:, k] - span // 2, lo, hi - span)
            if rnd == 0:
                cand, _ = best_match(q, S, top=C)
            else:
                _, cand = tree.query(n[sel], k=C)
                cand = np.asarray(cand).reshape(len(sel), C)
            out = np.empty(cand.shape)
            K.candidate_distortions(
                np.ascontiguousarray(q),
                S,
                np.ascontiguousarray(ws),
                nwin,
                dec,
                np.ascontiguousarray(act),
                np.ascontiguousarray(pq),
                peak_s,
                np.ascontiguousarray(cand, np.int64),
                float(tau),
                out,
            )
            j = cand[np.arange(len(sel)), np.argmin(out, axis=1)]
            none = ~act.any(axis=1)
            j = np.where(none, best[sel], j)
            moved = np.einsum("ij,ij->i", spec.normals[np.maximum(j, 0)], n[sel])
            changed = (j != best[sel]) & ~none
            rounds[sel[changed]] = rnd + 1
            n[sel[changed]] = spec.normals[j[changed]]
            best[sel] = j
            changed &= (moved < cos_tol) | (rnd == 0)  # a step to a neighbour: converged
            if progress is not None:
                progress(len(sel))
            nxt.append(sel[changed])
        todo = np.concatenate(nxt)
    return n, rounds, best


def _bounds(ranges: list[tuple[int, int]]) -> NDArray[np.int64]:
    return np.array([a for a, _ in ranges] + [ranges[-1][1]], np.int64)


def highlight_times(
    x: ArrayLike,
    ranges: list[tuple[int, int]],
    *,
    saturated: ArrayLike | None = None,
    level: float = SUBSAMPLE_LEVEL,
) -> NDArray[np.float64]:
    """Sub-frame highlight time (column) of each row of ``x`` (N, T) in each sweep: (N, K).

    The centroid of the highlight's part above ``base + level (max − base)`` (``base``: the
    sweep's median), weighted by the height above that level (:func:`._kernels.
    highlight_centroids`). Where ``saturated`` (N, T) is given, every run of clipped frames is
    first set to its maximum: a clipped highlight divided by a rising Lambertian reference is
    a sloped plateau whose top sits at the clipping's onset; made flat, its centroid is the
    middle of the clipped run.
    """
    X = np.ascontiguousarray(x, np.float64)
    bounds = _bounds(ranges)
    if saturated is not None:
        flat = np.empty_like(X)
        K.flatten_clipped(X, np.ascontiguousarray(saturated, np.uint8), bounds, flat)
        X = flat
    out = np.empty((X.shape[0], len(ranges)))
    K.highlight_centroids(X, bounds, float(level), out)
    return out


def subsample_normals(
    t_q: ArrayLike,
    index: ArrayLike,
    active: ArrayLike,
    normals: ArrayLike,
    t_s: ArrayLike,
    *,
    neighbours: int = 16,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """A sub-sample step from the Eq. 18 cap sample: the normal whose highlight times match.

    Around the chosen specular-cap sample ``j = index`` the cap's highlight times are modelled
    as linear in the normal's (x, y), ``t(n) ≈ t_s[j] + J^T (n − n_j)``, ``J`` (2, K) fitted by
    least squares over the ``neighbours`` cap samples nearest to ``n_j`` (the set Eq. 18's
    last round compared); the step solves ``J^T Δ = t_q − t_s[j]`` over the sweeps (a sweep
    without a highlight, ``active`` 0, keeps its time: its row of the difference is 0) and is
    limited to the radius of that set: the linear model is trusted where Eq. 18 looked.

    Parameters
    ----------
    t_q
        (N, K) the texels' highlight times (:func:`highlight_times`).
    index
        (N,) their Eq. 18 cap samples (-1: none, left as they are).
    active
        (N, K) bool, the sweeps with a highlight.
    normals, t_s
        (M, 3) the specular cap's normals and (M, K) its samples' highlight times.
    neighbours
        Cap samples of the local fit.

    Returns
    -------
    (N, 3) unit normals (NaN where ``index`` is -1) and (N,) bool: the step was limited.
    """
    tq = np.asarray(t_q, np.float64)
    j = np.asarray(index, np.int64)
    act = np.asarray(active, bool)
    nrm = np.asarray(normals, np.float64)
    ts = np.asarray(t_s, np.float64)
    out = np.full((len(j), 3), np.nan)
    limited = np.zeros(len(j), bool)
    ok = j >= 0
    if not ok.any():
        return out, limited
    jj = j[ok]
    k = int(min(max(neighbours, 3), len(nrm)))
    dist, nb = cKDTree(nrm).query(nrm[jj], k=k)
    nb = np.asarray(nb).reshape(len(jj), k)
    A = nrm[nb][:, :, :2] - nrm[jj][:, None, :2]  # (n, k, 2)
    B = ts[nb] - ts[jj][:, None, :]  # (n, k, K)
    AtA = np.einsum("nki,nkj->nij", A, A)
    J = np.linalg.solve(AtA + 1e-12 * np.eye(2), np.einsum("nki,nkj->nij", A, B))  # (n, 2, K)
    dt = np.where(act[ok], tq[ok] - ts[jj], 0.0)[..., None]  # (n, K, 1)
    Jt = np.transpose(J, (0, 2, 1))  # (n, K, 2)
    # least squares J^T Δ = dt (K >= 2 sweeps); a singular fit takes no step
    G = np.einsum("nki,nkj->nij", Jt, Jt)
    det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0]
    good = np.abs(det) > 1e-12 * np.maximum(np.einsum("nii->n", G) ** 2, 1e-300)
    step = np.zeros((len(jj), 2))
    if good.any():
        rhs = np.einsum("nki,nk->ni", Jt[good], dt[good, :, 0])
        step[good] = np.linalg.solve(G[good], rhs[..., None])[..., 0]
    radius = np.asarray(dist).reshape(len(jj), k)[:, -1]
    mag = np.linalg.norm(step, axis=1)
    lim = mag > radius
    step *= np.where(lim, radius / np.maximum(mag, 1e-300), 1.0)[:, None]
    xy = nrm[jj][:, :2] + step
    xy /= np.sqrt(np.maximum((xy**2).sum(axis=1), 1.0))[:, None]
    out[ok] = np.column_stack([xy, np.sqrt(np.maximum(1.0 - (xy**2).sum(axis=1), 0.0))])
    limited[ok] = lim
    return out, limited


def _subsample(
    r: NDArray[np.float32],
    saturated: NDArray[np.bool_] | None,
    n: NDArray[np.float64],
    index: NDArray[np.int64],
    bank: LambertianBank,
    spec: CapSequences,
    ranges: list[tuple[int, int]],
    neighbours: int,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Step 3b for the refined texels ``r`` (N, T) at their Eq. 18 normals ``n``."""
    t_s = highlight_times(_specular_signals(bank, spec), ranges, saturated=spec.saturated)
    out = n.copy()
    limited = np.zeros(len(r), bool)
    for a in range(0, len(r), CHUNK):
        sl = slice(a, a + CHUNK)
        L = bank.luminance(n[sl])
        q = r[sl] / _floored(L)
        t_q = highlight_times(q, ranges, saturated=None if saturated is None else saturated[sl])
        act = peak_ratios(r[sl], L, ranges) > BLEND_LOW
        ns, lim = subsample_normals(t_q, index[sl], act, spec.normals, t_s, neighbours=neighbours)
        keep = np.isfinite(ns).all(axis=1)
        out[sl][keep] = ns[keep]
        limited[sl] = lim
    return out, limited


def recover_normals(
    r: ArrayLike,
    pass_ids: ArrayLike,
    lambertian: CapSequences,
    specular: CapSequences,
    resolution: tuple[int, int],
    *,
    candidates: int = 16,
    max_rounds: int = 5,
    window: float = 0.15,
    window_samples: int = 48,
    tau: float = 0.5,
    spans: int = 2,
    low_frequency: bool = True,
    subsample: bool = True,
    saturated: ArrayLike | None = None,
    progress: Any = None,
) -> NormalResult:
    """Method.md §7 steps 1–5 for every texel of a target.

    Parameters
    ----------
    r
        ``(P, T)`` partially calibrated luminance of the target texels (row-major
        ``P = R_y R_x``) over both sweeps, the same columns as the caps' sequences.
    pass_ids
        ``(T,)`` sweep of each column (each sweep a contiguous run of columns).
    lambertian, specular
        The two caps' sequences (:func:`.caps.sample_caps`).
    resolution
        ``(R_y, R_x)``.
    candidates
        Specular-cap samples compared by DTW per texel and round.
    max_rounds
        Most refinement rounds (the paper: 2–5 usually).
    window
        Half-width of the DTW window about a highlight, as a fraction of the sweep's frames.
    window_samples
        Most samples per window (longer windows are averaged down in blocks of frames).
    tau
        The match-only threshold of the DTW (fraction of the source's maximum, method.md §5).
    spans
        B-spline spans per axis of the low-frequency fit.
    low_frequency
        Remove the low-frequency component (step 5).
    subsample
        Take the sub-sample step 3b after Eq. 18 (:func:`subsample_normals`); False: the
        paper's step 3 (the normal of the chosen cap sample).
    saturated
        Optional ``(P, T)`` clipped flags of ``r`` (the step's highlight times flatten clipped
        runs, :func:`highlight_times`; the specular cap's own flags are always used).
    progress
        Called with the number of texels done after each refinement chunk.
    """
    R = np.ascontiguousarray(r, np.float32)
    ids = np.asarray(pass_ids)
    ry, rx = (int(v) for v in resolution)
    if R.ndim != 2 or R.shape[0] != ry * rx or ids.shape != (R.shape[1],):
        raise InputError(
            "r must be (R_y R_x, T) and pass_ids (T,)", value=(R.shape, ids.shape, resolution)
        )
    for cap, role in ((lambertian, "cap_lambertian"), (specular, "cap_specular")):
        if cap.role != role or cap.values.shape[1] != R.shape[1]:
            raise InputError(
                f"expected the {role} cap over the target's {R.shape[1]} frames",
                value=(cap.role, cap.values.shape),
            )
    ranges = _pass_ranges(ids)
    bank = LambertianBank(lambertian)
    # 1. Eq. 17
    i_d, _ = best_match(R, bank.lum)
    n_d = lambertian.normals[i_d[:, 0]]
    # 2. diffuse or specular
    ratio = np.empty(len(R))
    for a in range(0, len(R), CHUNK):
        Ld = bank.luminance(n_d[a : a + CHUNK])
        ratio[a : a + CHUNK] = specular_ratio(R[a : a + CHUNK], Ld, ranges)
    spec_idx = np.flatnonzero(ratio > BLEND_LOW)
    # 3. Eq. 18
    n_s = np.full_like(n_d, np.nan)
    rounds = np.zeros(len(R), np.int16)
    limited = np.zeros(0, bool)
    sat = None if saturated is None else np.asarray(saturated, bool)
    if sat is not None and sat.shape != R.shape:
        raise InputError("saturated must be shaped like r", value=(sat.shape, R.shape))
    if len(spec_idx):
        ns, rd, best = _refine(
            R[spec_idx],
            n_d[spec_idx],
            bank,
            specular,
            ranges,
            candidates=candidates,
            max_rounds=max_rounds,
            window=window,
            window_samples=window_samples,
            tau=tau,
            progress=progress,
        )
        if subsample:
            ns, limited = _subsample(
                R[spec_idx],
                None if sat is None else sat[spec_idx],
                ns,
                best,
                bank,
                specular,
                ranges,
                candidates,
            )
        n_s[spec_idx] = ns
        rounds[spec_idx] = rd
    # 4. Eq. 19
    blended = blend_normals(n_d, n_s, ratio).reshape(ry, rx, 3)
    # 5. low frequency
    if low_frequency:
        final, nb = remove_low_frequency(blended, spans=spans)
    else:
        final, nb = blended, np.broadcast_to(np.array([0.0, 0.0, 1.0]), blended.shape)
    f32 = np.float32
    return NormalResult(
        normal=final.astype(f32),
        blended=blended.astype(f32),
        diffuse_normal=n_d.reshape(ry, rx, 3).astype(f32),
        specular_normal=n_s.reshape(ry, rx, 3).astype(f32),
        ratio=ratio.reshape(ry, rx).astype(f32),
        blend=blend_weight(ratio).reshape(ry, rx).astype(f32),
        low_frequency=np.asarray(nb, f32),
        rounds=rounds.reshape(ry, rx),
        diagnostics={
            "specular_texels": int(len(spec_idx)),
            "texels": int(len(R)),
            "lambertian_cap_samples": int(len(lambertian.normals)),
            "specular_cap_samples": int(len(specular.normals)),
            "candidates": int(candidates),
            "max_rounds": int(max_rounds),
            "window": float(window),
            "spans": int(spans),
            "low_frequency": bool(low_frequency),
            "subsample": bool(subsample),
            "subsample_limited": int(limited.sum()),
        },
    )
