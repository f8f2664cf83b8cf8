"""Tests of the adapted DTW (method.md section 5, Eqs. 8-10, Appendix of Ren et al. 2011)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pocketrefl import InputError
from pocketrefl._shared.errors import ShapeError
from pocketrefl.align import align_batch, default_lambda, dtw_path, warp_to_reference

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "naive"))
from dtw_naive import dtw_naive, warp_naive  # noqa: E402


def gaussian(t, centre, sigma):
    return np.exp(-0.5 * ((np.asarray(t, dtype=np.float64) - centre) / sigma) ** 2)


# --- kernel against the brute-force reference -------------------------------------------------

# Values from a small set make exact ties (and so the tie-breaking order) common.
_values = st.one_of(
    st.floats(0.0, 1.0, allow_nan=False),
    st.sampled_from([0.0, 0.25, 0.5, 1.0]),
)


@settings(max_examples=250, deadline=None)
@given(
    p=st.lists(_values, min_size=1, max_size=30),
    q=st.lists(_values, min_size=1, max_size=30),
    lam=st.one_of(st.just(0.0), st.floats(0.0, 0.3), st.sampled_from([0.01, 0.25])),
    tau=st.one_of(st.none(), st.sampled_from([0.0, 0.5, 0.9]), st.floats(0.0, 1.0)),
    band=st.one_of(st.none(), st.integers(0, 8)),
)
def test_kernel_matches_naive(p, q, lam, tau, band):
    ref_i, ref_j, ref_cost = dtw_naive(p, q, lam, tau, band)
    if ref_i is None:  # no admissible path under the match-only rule
        with pytest.raises(InputError, match="match-only"):
            dtw_path(p, q, lam=lam, tau=tau, band=band)
        return
    pi, pj, cost = dtw_path(p, q, lam=lam, tau=tau, band=band)
    assert pi.tolist() == ref_i
    assert pj.tolist() == ref_j
    assert cost == pytest.approx(ref_cost, rel=1e-9, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 25),
    m=st.integers(1, 25),
    channels=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_warp_matches_naive(n, m, channels, seed):
    rng = np.random.default_rng(seed)
    p, q = rng.random(n), rng.random(m)
    x = rng.random((m, channels))
    f = rng.random(m) < 0.3
    pi, pj, _ = dtw_path(p, q, tau=None)
    w, wf, pos = warp_to_reference(pi, pj, x, n, flags=f)
    rw, rf, rpos = warp_naive(pi.tolist(), pj.tolist(), x.tolist(), n, f.tolist())
    np.testing.assert_array_equal(w, np.array(rw))
    np.testing.assert_array_equal(wf, np.array(rf))
    np.testing.assert_array_equal(pos, np.array(rpos))


# --- path semantics ---------------------------------------------------------------------------


def test_identical_sequences_give_the_diagonal():
    p = gaussian(np.arange(60), 30, 5)
    pi, pj, cost = dtw_path(p, p)
    np.testing.assert_array_equal(pi, np.arange(60))
    np.testing.assert_array_equal(pj, np.arange(60))
    assert cost == 0.0


def test_path_endpoints_and_steps():
    rng = np.random.default_rng(1)
    pi, pj, _ = dtw_path(rng.random(40), rng.random(55))
    assert (pi[0], pj[0], pi[-1], pj[-1]) == (0, 0, 39, 54)
    steps = set(zip(np.diff(pi).tolist(), np.diff(pj).tolist(), strict=True))
    assert steps <= {(1, 1), (1, 0), (0, 1)}


@pytest.mark.parametrize("shift", [-12, -5, 3, 9])
def test_known_shift_is_recovered_exactly(shift):
    # A Gaussian specular peak seen `shift` frames later in the source (method.md section 5:
    # two points of one BRDF reach the same half-vector at different times).
    n = 200
    t = np.arange(n)
    p = gaussian(t, 90, 6)
    q = gaussian(t, 90 + shift, 6)
    calibrated = np.stack([2.0 * q, 3.0 * q], axis=1)  # albedo-scaled calibrated source
    pi, pj, _ = dtw_path(p, q)
    warped, _, pos = warp_to_reference(pi, pj, calibrated, n)
    peak = int(np.argmax(p))
    assert int(np.argmax(warped[:, 0])) == peak
    assert pos[peak] - peak == shift
    core = p > 0.05
    np.testing.assert_array_equal(pos[core] - t[core], shift)
    np.testing.assert_allclose(warped[core, 0], 2.0 * p[core], atol=1e-12)
    np.testing.assert_allclose(warped[core, 1], 3.0 * p[core], atol=1e-12)


@pytest.mark.parametrize("scale", [0.8, 1.25])
def test_known_time_scaling(scale):
    # Source = reference time-scaled about frame 0: q(s t) = p(t) (uneven hand speed).
    n = 240
    t = np.arange(n)
    p = gaussian(t, 100, 10)
    q = gaussian(t / scale, 100, 10)
    pi, pj, _ = dtw_path(p, q)
    warped, _, pos = warp_to_reference(pi, pj, q, n)
    peak = int(np.argmax(p))
    assert abs(pos[peak] - scale * peak) <= 1.0
    assert abs(int(np.argmax(warped)) - peak) <= 1
    # Where the signal matters the warp follows w(t) = s t, except that the match-only rule
    # keeps slope 1 over the peak (q > tau max q: about +-1.18 sigma s frames around it), where
    # the drift grows to about |1 - s| * 1.18 * 10 * max(s, 1) frames (2.4 / 3.7).
    core = p > 0.1
    drift = abs(1 - scale) * 1.1774 * 10 * max(scale, 1.0) + 0.5
    assert np.max(np.abs(pos[core] - scale * t[core])) <= drift
    # Without the match-only rule the whole peak is rescaled and so matches better.
    pi2, pj2, _ = dtw_path(p, q, tau=None)
    warped2, _, _ = warp_to_reference(pi2, pj2, q, n)
    assert np.max(np.abs(warped2 - p)[core]) <= 0.2


def test_match_only_rule_forbids_non_diagonal_steps():
    # A wide source peak against a narrow reference peak: unconstrained DTW squeezes the
    # source's peak with non-diagonal steps; above tau * max(q) only diagonal steps may enter.
    t = np.arange(150)
    p = gaussian(t, 70, 4)
    q = 0.8 * gaussian(t, 75, 12)
    tau = 0.5
    high = q > tau * q.max()
    pi, pj, _ = dtw_path(p, q, tau=tau)
    entering = high[pj[1:]]
    di, dj = np.diff(pi), np.diff(pj)
    assert np.any(entering)
    assert np.all((di[entering] == 1) & (dj[entering] == 1))
    pi0, pj0, _ = dtw_path(p, q, tau=None)
    entering0 = high[pj0[1:]]
    d0 = (np.diff(pi0) == 1) & (np.diff(pj0) == 1)
    assert not np.all(d0[entering0]), "test is vacuous: unconstrained path already diagonal"
    # tau = 0: every cell with q > 0 is match-only.
    pi1, pj1, _ = dtw_path(p, q + 0.1, tau=0.0)
    np.testing.assert_array_equal(np.diff(pi1), 1)
    np.testing.assert_array_equal(np.diff(pj1), 1)


def test_no_admissible_path_raises():
    # A constant source is above tau * max everywhere: only diagonal steps, impossible if n != m.
    with pytest.raises(InputError, match="match-only"):
        dtw_path(np.linspace(0, 1, 10), np.ones(12))


def test_sustained_runs_cost_more():
    # Counter semantics: a run of k insertions costs lam * (1 + 2 + ... + k) on top of the
    # squared cube differences; with zero signals only the penalty remains.
    n, m = 7, 4  # 3 insertions are unavoidable
    lam = 0.1
    _, _, cost = dtw_path(np.zeros(n), np.zeros(m), lam=lam, tau=None)
    # Three separate runs of one insertion beat one run of three: 3 * lam, not 6 * lam.
    assert cost == pytest.approx(3 * lam)
    pi, pj, _ = dtw_path(np.zeros(n), np.zeros(m), lam=lam, tau=None)
    di = np.diff(pi)
    dj = np.diff(pj)
    ins = (di == 1) & (dj == 0)
    assert ins.sum() == 3 and not np.any(ins[1:] & ins[:-1])


def test_band_none_equals_wide_band():
    rng = np.random.default_rng(3)
    t = np.arange(120)
    p = gaussian(t, 60, 8) + 0.05 * rng.random(120)
    q = gaussian(t[:110], 52, 9) + 0.05 * rng.random(110)
    full = dtw_path(p, q)
    for band in (120, 500):
        banded = dtw_path(p, q, band=band)
        np.testing.assert_array_equal(banded[0], full[0])
        np.testing.assert_array_equal(banded[1], full[1])
        assert banded[2] == full[2]
    # A band that contains the optimal path changes nothing either.
    width = int(np.max(np.abs(full[0] - full[1])))
    banded = dtw_path(p, q, band=width)
    np.testing.assert_array_equal(banded[1], full[1])
    # A narrow band confines the path.
    pi, pj, _ = dtw_path(p, q, band=2)
    assert np.max(np.abs(pi - pj)) <= max(2, 120 - 110)


def test_default_lambda_is_one_percent_of_reference_mean():
    p = gaussian(np.arange(50), 25, 5)
    assert default_lambda(p) == pytest.approx(0.01 * p.mean())
    q = gaussian(np.arange(50), 28, 5)
    assert dtw_path(p, q) == _same_as(dtw_path(p, q, lam=0.01 * p.mean()))


def _same_as(result):
    class _Eq:
        def __eq__(self, other):
            return (
                np.array_equal(other[0], result[0])
                and np.array_equal(other[1], result[1])
                and other[2] == result[2]
            )

    return _Eq()


# --- warp application (Eq. 10), by hand --------------------------------------------------------


def test_warp_by_hand():
    # path (0,0) (1,0) (2,1) (2,2) (3,3): source 0 repeated for t = 0, 1; sources 1, 2 averaged
    # for t = 2.
    pi = [0, 1, 2, 2, 3]
    pj = [0, 0, 1, 2, 3]
    x = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])
    flags = np.array([False, False, True, False])
    w, wf, pos = warp_to_reference(pi, pj, x, 4, flags=flags)
    np.testing.assert_array_equal(w, [[1, 10], [1, 10], [2.5, 25], [4, 40]])
    np.testing.assert_array_equal(wf, [False, False, True, False])
    np.testing.assert_array_equal(pos, [0, 0, 1.5, 3])
    w1, wf1, _ = warp_to_reference(pi, pj, x[:, 0], 4)
    np.testing.assert_array_equal(w1, [1, 1, 2.5, 4])
    assert not wf1.any()


def test_warp_flag_travels_when_repeated():
    pi = [0, 1, 2]
    pj = [0, 0, 0]
    w, wf, pos = warp_to_reference(pi, pj, np.array([7.0]), 3, flags=np.array([True]))
    np.testing.assert_array_equal(w, [7, 7, 7])
    np.testing.assert_array_equal(wf, [True, True, True])
    np.testing.assert_array_equal(pos, [0, 0, 0])


# --- batch --------------------------------------------------------------------------------------


def _loop(p, q, x, f, **kw):
    n = p.shape[0]
    out = []
    for k in range(q.shape[0]):
        try:
            pi, pj, c = dtw_path(p, q[k], **kw)
            rel = False
        except InputError:
            pi, pj, c = dtw_path(p, q[k], **{**kw, "tau": None})
            rel = True
        w, wf, pos = warp_to_reference(pi, pj, x[k], n, flags=f[k])
        out.append((w, wf, pos, c, rel))
    return out


@pytest.mark.parametrize(
    ("n", "m", "band"), [(37, 41, None), (30, 30, 4), (25, 19, None), (1, 6, None), (5, 1, 0)]
)
def test_batch_equals_per_pixel_loop(n, m, band):
    rng = np.random.default_rng(n * m)
    P = 150  # one share: 2 lock-step groups of 75 pixels in 80 lanes; two shares: 1 each
    t = np.arange(m)
    shifts = rng.integers(-5, 6, P)
    q = gaussian(t[None, :], m / 2 + shifts[:, None], 3) + 0.1 * rng.random((P, m))
    q[5] = 1.0  # constant source: no path obeys tau when n != m -> relaxed
    p = gaussian(np.arange(n), n / 2, 3)
    x = rng.random((P, m, 3)).astype(np.float32)
    f = rng.random((P, m)) < 0.1
    res = align_batch(p, q, x, flags=f, band=band)
    assert res.warped.shape == (P, n, 3) and res.warped.dtype == np.float32
    assert res.flags.shape == (P, n) and res.positions.shape == (P, n)
    for k, (w, wf, pos, c, rel) in enumerate(_loop(p, q, x, f, band=band)):
        np.testing.assert_array_equal(res.warped[k], w.astype(np.float32))
        np.testing.assert_array_equal(res.flags[k], wf)
        np.testing.assert_array_equal(res.positions[k], pos.astype(np.float32))
        assert res.cost[k] == c
        assert res.relaxed[k] == rel
    assert res.relaxed[5] == (n != m)


def test_batch_two_dimensional_calibrated_and_float32_sources():
    rng = np.random.default_rng(7)
    p = gaussian(np.arange(40), 20, 4)
    q = gaussian(np.arange(40)[None, :], 20 + rng.integers(-4, 5, (9, 1)), 4)
    x = rng.random((9, 40))
    res64 = align_batch(p, q, x)
    res32 = align_batch(p, q.astype(np.float32), x)
    assert res64.warped.shape == (9, 40)
    assert not res64.flags.any()
    for k in range(9):
        pi, pj, _ = dtw_path(p, q[k])
        w, _, _ = warp_to_reference(pi, pj, x[k], 40)
        np.testing.assert_array_equal(res64.warped[k], w.astype(np.float32))
        pi32, pj32, _ = dtw_path(p, q[k].astype(np.float32))
        np.testing.assert_array_equal(
            res32.positions[k], warp_to_reference(pi32, pj32, x[k], 40)[2]
        )


def test_batch_recovers_shifts():
    n = 160
    t = np.arange(n)
    shifts = np.array([-8, -3, 0, 4, 11])
    p = gaussian(t, 80, 5)
    q = gaussian(t[None, :], 80 + shifts[:, None], 5)
    res = align_batch(p, q, 2.0 * q)
    np.testing.assert_array_equal(res.positions[:, 80] - 80, shifts)
    expected = np.broadcast_to(2.0 * p[70:91], (5, 21))
    np.testing.assert_allclose(res.warped[:, 70:91], expected, rtol=1e-6)


# --- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("reference", "source", "kw", "error", "match"),
    [
        ([0.1, np.nan, 0.3], [0.1, 0.2], {}, InputError, "non-finite"),
        ([0.1, 0.2], [0.1, np.inf], {}, InputError, "non-finite"),
        ([], [0.1, 0.2], {}, InputError, "empty"),
        ([0.1, 0.2], [], {}, InputError, "empty"),
        ([[0.1, 0.2]], [0.1, 0.2], {}, ShapeError, r"\(n,\)"),
        ([0.1, 0.2], np.zeros((2, 2)), {}, ShapeError, r"\(m,\)"),
        (["a", "b"], [0.1, 0.2], {}, InputError, "real-valued"),
        ([0.1, 0.2], [0.1, 0.2], {"lam": -1.0}, InputError, "lam"),
        ([0.1, 0.2], [0.1, 0.2], {"lam": np.nan}, InputError, "lam"),
        ([0.1, 0.2], [0.1, 0.2], {"tau": -0.1}, InputError, "tau"),
        ([0.1, 0.2], [0.1, 0.2], {"tau": np.nan}, InputError, "tau"),
        ([0.1, 0.2], [0.1, 0.2], {"lam": "big"}, InputError, "lam"),
        ([0.1, 0.2], [0.1, 0.2], {"tau": "half"}, InputError, "tau"),
        ([0.1, 0.2], [0.1, 0.2], {"band": -1}, InputError, "band"),
        ([0.1, 0.2], [0.1, 0.2], {"band": 2.5}, InputError, "band"),
    ],
)
def test_dtw_path_bad_input(reference, source, kw, error, match):
    with pytest.raises(error, match=match):
        dtw_path(reference, source, **kw)


def test_warp_bad_input():
    x = np.arange(4.0)
    with pytest.raises(InputError, match="from"):
        warp_to_reference([0, 1], [0, 2], x, 3)
    with pytest.raises(InputError, match="steps"):
        warp_to_reference([0, 2, 2], [0, 1, 3], x, 3)
    with pytest.raises(InputError, match="steps"):
        warp_to_reference([0, 0, 1], [0, 0, 3], x[:1].repeat(4), 2)
    with pytest.raises(ShapeError, match="path_src"):
        warp_to_reference([0, 1], [0, 1, 3], x, 2)
    with pytest.raises(InputError, match="integer"):
        warp_to_reference([0.0, 1.0], [0, 3], x, 2)
    with pytest.raises(InputError, match="non-finite"):
        warp_to_reference([0, 1, 1, 1], [0, 1, 2, 3], [1.0, np.nan, 2.0, 3.0], 2)
    with pytest.raises(InputError, match="boolean"):
        warp_to_reference([0, 1, 1, 1], [0, 1, 2, 3], x, 2, flags=[0, 1, 0, 0])
    with pytest.raises(ShapeError, match="flags"):
        warp_to_reference([0, 1, 1, 1], [0, 1, 2, 3], x, 2, flags=np.zeros(3, bool))
    with pytest.raises(InputError, match="n "):
        warp_to_reference([0, 1], [0, 1], x[:2], 0)


def test_batch_bad_input():
    p = np.linspace(0, 1, 5)
    q = np.tile(np.linspace(0, 1, 6), (3, 1))
    x = np.ones((3, 6, 3))
    with pytest.raises(ShapeError, match="calibrated"):
        align_batch(p, q, np.ones((3, 5, 3)))
    with pytest.raises(ShapeError, match="sources"):
        align_batch(p, q[0], x)
    with pytest.raises(ShapeError, match="flags"):
        align_batch(p, q, x, flags=np.zeros((3, 5), bool))
    bad = x.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(InputError, match="calibrated"):
        align_batch(p, q, bad)
    badq = q.copy()
    badq[2, 3] = np.nan
    with pytest.raises(InputError, match="sources"):
        align_batch(p, badq, x)
    with pytest.raises(InputError, match="empty"):
        align_batch(p, np.zeros((0, 6)), np.zeros((0, 6, 3)))


@settings(max_examples=60, deadline=None)
@given(
    size=st.integers(1, 200_000),
    bad=st.lists(
        st.tuples(
            st.floats(0.0, 1.0, exclude_max=True), st.sampled_from([np.nan, np.inf, -np.inf])
        ),
        max_size=6,
    ),
    double=st.booleans(),
)
def test_count_nonfinite_counts_what_isfinite_rejects(size, bad, double):
    """The parallel finiteness check of the inputs (blocks of 2^16 values) against
    ``np.isfinite``, with NaN and infinities anywhere, in float32 and float64; huge finite
    values (whose float64 sum would overflow) are not counted."""
    from pocketrefl.align import _kernels

    x = np.random.default_rng(size).normal(size=size).astype(np.float64 if double else np.float32)
    x[::97] = np.finfo(x.dtype).max
    for at, v in bad:
        x[int(at * size)] = v
    assert _kernels.count_nonfinite(x) == np.count_nonzero(~np.isfinite(x))


@pytest.mark.parametrize("P", [1, 9, 81, 150, 161])
def test_batch_results_do_not_depend_on_shares_or_groups(P):
    """align_batch_kernel splits P pixels into ``nchunks`` equal shares and each share into
    equal lock-step groups of at most LANES_MAX lanes, rounded up to a multiple of LANE_ROUND
    with dummy lanes: every split gives the same results, bit for bit (each lane's DP is its
    own), and they equal the serial twin's."""
    from pocketrefl.align import _kernels
    from pocketrefl.align.dtw import _batch_inputs, _batch_outputs, _cubed, _options

    rng = np.random.default_rng(P)
    n = m = 60
    t = np.arange(m)
    q = gaussian(t[None, :], m / 2 + rng.integers(-6, 7, P)[:, None], 4) + 0.05 * rng.random((P, m))
    p_ = gaussian(np.arange(n), n / 2, 4)
    x = rng.random((P, m, 3)).astype(np.float32)
    f = rng.random((P, m)) < 0.1
    pp, qq, xx, ff, _ = _batch_inputs(p_, q, x, f)
    lam, use_tau, tau, _ = _options(pp, m, None, 0.5, None)
    p3 = _cubed(pp)
    runs = []
    for nchunks in (1, 2, 3, 7):
        out = _batch_outputs(P, n, 3)
        _kernels.align_batch_kernel(p3, qq, use_tau, tau, lam, m, xx, ff, *out, min(nchunks, P))
        runs.append(out)
    serial = _batch_outputs(P, n, 3)
    _kernels.align_batch_serial(p3, qq, use_tau, tau, lam, m, xx, ff, *serial)
    runs.append(serial)
    for out in runs[1:]:
        for a, b in zip(runs[0], out, strict=True):
            assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("P", [1, 7, 20])
def test_batch_progress_reports_every_pixel_and_changes_nothing(P, monkeypatch):
    """With ``progress`` the CPU path runs the kernel over chunks of CHUNK pixels (3 here) and
    reports each; the results equal one call over all pixels, bit for bit."""
    from pocketrefl.align import dtw

    rng = np.random.default_rng(P)
    n = m = 40
    q = gaussian(np.arange(m)[None, :], m / 2 + rng.integers(-5, 6, P)[:, None], 3)
    x = rng.random((P, m, 3)).astype(np.float32)
    f = rng.random((P, m)) < 0.1
    ref = gaussian(np.arange(n), n / 2, 3)
    whole = dtw.align_batch(ref, q, x, flags=f)
    monkeypatch.setattr(dtw, "CHUNK", 3)
    done: list[int] = []
    chunked = dtw.align_batch(ref, q, x, flags=f, progress=done.append)
    assert done == [min(3, P - a) for a in range(0, P, 3)]
    for field in ("warped", "flags", "positions", "cost", "relaxed"):
        assert getattr(whole, field).tobytes() == getattr(chunked, field).tobytes(), field
