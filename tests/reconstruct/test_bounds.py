"""Clipped samples as lower bounds on the fit (``solve_pixels(..., clipped="bound")``).

The reference is a generic convex solver (L-BFGS-B on the same objective, tests/naive); the
kernel's active-set iteration must reach its optimum, keep the paper's result where nothing is
flagged, and recover a clipped highlight better than dropping its samples.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.reconstruct import _kernels
from pocketrefl.reconstruct.neighbourhoods import candidate_neighbourhoods
from pocketrefl.reconstruct.solve import bounded_components, solve_pixels, solve_pixels_local

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "naive"))
sys.path.insert(0, os.path.dirname(__file__))
from nnls_naive import bounded_scores_naive  # noqa: E402
from test_solve import FIELDS, compact_lobes, synthesize  # noqa: E402

T, J, K = 400, 14, 5
# the kernel's constants, which the generic solver is handed
KERNEL = {"overshoot": _kernels.BOUND_OVERSHOOT, "near": _kernels.CLIP_NEAR}


@pytest.fixture(scope="module")
def chart():
    B = compact_lobes(J, T)
    a = np.full(T, 1.0 / 0.8)
    nb = candidate_neighbourhoods(B, k=K, samples=3000)
    return a, B, nb


def clip(R, level):
    """Clip each pixel's samples at ``level`` (P,): flagged where a channel exceeds it; the
    recorded values are the clipped ones (a channel under the level keeps its own)."""
    sat = (R > level[:, None, None]).any(axis=2)
    return np.minimum(R, level[:, None, None]), sat


def noisy_clipped(chart, P, seed, frac=0.5, noise=0.01):
    a, B, nb = chart
    rng = np.random.default_rng(seed)
    R, truth = synthesize(a, B, nb, P, rng)
    R = R + noise * rng.standard_normal(R.shape) * R.max(axis=(1, 2), keepdims=True)
    # clip at a fraction of the way from the diffuse plateau to the peak (of the brightest
    # channel): the highlight's top is lost over a run of frames, the plateau stays valid
    top = R.max(axis=2)
    level = top.min(axis=1) + frac * (top.max(axis=1) - top.min(axis=1))
    Rc, sat = clip(R, level)
    return Rc, sat, truth


def test_bounded_fit_reaches_the_convex_optimum(chart):
    a, B, nb = chart
    R, sat, _ = noisy_clipped(chart, 12, seed=3)
    assert 5 < sat.sum(axis=1).min() and sat.sum(axis=1).max() < T / 2  # clipped runs
    res = solve_pixels(a, B, R, R_sat=sat, neighbourhoods=nb, clipped="bound")
    drop = solve_pixels(a, B, R, R_sat=sat, neighbourhoods=nb)
    for p in range(R.shape[0]):
        scores, _, (d0, s0), objective = bounded_scores_naive(
            a, B, R[p], nb, r_sat=sat[p], **KERNEL
        )
        nv = T - res.n_dropped[p]
        got = res.residual_rms[p] ** 2 * 3  # objective / nv
        # the active set is exact, L-BFGS-B approximate: never worse than it, and close
        assert got <= scores.min() * (1 + 1e-6) + 1e-14, (p, got, scores.min())
        assert got >= scores.min() * (1 - 1e-4), (p, got, scores.min())
        # the reported objective is that of the reported solution (the minimiser need not be
        # unique: a lobe seen only in clipped frames may grow freely above its bounds)
        f = int(res.neighbourhood[p])
        u = np.r_[res.u0[p], res.weights[p]]
        np.testing.assert_allclose(objective(f, u), got, rtol=1e-7)
        np.testing.assert_allclose(res.diffuse_colour[p], d0, rtol=1e-12)
        np.testing.assert_allclose(res.specular_colour[p], s0, rtol=1e-12)
        assert nv == T - sat[p].sum()
        # the bounds only add to the objective of the same data
        assert got >= drop.residual_rms[p] ** 2 * 3 * (1 - 1e-9)


def test_bounds_skip_the_frames_a_reference_saturates(chart):
    a, B, nb = chart
    R, sat, _ = noisy_clipped(chart, 6, seed=4)
    B_sat = np.zeros(B.shape, bool)
    B_sat[nb[0][0], 180:220] = True  # one reference unknown there (S_F of the sets holding it)
    B_sat[nb[1][1], 150:160] = True
    res = solve_pixels(a, B, R, B_sat=B_sat, R_sat=sat, neighbourhoods=nb, clipped="bound")
    for p in range(R.shape[0]):
        scores, _, _, _ = bounded_scores_naive(a, B, R[p], nb, B_sat=B_sat, r_sat=sat[p], **KERNEL)
        got = res.residual_rms[p] ** 2 * 3
        assert scores.min() * (1 - 1e-4) <= got <= scores.min() * (1 + 1e-6) + 1e-14


def test_exact_clipped_pixels_are_recovered(chart):
    """Noise-free model pixels, clipped: the truth meets every bound, so it is the optimum up
    to the overshoot term (weight ``BOUND_OVERSHOOT`` above the bounds), which moves it a little."""
    a, B, nb = chart
    rng = np.random.default_rng(5)
    R, truth = synthesize(a, B, nb, 20, rng)
    top = R.max(axis=2)
    Rc, sat = clip(R, top.min(axis=1) + 0.6 * (top.max(axis=1) - top.min(axis=1)))
    assert sat.any(axis=1).all() and not sat.all(axis=1).any()
    res = solve_pixels(a, B, Rc, R_sat=sat, neighbourhoods=nb, clipped="bound")
    np.testing.assert_allclose(res.diffuse, truth["d"], rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(res.specular, truth["s"], rtol=2e-3, atol=1e-6)
    assert np.all(res.residual_relative < 5e-3)


def test_nothing_flagged_or_no_bound_is_the_paper(chart):
    """Without flagged components, or flagged ones that carry no bound (0 or NaN: invalid
    frames), the result is the paper's bit for bit."""
    a, B, nb = chart
    rng = np.random.default_rng(6)
    R, _ = synthesize(a, B, nb, 16, rng)
    for R_sat, R_in in (
        (None, R),
        (np.zeros(R.shape[:2], bool), R),
    ):
        drop = solve_pixels(a, B, R_in, R_sat=R_sat, neighbourhoods=nb)
        bound = solve_pixels(a, B, R_in, R_sat=R_sat, neighbourhoods=nb, clipped="bound")
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(bound, name), getattr(drop, name), name)
    sat = np.zeros(R.shape[:2], bool)
    sat[:, 50:70] = True
    R2 = R.copy()
    R2[:, 50:60] = 0.0
    R2[:, 60:70] = np.nan
    drop = solve_pixels(a, B, R2, R_sat=sat, neighbourhoods=nb)
    bound = solve_pixels(a, B, R2, R_sat=sat, neighbourhoods=nb, clipped="bound")
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(bound, name), getattr(drop, name), name)


