"""Tests of the banded DTW about a centre path and of ``align_grid`` (pocketrefl.align.grid)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pocketrefl import InputError
from pocketrefl._shared.errors import ShapeError
from pocketrefl.align import align_batch, align_grid, band_rows, dtw_path, dtw_path_centred


def gaussian(t, centre, sigma):
    return np.exp(-0.5 * ((np.asarray(t, dtype=np.float64) - centre) / sigma) ** 2)


def positions(pi, pj, n):
    """Mean source index per reference index (the ``positions`` of AlignResult)."""
    return np.array([pj[pi == i].mean() for i in range(n)])


def banded_naive(p, q, lam, tau, lo, hi):
    """dtw_naive (tests/naive) restricted to the cells lo[i] <= j <= hi[i] (0-based rows).

    Returns (path_ref, path_src, cost); cost inf and paths None if no path exists.
    """
    p = [float(v) for v in p]
    q = [float(v) for v in q]
    n, m = len(p), len(q)
    inf = math.inf
    qmax = max(q)
    match_only = [False] + [tau is not None and v > tau * qmax for v in q]
    E = [[inf] * (m + 1) for _ in range(n + 1)]
    cins = [[0] * (m + 1) for _ in range(n + 1)]
    cdel = [[0] * (m + 1) for _ in range(n + 1)]
    step = [[0] * (m + 1) for _ in range(n + 1)]
    E[0][0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            if not lo[i - 1] <= j - 1 <= hi[i - 1]:
                continue
            d = p[i - 1] * p[i - 1] * p[i - 1] - q[j - 1] * q[j - 1] * q[j - 1]
            c = d * d
            cands = [(E[i - 1][j - 1] + (c + lam * 0), 0, 0, 0)]
            if not match_only[j]:
                ki = cins[i - 1][j] + 1
                cands.append((E[i - 1][j] + (c + lam * ki), 1, ki, 0))
                kd = cdel[i][j - 1] + 1
                cands.append((E[i][j - 1] + (c + lam * kd), 2, 0, kd))
            best = cands[0]
            for cand in cands[1:]:
                if cand[0] < best[0]:
                    best = cand
            E[i][j], step[i][j], cins[i][j], cdel[i][j] = best
    cost = E[n][m]
    if not math.isfinite(cost):
        return None, None, cost
    i, j = n, m
    pi, pj = [], []
    while True:
        pi.append(i - 1)
        pj.append(j - 1)
        if i == 1 and j == 1:
            break
        s = step[i][j]
        i, j = (i - 1, j - 1) if s == 0 else ((i - 1, j) if s == 1 else (i, j - 1))
    return pi[::-1], pj[::-1], cost


def is_edge(i, j, lo, hi, n, m):
    return (
        (j == lo[i] and j > 0)
        or (j == hi[i] and j < m - 1)
        or (i > 0 and j > hi[i - 1])
        or (i < n - 1 and j < lo[i + 1])
    )


_values = st.one_of(st.floats(0.0, 1.0, allow_nan=False), st.sampled_from([0.0, 0.25, 0.5, 1.0]))


@st.composite
def _centre(draw, n, m):
    raw = draw(st.lists(st.floats(0.0, float(m - 1)), min_size=n, max_size=n))
    return np.sort(np.array(raw))


# --- band geometry ----------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(data=st.data(), n=st.integers(1, 30), m=st.integers(1, 30), w=st.integers(0, 6))
def test_band_rows_are_a_connected_staircase(data, n, m, w):
    c = data.draw(_centre(n, m))
    lo, hi = band_rows(c, w, m)
    assert lo[0] == 0 and hi[-1] == m - 1
    assert np.all((0 <= lo) & (lo <= hi) & (hi <= m - 1))
    assert np.all(np.diff(lo) >= 0) and np.all(np.diff(hi) >= 0)
    assert np.all(lo[1:] <= hi[:-1] + 1)  # every row touches the previous one
    r = np.floor(c + 0.5).astype(np.int64)
    assert np.all(lo <= np.maximum(r - w, 0)) and np.all(hi >= np.minimum(r + w, m - 1))


# --- banded kernel against the brute-force reference --------------------------------------------


@settings(max_examples=250, deadline=None)
@given(
    data=st.data(),
    p=st.lists(_values, min_size=1, max_size=25),
    q=st.lists(_values, min_size=1, max_size=25),
    lam=st.one_of(st.just(0.0), st.floats(0.0, 0.3), st.sampled_from([0.01, 0.25])),
    tau=st.one_of(st.none(), st.sampled_from([0.0, 0.5, 0.9])),
    w=st.integers(0, 6),
)
def test_banded_kernel_matches_naive_on_its_band(data, p, q, lam, tau, w):
    n, m = len(p), len(q)
    c = data.draw(_centre(n, m))
    lo, hi = band_rows(c, w, m)
    ref_i, ref_j, ref_cost = banded_naive(p, q, lam, tau, lo, hi)
    pi, pj, cost, touched = dtw_path_centred(p, q, c, width=w, lam=lam, tau=tau)
    if ref_i is None:
        assert pi.size == 0 and math.isinf(cost) and touched
        return
    assert pi.tolist() == ref_i and pj.tolist() == ref_j
    assert cost == ref_cost  # same expressions in the same order: bit-identical
    edge = any(is_edge(i, j, lo, hi, n, m) for i, j in zip(ref_i, ref_j, strict=True))
    assert touched == edge


@settings(max_examples=150, deadline=None)
@given(
    data=st.data(),
    n=st.integers(1, 20),
    m=st.integers(1, 20),
    lanes=st.integers(1, 6),
    w=st.integers(0, 4),
    match_only=st.floats(0.0, 0.6),
)
def test_lock_step_backtrace_equals_lane_by_lane(data, n, m, lanes, w, match_only):
    """``backtrace_lanes`` (all lanes in one walk, used by both grid kernels) against the
    one-lane ``backtrace_band``: same paths, lengths, edge flags, and -1 for a lane whose
    match-only cells leave no banded path."""
    from pocketrefl.align import _band_kernels as bk
    from pocketrefl.align import _kernels as k

    lo, hi = band_rows(data.draw(_centre(n, m)), w, m)
    off = np.empty(n + 1, np.int64)
    S = bk.band_offsets(lo, hi, off)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    p3 = rng.random(n) ** 3
    q3 = np.ascontiguousarray(rng.random((m, lanes)) ** 3)
    mo = (rng.random((m, lanes)) < match_only).astype(np.uint8)
    barrier = np.empty((m, lanes))
    for lane in range(lanes):
        k.match_barrier(np.ascontiguousarray(mo[:, lane]), lane, barrier)
    E, ins = np.empty((m, lanes)), np.empty((m, lanes), np.int64)
    kdel, el, ed = np.empty(lanes, np.int64), np.empty(lanes), np.empty(lanes)
    pred = np.empty((S, lanes), np.uint8)
    bk.dtw_band_lanes(p3, q3, barrier, 0.05, lo, hi, off, E, ins, kdel, el, ed, pred)
    PI, PJ = np.empty((lanes, n + m), np.int64), np.empty((lanes, n + m), np.int64)
    h, touched = np.empty(lanes, np.int64), np.empty(lanes, np.bool_)
    k.backtrace_lanes(pred, lanes, lo, hi, off, True, PI, PJ, h, touched)
    path_i, path_j = np.empty(n + m, np.int64), np.empty(n + m, np.int64)
    for lane in range(lanes):
        h1, t1 = bk.backtrace_band(pred, lane, lo, hi, off, n, m, path_i, path_j)
        assert (h[lane], touched[lane]) == (h1, t1)
        if h1 > 0:
            fi, fj = np.empty(h1, np.int64), np.empty(h1, np.int64)
            k.path_forwards(PI, PJ, lane, h1, fi, fj)
            assert fi.tolist() == path_i[:h1].tolist() and fj.tolist() == path_j[:h1].tolist()


def test_centre_on_the_full_path_with_a_wide_band_is_the_full_search():
    rng = np.random.default_rng(3)
    t = np.arange(120)
    p = gaussian(t, 60, 8) + 0.05 * rng.random(120)
    q = gaussian(t[:110], 52, 9) + 0.05 * rng.random(110)
    fi, fj, fc = dtw_path(p, q)
    c = positions(fi, fj, 120)
    for w in (110, 500):  # band = the whole grid: no edge cells at all
        bi, bj, bc, touched = dtw_path_centred(p, q, c, width=w)
        np.testing.assert_array_equal(bi, fi)
        np.testing.assert_array_equal(bj, fj)
        assert bc == fc and not touched
    bi, bj, bc, touched = dtw_path_centred(p, q, c, width=12)
    assert not touched
    np.testing.assert_array_equal(bj, fj)
    assert bc == fc


def test_zero_width_about_the_diagonal_on_identical_sequences():
    p = gaussian(np.arange(60), 30, 5)
    bi, bj, cost, touched = dtw_path_centred(p, p, np.arange(60.0), width=0)
    np.testing.assert_array_equal(bi, np.arange(60))
    np.testing.assert_array_equal(bj, np.arange(60))
    assert cost == 0.0
    assert touched  # with w = 0 every interior cell is an edge cell: the rule cannot certify


@settings(max_examples=200, deadline=None)
@given(
    data=st.data(),
    p=st.lists(_values, min_size=1, max_size=20),
    q=st.lists(_values, min_size=1, max_size=20),
    tau=st.one_of(st.none(), st.sampled_from([0.5, 0.9])),
    w=st.integers(0, 5),
)
def test_plain_dtw_full_path_inside_the_band_is_reproduced(data, p, q, tau, w):
    # lam = 0: a shortest-path problem. If the full search's path lies in the band, banded E >=
    # full E everywhere with equality along that path, so the banded search returns the same
    # path (tie-breaking included) and cost. This is the only exact guarantee there is.
    n, m = len(p), len(q)
    fi, fj, fc = banded_naive(p, q, 0.0, tau, [0] * n, [m - 1] * n)
    if fi is None:
        return
    c = data.draw(_centre(n, m))
    lo, hi = band_rows(c, w, m)
    if not all(lo[i] <= j <= hi[i] for i, j in zip(fi, fj, strict=True)):
        return
    bi, bj, bc, _ = dtw_path_centred(p, q, c, width=w, lam=0.0, tau=tau)
    assert bi.tolist() == fi and bj.tolist() == fj and bc == fc


def test_untouched_banded_optimum_need_not_be_global():
    # The honest limit of the fallback rule: the banded optimum is the diagonal, which visits
    # no edge cell of the width-1 band, yet the full search's cheaper path runs outside it.
    p, q = [0.5, 1.0, 0.5, 0.25], [0.25, 0.25, 0.25, 1.0]
    fi, fj, fc = dtw_path(p, q, lam=0.0, tau=None)
    bi, bj, bc, touched = dtw_path_centred(p, q, np.arange(4.0), width=1, lam=0.0, tau=None)
    assert not touched
    assert bi.tolist() == [0, 1, 2, 3] and bj.tolist() == [0, 1, 2, 3]
    assert fj.tolist() == [0, 1, 2, 3, 3, 3] and fc < bc


def test_untouched_means_identical_empirically_for_near_true_centres():
    # Empirical rate of "untouched but different" on random small pairs whose centre is the
    # full path's warp perturbed by up to +-2 frames (what neighbouring pixels supply). Measured
    # ~1% (random values; real warps are smoother); guard against a regression to much worse.
    rng = np.random.default_rng(0)
    untouched = wrong = 0
    for trial in range(600):
        n, m = int(rng.integers(2, 25)), int(rng.integers(2, 25))
        p, q = rng.random(n), rng.random(m)
        lam = (0.0, 0.01, 0.1)[trial % 3]
        fi, fj, fc = dtw_path(p, q, lam=lam, tau=None)
        c = positions(fi, fj, n) + rng.integers(-2, 3)
        c = np.maximum.accumulate(np.clip(c, 0, m - 1))
        w = int(rng.integers(1, 5))
        bi, bj, bc, touched = dtw_path_centred(p, q, c, width=w, lam=lam, tau=None)
        if touched:
            continue
        untouched += 1
        same = bc == fc and np.array_equal(bi, fi) and np.array_equal(bj, fj)
        wrong += not same
    assert untouched > 100
    assert wrong / untouched < 0.05


def test_dtw_path_centred_bad_input():
    p = np.linspace(0, 1, 5)
    with pytest.raises(ShapeError, match="centre"):
        dtw_path_centred(p, p, np.arange(4.0), width=2)
    with pytest.raises(InputError, match="non-decreasing"):
        dtw_path_centred(p, p, np.arange(5.0)[::-1], width=2)
    with pytest.raises(InputError, match="non-finite"):
        dtw_path_centred(p, p, np.r_[0, 1, np.nan, 3, 4], width=2)
    with pytest.raises(InputError, match="width"):
        dtw_path_centred(p, p, np.arange(5.0), width=-1)


# --- align_grid -----------------------------------------------------------------------------


def _shifting_grid(ry, rx, n, seed=0, noise=0.02):
    """Gaussian peaks whose shift (and width) vary linearly over the grid, plus noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    y, x = np.mgrid[0:ry, 0:rx]
    shift = (-25 + 50 * x / max(rx - 1, 1) + 15 * y / max(ry - 1, 1)).ravel()
    sigma = (8 + 3 * y / max(ry - 1, 1)).ravel()
    q = gaussian(t[None, :], n / 2 + shift[:, None], sigma[:, None])
    q += noise * rng.random(q.shape)
    q = (q - q.min(1, keepdims=True)) / np.ptp(q, axis=1, keepdims=True)
    p = gaussian(t, n / 2, 9)
    x3 = (q[:, :, None] * np.array([0.2, 0.5, 0.9])).astype(np.float32)
    f = rng.random(q.shape) < 0.02
    return p, q.astype(np.float32), x3, f


