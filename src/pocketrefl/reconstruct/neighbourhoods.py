"""Candidate neighbourhoods F of the chart's reference lobes (method.md §6; Ren et al. 2011 §5).

The reconstruction (Eq. 14) fits a pixel with the k nearest reference lobes of its own, unknown,
lobe. Instead of searching all C(J, k) subsets, the paper pre-computes once per chart a small
list of *candidate* neighbourhoods: the k nearest references of 10,000 random convex
combinations of the reference responses, de-duplicated (about 20 sets for k = 8, J = 23).

Uniform points of the convex hull are seldom near its vertices, so a reference far from the
others (the sharpest lobe of a chart) can be in none of the sets, and no pixel can then use
it: on the default chart 10,000 draws never give tungsten-carbide, so the tungsten-carbide
texels of the validation come out 10.9 % off over the observed pairs although the chart holds
their lobe. ``cover=True`` adds each reference's own k nearest (the vertices of the hull are
convex combinations too) to the drawn sets, so every reference is in at least one.
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pocketrefl._shared.errors import InputError, ShapeError

__all__ = ["candidate_neighbourhoods", "random_convex_weights"]


def _check_int(value: object, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
        raise InputError(f"{name} must be an integer >= {lo}", field=name, value=value)
    return int(value)


def random_convex_weights(
    n_references: int,
    samples: int,
    rng: np.random.Generator,
    *,
    min_support: int | None = None,
) -> NDArray[np.float64]:
    """Random convex-combination weights, flat Dirichlet over a random support.

    For each sample: a support size ``m`` uniform in ``{min_support, ..., J}``, a support of
    ``m`` references drawn uniformly without replacement, and weights on it from the flat
    Dirichlet distribution (normalized i.i.d. unit exponentials), zero elsewhere. With
    ``min_support = None`` (= J) every combination mixes all J references: the uniform
    distribution over the simplex, i.e. uniformly random points of the references' convex hull.

    Parameters
    ----------
    n_references : int
        Number J of reference lobes.
    samples : int
        Number of combinations.
    rng : numpy.random.Generator
    min_support : int, optional
        Smallest support size (1..J); default J.

    Returns
    -------
    ndarray, shape (samples, J)
        Non-negative rows summing to 1.
    """
    J = n_references
    lo = J if min_support is None else min_support
    m = rng.integers(lo, J + 1, size=samples)
    E = rng.exponential(size=(samples, J))
    if lo < J:
        order = np.argsort(rng.random((samples, J)), axis=1)
        ranks = np.argsort(order, axis=1)
        E *= ranks < m[:, None]
    return E / E.sum(axis=1, keepdims=True)


def _nearest(W: NDArray[np.float64], K: NDArray[np.float64], k: int) -> NDArray[np.int64]:
    """The k references nearest to each combination ``c = W[s] @ b``, each row sorted, from the
    Gram matrix K alone: ``||c - b_j||^2 = w.K.w - 2 (K w)_j + K_jj``."""
    KW = W @ K  # (samples, J), K symmetric
    d2 = np.einsum("sj,sj->s", KW, W)[:, None] - 2.0 * KW + np.diag(K)[None, :]
    nearest = np.argsort(d2, axis=1, kind="stable")[:, :k]
    nearest.sort(axis=1)
    return nearest


def candidate_neighbourhoods(
    B: ArrayLike,
    *,
    k: int = 8,
    samples: int = 10_000,
    seed: int = 0,
    min_support: int | None = None,
    B_sat: ArrayLike | None = None,
    cover: bool = False,
) -> NDArray[np.int64]:
    """Candidate neighbourhoods of the reference lobes (Ren et al. 2011, §5, after Eq. 14).

    Draws ``samples`` random convex combinations ``c = sum_j w_j b_j`` of the references
    (:func:`random_convex_weights`), takes for each the ``k`` references nearest to ``c`` under
    the Euclidean distance over the T components, ``||c - b_j||``, and keeps the distinct sets.
    Distances use the J x J Gram matrix of the references only
    (``||c - b_j||^2 = w.K.w - 2 (K w)_j + K_jj``), so the combinations are never formed.

    Parameters
    ----------
    B : array_like, shape (J, T)
        Normalized specular responses b_j of the chart's references (Eq. 13), aligned.
    k : int, default 8
        Neighbourhood size (the paper's k = 8). ``k >= J`` gives the single full set.
    samples : int, default 10000
        Number of random convex combinations (the paper's 10,000).
    seed : int, default 0
        Seed of :func:`numpy.random.default_rng`; the result is deterministic for a seed.
    min_support : int, optional
        Smallest number of references mixed in one combination (support size uniform in
        ``min_support..J``, support uniformly random). Default: all J, i.e. uniform points of
        the convex hull; on smooth synthetic 23-lobe charts this gives 20-35 sets for k = 8,
        the paper's "about 20". Smaller supports reach the hull's faces and give more sets
        (~50-100 for ``min_support`` 12..1).
    B_sat : array_like of bool, shape (J, T), optional
        Saturated components of the references; components saturated in *any* reference are
        left out of the distances. By default every component is used (saturated runs are
        expected to hold their Gaussian fill for matching, method.md §4.5).
    cover : bool, default False
        Also the k nearest references of each reference itself (the hull's vertices), so that
        every reference is in some set; those not drawn come after the drawn ones, in
        reference order. False: the paper's sets only.

    Returns
    -------
    ndarray of int64, shape (n_sets, min(k, J))
        Distinct neighbourhoods, each row sorted ascending (0-based reference indices), rows
        ordered by how often they were drawn (most frequent first), ties lexicographically.
    """
    Ba = np.asarray(B, dtype=np.float64)
    if Ba.ndim != 2 or Ba.shape[0] < 1 or Ba.shape[1] < 1:
        raise ShapeError("B", "(J, T) with J, T >= 1", Ba.shape)
    J, T = Ba.shape
    k = _check_int(k, "k", 1)
    samples = _check_int(samples, "samples", 1)
    seed = _check_int(seed, "seed", 0)
    if min_support is not None:
        min_support = _check_int(min_support, "min_support", 1)
        if min_support > J:
            raise InputError(
                f"min_support must be at most the number of references J = {J}",
                field="min_support",
                value=min_support,
            )
    if k >= J:
        return np.arange(J, dtype=np.int64)[None, :]
    keep = np.ones(T, dtype=bool)
    if B_sat is not None:
        Bs = np.asarray(B_sat, dtype=bool)
        if Bs.shape != (J, T):
            raise ShapeError("B_sat", f"({J}, {T})", Bs.shape)
        keep = ~Bs.any(axis=0)
        if not keep.any():
            raise InputError(
                "every component is saturated in some reference: no distances left",
                field="B_sat",
                hint="Pass B_sat=None to use the (Gaussian-filled) saturated components",
            )
    Bv = Ba[:, keep]
    if not np.all(np.isfinite(Bv)):
        bad = int(Bv.size - np.count_nonzero(np.isfinite(Bv)))
        raise InputError(
            f"{bad} non-finite value(s) (NaN or inf) in the used components", field="B"
        )
    K = Bv @ Bv.T
    rng = np.random.default_rng(seed)
    W = random_convex_weights(J, samples, rng, min_support=min_support)
    sets, counts = np.unique(_nearest(W, K, k), axis=0, return_counts=True)
    # most frequent first; np.unique already ordered the rows lexicographically (stable sort)
    sets = sets[np.argsort(-counts, kind="stable")]
    if cover:  # w = e_j: each reference's own k nearest (itself among them, at distance 0)
        seen = {tuple(r) for r in sets.tolist()}
        extra = []
        for r in _nearest(np.eye(J), K, k).tolist():
            if tuple(r) not in seen:
                seen.add(tuple(r))
                extra.append(r)
        if extra:
            sets = np.vstack([sets, np.array(extra, dtype=sets.dtype)])
    return np.ascontiguousarray(sets, dtype=np.int64)