def test_pruning_stays_exact_with_bounds(chart):
    a, B, nb = chart
    R, sat, _ = noisy_clipped(chart, 24, seed=7)
    kw = dict(R_sat=sat, neighbourhoods=nb, clipped="bound")
    pruned = solve_pixels(a, B, R, **kw)
    full = solve_pixels(a, B, R, prune=False, **kw)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(pruned, name), getattr(full, name), name)


def test_local_solve_with_shared_responses_equals_the_chart_solve(chart):
    """The same bounded fit in ``solve_pixels_local`` (to rounding: its Gram matrices and
    projections come from batched products, ~1 ulp apart here with or without bounds)."""
    a, B, nb = chart
    R, sat, _ = noisy_clipped(chart, 8, seed=8)
    P = R.shape[0]
    shared = solve_pixels(a, B, R, R_sat=sat, neighbourhoods=nb, clipped="bound")
    local = solve_pixels_local(
        np.broadcast_to(a, (P, T)),
        np.broadcast_to(B, (P, J, T)),
        R,
        R_sat=sat,
        neighbourhoods=nb,
        clipped="bound",
    )
    np.testing.assert_array_equal(local.neighbourhood, shared.neighbourhood)
    for name in FIELDS:
        np.testing.assert_allclose(
            getattr(local, name), getattr(shared, name), rtol=1e-10, atol=1e-13, err_msg=name
        )


def sharp_highlights(chart, width, frac, P=40, seed=9):
    """Pixels with a highlight sharper than every reference (a Gaussian of sd T / width, as a
    polished metal's against the chart), its top clipped (``frac`` of the way from the
    diffuse plateau to the peak), 0.5 % noise; returns the clipped R, flags and the truth."""
    a, B, nb = chart
    rng = np.random.default_rng(seed)
    t = np.arange(T)
    centre = rng.uniform(0.45 * T, 0.55 * T, P)
    lobe = np.exp(-0.5 * ((t[None] - centre[:, None]) / (T / width)) ** 2) * (T / 20)
    d = rng.uniform(0.05, 0.3, (P, 3))
    s = rng.uniform(0.5, 1.0, (P, 3))
    true = d[:, None, :] * a[None, :, None] + s[:, None, :] * lobe[:, :, None]
    R = true + 0.005 * true.max() * rng.standard_normal(true.shape)
    top = R.max(axis=2)
    Rc, sat = clip(R, top.min(axis=1) + frac * (top.max(axis=1) - top.min(axis=1)))
    return Rc, sat, true


def model_error(chart, res, true):
    """Relative RMS of the fitted sequence against the true (unclipped) one, per pixel."""
    a, B, _ = chart
    w = res.dense_lobe_weights(J) @ B  # (P, T)
    m = res.diffuse[:, None, :] * a[None, :, None] + res.specular[:, None, :] * w[..., None]
    return np.sqrt(np.mean((m - true) ** 2, axis=(1, 2)) / np.mean(true**2, axis=(1, 2)))