def _assert_same(g, b):
    np.testing.assert_array_equal(g.warped, b.warped)
    np.testing.assert_array_equal(g.flags, b.flags)
    np.testing.assert_array_equal(g.positions, b.positions)
    np.testing.assert_array_equal(g.cost, b.cost)
    np.testing.assert_array_equal(g.relaxed, b.relaxed)
    assert g.warped.dtype == b.warped.dtype and g.positions.dtype == b.positions.dtype


@pytest.mark.parametrize(
    ("ry", "rx", "step", "band", "envelope", "noise"),
    [
        (20, 23, 8, 16, True, 0.0),
        (20, 23, 5, 12, False, 0.0),
        (9, 7, 4, 8, True, 0.0),
        (1, 30, 8, 16, True, 0.0),
        # Noise on the flat tails makes many near-equal paths there (costs within ~1e-10 of
        # each other); a band about as wide as the peak keeps the full search's choice inside.
        (20, 23, 8, 32, True, 0.02),
    ],
)
def test_align_grid_equals_align_batch_on_smooth_shifts(ry, rx, step, band, envelope, noise):
    p, q, x, f = _shifting_grid(ry, rx, 160, noise=noise)
    b = align_batch(p, q, x, flags=f)
    g = align_grid(p, q, x, grid_shape=(ry, rx), flags=f, band=band, step=step, envelope=envelope)
    _assert_same(g, b)
    banded = ~g.coarse
    assert g.fallback_fraction < 0.2, g.fallback_fraction  # smooth warps: few fallbacks
    assert g.cells < g.full_cells
    print(
        f"grid {ry}x{rx} step {step} band {band}: fallback {g.n_fallback}/{banded.sum()} "
        f"({g.fallback_fraction:.1%}), cells {g.cells / g.full_cells:.1%} of the full search"
    )


