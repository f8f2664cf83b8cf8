"""The sub-sample step after Eq. 18 (step 3b of docs/normals.md): highlight times and the step."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from pocketrefl.normals.recover import highlight_times, subsample_normals


def naive_highlight_time(x, sat, level=0.5):
    """The centroid above ``median + level (max - median)`` about the maximum, clipped runs
    first set to their maximum: one sweep, plain Python."""
    x = [float(v) for v in x]
    t = 0
    while t < len(x):
        if not sat[t]:
            t += 1
            continue
        e = t
        while e < len(x) and sat[e]:
            e += 1
        top = max(x[t:e])
        x[t:e] = [top] * (e - t)
        t = e
    i = max(range(len(x)), key=lambda k: (x[k], -k))
    thr = float(np.median(x))
    thr += level * (x[i] - thr)
    if not x[i] > thr:
        return float(i)
    lo, up = i, i
    while lo > 0 and x[lo - 1] >= thr:
        lo -= 1
    while up < len(x) - 1 and x[up + 1] >= thr:
        up += 1
    w = [x[k] - thr for k in range(lo, up + 1)]
    return sum(wk * k for wk, k in zip(w, range(lo, up + 1), strict=True)) / sum(w)


def test_clipped_plateau_time_is_its_middle():
    # a clipped highlight divided by a rising Lambertian reference: a sloped plateau on 30..40
    x = np.zeros((1, 100))
    x[0, 30:41] = np.linspace(1.0, 2.0, 11)
    sat = np.zeros((1, 100), bool)
    sat[0, 30:41] = True
    # flattened: weights 1 on 30..40 -> the middle, 35
    assert highlight_times(x, [(0, 100)], saturated=sat)[0, 0] == pytest.approx(35.0, abs=1e-12)
    # as it is: weights (k / 10) at 30 + k -> 30 + sum k^2 / sum k = 30 + 385 / 55 = 37
    assert highlight_times(x, [(0, 100)])[0, 0] == pytest.approx(37.0, abs=1e-12)


def test_highlight_time_of_a_symmetric_peak_and_per_sweep():
    t = np.arange(120, dtype=float)
    tent = np.maximum(0.0, 1.0 - np.abs(t - 30.0) / 8.0)  # symmetric about 30
    two = np.concatenate([tent[:60], np.roll(tent[:60], 17)])  # second sweep: 60 + 47
    out = highlight_times(np.stack([tent, two]), [(0, 60), (60, 120)])
    np.testing.assert_allclose(out[1], [30.0, 107.0], atol=1e-12)
    assert out[0, 1] == 60.0  # a sweep without a highlight: its first maximum's column


@settings(max_examples=40)
@given(st.integers(0, 10**6), st.integers(12, 60), st.floats(0.2, 0.8))
def test_highlight_times_match_naive(seed, n, level):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, (3, 2 * n))
    x[:, rng.integers(0, n)] += 2.0
    sat = rng.uniform(size=x.shape) < 0.2
    out = highlight_times(x, [(0, n), (n, 2 * n)], saturated=sat, level=level)
    for p in range(3):
        for k, (a, b) in enumerate([(0, n), (n, 2 * n)]):
            ref = a + naive_highlight_time(x[p, a:b], sat[p, a:b], level)
            assert out[p, k] == pytest.approx(ref, rel=1e-12, abs=1e-12)


def _cap(step=0.02, r=0.3):
    g = np.arange(-r, r + 1e-9, step)
    x, y = np.meshgrid(g, g)
    keep = x**2 + y**2 <= r * r
    xy = np.stack([x[keep], y[keep]], 1)
    return np.column_stack([xy, np.sqrt(1 - (xy**2).sum(1))])


J = np.array([[200.0, 30.0], [-20.0, 250.0]])  # d t_k / d n_xy (frames per unit of n_x, n_y)
T0 = np.array([100.0, 400.0])


def _times(n):
    return np.asarray(n)[:, :2] @ J + T0


def test_subsample_step_recovers_a_normal_between_the_samples():
    cap = _cap()
    truth = np.array([[0.013, -0.027], [0.101, 0.057], [-0.149, 0.0033]])
    nt = np.column_stack([truth, np.sqrt(1 - (truth**2).sum(1))])
    _, j = cKDTree(cap).query(nt)
    act = np.ones((3, 2), bool)
    n, lim = subsample_normals(_times(nt), j, act, cap, _times(cap))
    np.testing.assert_allclose(n, nt, atol=1e-9)  # linear times: the exact normal
    assert not lim.any()
    # one sweep without a highlight keeps its time: the other sweep's equation alone moves n
    act[:, 1] = False
    n1, _ = subsample_normals(_times(nt), j, act, cap, _times(cap))
    np.testing.assert_allclose(_times(n1)[:, 0], _times(nt)[:, 0], atol=1e-7)
    np.testing.assert_allclose(_times(n1)[:, 1], _times(cap[j])[:, 1], atol=1e-7)


def test_subsample_step_is_limited_to_the_searched_neighbourhood():
    cap = _cap()
    j = np.array([len(cap) // 2, -1])  # the centre sample; and a texel without one
    far = _times(cap[j[:1]]) + np.array([[60.0, 0.0]])  # 0.3 of n_x away: far outside
    n, lim = subsample_normals(np.vstack([far, far]), j, np.ones((2, 2), bool), cap, _times(cap))
    d, _ = cKDTree(cap).query(cap[j[0]], k=16)
    step = np.linalg.norm(n[0, :2] - cap[j[0], :2])
    assert lim[0] and step == pytest.approx(d[-1], rel=1e-9)
    assert np.isnan(n[1]).all() and not lim[1]