@pytest.mark.parametrize("width, frac", [(80, 0.3), (40, 0.3), (25, 0.3), (40, 0.6)])
def test_bounds_recover_a_clipped_highlight_better(chart, width, frac):
    """The paper's fit of the tails alone falls short of a clipped peak; held at least at the
    clip level over the clipped run, the fit follows the true sequence closer. (25, 0.3): a
    long clipped run that the chart's peaked lobes can only cover by overshooting it, which
    the overshoot weight keeps in check (with 1e-6 for it these fits were 5x worse than the
    paper's.)"""
    a, B, nb = chart
    Rc, sat, true = sharp_highlights(chart, width, frac)
    assert sat.sum(axis=1).min() >= 3
    drop = model_error(chart, solve_pixels(a, B, Rc, R_sat=sat, neighbourhoods=nb), true)
    res = solve_pixels(a, B, Rc, R_sat=sat, neighbourhoods=nb, clipped="bound")
    bound = model_error(chart, res, true)
    assert np.mean(bound) < 0.9 * np.mean(drop), (np.mean(bound), np.mean(drop))
    assert np.mean(bound < drop) > 0.7
    assert bound.max() < 1.5 * drop.max()


@pytest.mark.parametrize("bad", ["bounds", "", None, True])
def test_unknown_clipped_mode_is_refused(chart, bad):
    a, B, nb = chart
    R = np.ones((2, T, 3))
    with pytest.raises(InputError) as e:
        solve_pixels(a, B, R, neighbourhoods=nb, clipped=bad)
    assert e.value.field == "clipped" and "drop" in str(e.value)
    with pytest.raises(InputError):
        solve_pixels_local(np.ones((2, T)), np.ones((2, J, T)), R, neighbourhoods=nb, clipped=bad)


def clipped_all_naive(R, sat, near=0.75):
    """Frames flagged in the pixel whose three channels are finite, the brightest > 0 and the
    others within ``near`` of it (the rule of ``_kernels.clipped_values``)."""
    n = np.zeros(R.shape[0], np.int64)
    for p in range(R.shape[0]):
        for t in range(R.shape[1]):
            x = R[p, t].astype(float)
            if sat[p, t] and np.all(np.isfinite(x)) and x.max() > 0 and x.min() >= near * x.max():
                n[p] += 1
    return n


def test_clipped_all_counts_the_frames_clipped_in_every_channel(chart):
    a, B, nb = chart
    R, sat, _ = noisy_clipped(chart, 10, seed=4)
    R = R.copy()
    # hand-made frames of pixel 0: white (counted), a dim blue channel (a measurement, not
    # counted), a NaN channel, an unflagged white frame, an invalid (all-zero) frame
    R[0, :5], sat[0, :5] = 0.0, False
    R[0, 0], sat[0, 0] = (2.0, 1.9, 1.6), True
    R[0, 1], sat[0, 1] = (2.0, 1.9, 0.5), True
    R[0, 2], sat[0, 2] = (2.0, np.nan, 1.9), True
    R[0, 3], sat[0, 3] = (2.0, 1.9, 1.6), False
    R[0, 4], sat[0, 4] = (0.0, 0.0, 0.0), True
    want = clipped_all_naive(R, sat)
    assert want.max() > 0 and want.min() < want.max()  # white runs of several lengths
    ref = clipped_all_naive(R[:1, :5], sat[:1, :5])
    assert ref[0] == 1  # only frame 0 of the hand-made ones
    for clipped in ("drop", "bound"):
        res = solve_pixels(a, B, R, R_sat=sat, neighbourhoods=nb, clipped=clipped)
        np.testing.assert_array_equal(res.n_clipped_all, want)
    P = R.shape[0]
    loc = solve_pixels_local(
        np.tile(a, (P, 1)), np.tile(B, (P, 1, 1)), R, R_sat=sat, neighbourhoods=nb
    )
    np.testing.assert_array_equal(loc.n_clipped_all, want)
    # nothing flagged, nothing counted
    none = solve_pixels(a, B, np.where(sat[..., None], 0.0, R), neighbourhoods=nb)
    assert not none.n_clipped_all.any()


def test_bounded_components_follow_the_documented_rule():
    """``bounded_components`` flags exactly the flagged components with a finite brightest
    channel > 0 (brute force below, per component); zero, negative, NaN and inf samples say
    nothing, and leading shapes are kept."""
    rng = np.random.default_rng(11)
    P, Tn = 7, 300
    R = rng.uniform(-0.2, 1.0, (P, Tn, 3))
    pick = rng.random((P, Tn, 3))
    R[pick < 0.05] = np.nan
    R[(pick >= 0.05) & (pick < 0.08)] = 0.0
    R[(pick >= 0.08) & (pick < 0.09)] = np.inf
    R[:, :10] = np.nan  # every channel NaN
    sat = rng.random((P, Tn)) < 0.5
    want = np.zeros((P, Tn), bool)
    for p in range(P):
        for t in range(Tn):
            finite = [v for v in R[p, t] if not np.isnan(v)]
            top = max(finite) if finite else np.nan
            want[p, t] = sat[p, t] and np.isfinite(top) and top > 0
    got = bounded_components(R.astype(np.float32), sat)
    np.testing.assert_array_equal(got, want)
    assert got.any() and (sat & ~got).any()
    np.testing.assert_array_equal(
        bounded_components(R.reshape(P, 1, Tn, 3), sat.reshape(P, 1, Tn)), want[:, None]
    )