def test_a_coarse_cell_runs_as_one_lane_group_whatever_its_size(monkeypatch):
    """The cells along a grid's last row and column hold more than 64 texels at step 8 (here 70
    and 77 of a 25 x 25 grid): each runs as one group of up to BAND_LANES_MAX lanes, and the
    result is the same, bit for bit, as splitting it into groups of 64 and a remainder (the
    lanes of a cell share its band under ``envelope``; each lane's DP is its own)."""
    import pocketrefl.align._band_kernels as bk
    from pocketrefl.align.grid import _lane_groups, coarse_axis

    ry = rx = 25
    ys, xs = coarse_axis(ry, 8), coarse_axis(rx, 8)
    coarse = np.zeros(ry * rx, bool)
    coarse[(ys[:, None] * rx + xs[None, :]).ravel()] = True
    rest = np.flatnonzero(~coarse).astype(np.int64)
    _, gstart = _lane_groups(rest, rx, ys, xs)
    sizes = np.diff(gstart)
    assert sizes.size == 9 and sorted(set(sizes.tolist())) == [63, 70, 77]
    p, q, x, f = _shifting_grid(ry, rx, 160, noise=0.02)
    one = align_grid(p, q, x, grid_shape=(ry, rx), flags=f, band=32, step=8)
    monkeypatch.setattr(bk, "BAND_LANES_MAX", bk.BAND_LANES)
    _, gstart64 = _lane_groups(rest, rx, ys, xs)
    assert np.diff(gstart64).max() == 64 and gstart64.size - 1 == 9 + 5
    split = align_grid(p, q, x, grid_shape=(ry, rx), flags=f, band=32, step=8)
    _assert_same(one, split)
    np.testing.assert_array_equal(one.fallback_reason, split.fallback_reason)
    assert one.cells == split.cells
    _assert_same(one, align_batch(p, q, x, flags=f))


