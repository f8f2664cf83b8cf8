"""Candidate neighbourhoods (Ren et al. 2011, §5: about 20 sets for k = 8 and 23 references)."""

from __future__ import annotations

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl._shared.errors import ShapeError
from pocketrefl.reconstruct.neighbourhoods import candidate_neighbourhoods, random_convex_weights


def lobes(J: int = 23, T: int = 900, seed: int = 1) -> np.ndarray:
    """Smooth peaked lobes of various widths near the middle of the sequence."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)
    c = T / 2 + rng.normal(0, T / 60, J)
    w = np.exp(rng.uniform(np.log(T / 150), np.log(T / 6), J))
    p = rng.uniform(1, 2, J)
    B = np.exp(-0.5 * np.abs((t[None] - c[:, None]) / w[:, None]) ** (2 * p[:, None]))
    return B / B.sum(axis=1, keepdims=True) * 100


def check_sets(S: np.ndarray, J: int, k: int) -> None:
    assert S.dtype == np.int64 and S.ndim == 2 and S.shape[1] == k
    assert S.min() >= 0 and S.max() < J
    assert np.all(np.diff(S, axis=1) > 0), "rows sorted, members distinct"
    assert np.unique(S, axis=0).shape[0] == S.shape[0], "rows distinct"


def test_count_like_the_paper_and_deterministic():
    B = lobes()
    S = candidate_neighbourhoods(B, k=8)
    check_sets(S, 23, 8)
    # the paper: "about 20" distinct sets for k = 8 and 23 references
    assert 8 <= S.shape[0] <= 60, S.shape
    np.testing.assert_array_equal(S, candidate_neighbourhoods(B, k=8, seed=0))
    S2 = candidate_neighbourhoods(B, k=8, seed=7)
    check_sets(S2, 23, 8)
    # the most frequent sets are stable across seeds
    assert any((S2 == S[0]).all(axis=1))


@pytest.mark.parametrize("k", [1, 3, 12, 22])
def test_other_k(k):
    B = lobes(seed=2)
    S = candidate_neighbourhoods(B, k=k, samples=2000)
    check_sets(S, 23, k)


def test_k_at_least_J_gives_the_full_set():
    B = lobes(J=6, T=50)
    for k in (6, 9):
        np.testing.assert_array_equal(candidate_neighbourhoods(B, k=k), [np.arange(6)])


def test_random_support_gives_more_sets():
    B = lobes()
    full = candidate_neighbourhoods(B, k=8, samples=3000)
    rand = candidate_neighbourhoods(B, k=8, samples=3000, min_support=1)
    check_sets(rand, 23, 8)
    assert rand.shape[0] >= full.shape[0]


def test_nearest_of_a_pure_reference_contains_it():
    # k = 1 with single-reference supports: each combination is some b_j itself, whose
    # nearest reference (distance 0) is j, so every reference appears as a singleton.
    B = lobes(J=10, T=200)
    rng = np.random.default_rng(0)
    W = random_convex_weights(10, 500, rng, min_support=1)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)
    assert np.all(W >= 0)
    S = candidate_neighbourhoods(B, k=1, samples=3000, min_support=1)
    assert set(S[:, 0]) == set(range(10))


def test_cover_puts_every_reference_in_a_set():
    # a near-mirror lobe among broad ones (the default chart's tungsten-carbide, the sharpest
    # reference a chart may hold): uniform points of the hull are never near that vertex, so
    # the paper's sets leave it out; cover=True adds each reference's own k nearest after the
    # drawn sets, which stay as they were
    B = lobes()
    t = np.arange(B.shape[1])
    B[0] = 400 * np.exp(-0.5 * ((t - 450) / 2.0) ** 2)
    drawn = candidate_neighbourhoods(B, k=8)
    assert not np.any(drawn == 0)
    S = candidate_neighbourhoods(B, k=8, cover=True)
    check_sets(S, 23, 8)
    np.testing.assert_array_equal(S[: len(drawn)], drawn)
    K = B @ B.T
    d2 = np.diag(K)[:, None] - 2 * K + np.diag(K)[None, :]
    for j in range(23):  # brute force: j's own 8 nearest are one of the sets
        own = np.sort(np.argsort(d2[j], kind="stable")[:8])
        assert j in own  # itself, at distance 0
        assert any((S == own).all(axis=1)), j
    assert set(S.ravel()) == set(range(23))
    # nothing to add when the drawn sets already hold every reference's own: k >= J
    np.testing.assert_array_equal(candidate_neighbourhoods(B, k=23, cover=True), [np.arange(23)])


def test_saturated_components_ignored():
    B = lobes(J=12, T=300)
    rng = np.random.default_rng(3)
    sat = rng.random(B.shape) < 0.03
    corrupt = np.where(sat, 1e6, B)
    corrupt[0, np.nonzero(sat[0])[0][:1]] = np.nan
    a = candidate_neighbourhoods(B, k=4, B_sat=sat)
    b = candidate_neighbourhoods(corrupt, k=4, B_sat=sat)
    np.testing.assert_array_equal(a, b)


def test_errors():
    B = lobes(J=5, T=40)
    with pytest.raises(InputError, match="k must be an integer"):
        candidate_neighbourhoods(B, k=0)
    with pytest.raises(InputError, match="samples"):
        candidate_neighbourhoods(B, samples=0)
    with pytest.raises(InputError, match="min_support"):
        candidate_neighbourhoods(B, k=2, min_support=6)
    with pytest.raises(ShapeError):
        candidate_neighbourhoods(B[0])
    with pytest.raises(ShapeError):
        candidate_neighbourhoods(B, k=2, B_sat=np.zeros((5, 3), bool))
    with pytest.raises(InputError, match="non-finite"):
        candidate_neighbourhoods(np.where(B > 0.5, np.nan, B), k=2)
    with pytest.raises(InputError, match="every component"):
        candidate_neighbourhoods(B, k=2, B_sat=np.ones((5, 40), bool))
