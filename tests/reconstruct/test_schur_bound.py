"""The quick lower bound of an unflagged pixel (``schur_lower_bound``) against the general one.

``solve_pixels_kernel`` prunes candidates whose lower bound exceeds the best score found so far.
For a pixel without flagged samples it takes the bound from the candidate's precomputed factors
of the specular block (``chart_bound_factors``, the Schur complement of the diffuse column)
instead of factorising the colour-weighted Gram matrix: the same quantity,
``yty - h^T G^-1 h - PRUNE_MARGIN yty``, in another elimination order. These tests hold it to the
general bound (``ls_lower_bound``) to rounding, and below the constrained minimum it must bound.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pocketrefl.reconstruct import _kernels


def _unit(rng, n=3):
    v = np.abs(rng.normal(size=n)) + 0.05
    return v / np.sqrt(v @ v)


def _problem(seed, k, T, dependent):
    rng = np.random.default_rng(seed)
    a = np.full(T, 1.0)
    B = np.maximum(rng.normal(size=(k, T)), 0.0) * rng.uniform(0.1, 3.0, (k, 1))
    if dependent:
        B[1] = B[0]  # a singular specular block: no quick bound
    X = np.vstack([a, B])
    MF = (X @ X.T)[None]
    d, s = _unit(rng), _unit(rng)
    u = np.abs(rng.normal(size=k + 1))
    R = np.outer(X.T @ u, s) + 0.3 * np.outer(a, d) + 0.2 * rng.normal(size=(T, 3))
    q = X @ R  # (k+1, 3) projections
    h = np.concatenate([[d @ q[0]], q[1:] @ s])
    yty = float(np.sum(R * R))
    return MF, d, s, h, yty


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.integers(1, 9),
    T=st.integers(12, 60),
    dependent=st.booleans(),
)
def test_quick_bound_is_the_general_bound(seed, k, T, dependent):
    MF, d, s, h, yty = _problem(seed, k, T, dependent and k >= 2)
    n = k + 1
    LC, LCinv, W = np.zeros((1, k, k)), np.zeros((1, k)), np.zeros((1, k))
    Wsq, ok = np.zeros(1), np.zeros(1, np.uint8)
    _kernels.chart_bound_factors(MF, LC, LCinv, W, Wsq, ok)
    dd, ds, ss = d @ d, d @ s, s @ s
    G = np.empty((n, n))
    G[0, 0] = dd * MF[0, 0, 0]
    G[1:, 0] = G[0, 1:] = ds * MF[0, 1:, 0]
    G[1:, 1:] = ss * MF[0, 1:, 1:]
    general = _kernels.ls_lower_bound(G, h, yty, np.empty((n, n)), np.empty(n))
    # the constrained minimum both must bound: NNLS in Gram form
    x = np.empty(n)
    scratch = (np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n))
    nn = _kernels.nnls_gram_core(
        G, h, yty, x, *scratch, np.empty(n, np.int64), np.empty(n, np.int64)
    )
    if dependent and k >= 2:
        assert ok[0] == 0  # duplicate references: the quick bound is not used
        return
    assert ok[0] == 1
    quick = _kernels.schur_lower_bound(
        MF[0], LC[0], LCinv[0], W[0], Wsq[0], dd, ds, ss, h, yty, np.empty(k)
    )
    assert quick >= 0.0
    assert quick <= nn * (1 + 1e-12) + 1e-12 * yty
    if general > 0.0:  # both informative: the same quantity to rounding
        assert abs(quick - general) <= 1e-9 * yty