def test_align_grid_falls_back_where_the_band_binds():
    # One texel with a far-off peak: its true path leaves any band about its neighbours'.
    p, q, x, f = _shifting_grid(12, 12, 160, noise=0.0)
    k = 5 * 12 + 6
    q[k] = gaussian(np.arange(160), 20, 6).astype(np.float32)
    q[k + 1] = 1.0  # constant source: only the diagonal obeys tau
    x[k + 1] = 0.5
    b = align_batch(p, q, x, flags=f)
    g = align_grid(p, q, x, grid_shape=(12, 12), flags=f, band=10, step=4)
    _assert_same(g, b)
    assert g.fallback[k] and g.fallback[k + 1]
    assert g.fallback_reason[k + 1] in (2, 3)  # no banded path, or a costly one
    # The far-off peak's banded optimum sits inside the wrong band (it touches no edge): only
    # the cost test catches it.
    assert g.fallback_reason[k] == 3
    loose = align_grid(p, q, x, grid_shape=(12, 12), band=10, step=4, max_cost_ratio=None)
    assert not loose.fallback[k] and loose.cost[k] > 2 * b.cost[k]
    m = align_grid(p, q, x, grid_shape=(12, 12), flags=f, band=10, step=4, max_spread=0.0)
    _assert_same(m, b)
    assert m.fallback[~m.coarse].all()  # every neighbour spread exceeds 0 frames


def test_align_grid_two_dimensional_calibrated_and_progress():
    p, q, x, _ = _shifting_grid(6, 10, 80)
    seen = []
    g = align_grid(p, q, x[:, :, 1], grid_shape=(6, 10), band=8, step=3, progress=seen.append)
    b = align_batch(p, q, x[:, :, 1])
    _assert_same(g, b)
    assert g.warped.shape == (60, 80) and sum(seen) == 60


def test_align_grid_bad_input():
    p, q, x, _ = _shifting_grid(4, 5, 30)
    with pytest.raises(ShapeError, match="grid_shape"):
        align_grid(p, q, x, grid_shape=(4, 4))
    with pytest.raises(InputError, match="grid_shape"):
        align_grid(p, q, x, grid_shape=None)
    with pytest.raises(InputError, match="band"):
        align_grid(p, q, x, grid_shape=(4, 5), band=-1)
    with pytest.raises(InputError, match="step"):
        align_grid(p, q, x, grid_shape=(4, 5), step=0)
    with pytest.raises(InputError, match="max_spread"):
        align_grid(p, q, x, grid_shape=(4, 5), max_spread=-1.0)
    with pytest.raises(ShapeError, match="calibrated"):
        align_grid(p, q, x[:, :-1], grid_shape=(4, 5))
