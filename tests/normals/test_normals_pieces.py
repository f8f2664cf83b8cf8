"""Each piece of normal recovery (method.md §7) against a closed form or a slow reference."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline

from pocketrefl._shared.errors import InputError
from pocketrefl.normals import _kernels as K
from pocketrefl.normals.geometry import cap_grid, cap_normals, max_tilt_deg
from pocketrefl.normals.lowfreq import (
    bspline_basis,
    fit_bspline_surface,
    remove_low_frequency,
    rotate_to_z,
)
from pocketrefl.normals.recover import (
    best_match,
    blend_normals,
    blend_weight,
    peak_ratios,
    specular_ratio,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "naive"))
from dtw_naive import dtw_naive  # noqa: E402


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- cap geometry -----------------------------------------------------------------------------


def test_cap_normals_closed_form():
    # n = (dx, dy, sqrt(R^2 - r^2)) / R: +z at the centre, tilt asin(r_b / R) at the rim
    c = np.array([10.0, 20.0])
    n = cap_normals(c, 10.0, 20.0, [[10, 20], [20, 20], [10, 10], [25, 20]])
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(n[1], [0.5, 0, math.sqrt(0.75)], atol=1e-15)
    np.testing.assert_allclose(n[2], [0, -0.5, math.sqrt(0.75)], atol=1e-15)
    assert np.isnan(n[3]).all()  # outside the base disc
    assert max_tilt_deg(10.0, 20.0) == pytest.approx(30.0)
    with pytest.raises(InputError):
        cap_normals(c, 30.0, 20.0, [[0, 0]])


def test_cap_grid_inside_disc():
    g = cap_grid([5.0, 5.0], 4.0, 0.5)
    r = np.hypot(g[:, 0] - 5, g[:, 1] - 5)
    assert r.max() <= 0.9 * 4.0 + 1e-12 and len(g) > 150
    n = cap_normals([5.0, 5.0], 4.0, 8.0, g)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-14)


# --- Eq. 17 -----------------------------------------------------------------------------------


def _lambert_sequences(normals, lights):
    """Irradiance of unit normals under distant unit lights: max(0, n . l(t)), (N, T)."""
    return np.maximum(normals @ lights.T, 0.0)


def test_eq17_exact_on_a_lambertian_cap():
    rng = np.random.default_rng(1)
    cap = cap_normals([0, 0], 10.0, 20.0, cap_grid([0, 0], 10.0, 1.0))
    t = np.linspace(0, 1, 120)
    # two sweeps: the light moves along y, then along x (method.md §7)
    ly = _unit(np.stack([0.1 + 0 * t, -1.2 + 1.6 * t, np.ones_like(t)], 1))
    lx = _unit(np.stack([-0.8 + 1.6 * t, -0.6 + 0 * t, np.ones_like(t)], 1))
    L = _lambert_sequences(cap, np.concatenate([ly, lx]))
    pick = rng.choice(len(cap), 40, replace=False)
    albedo = rng.uniform(0.05, 0.9, (40, 1))
    idx, val = best_match(albedo * L[pick], L)
    np.testing.assert_array_equal(idx[:, 0], pick)  # the exact normal (albedo cancels)
    np.testing.assert_allclose(val[:, 0], 1.0, atol=1e-5)
    top, _ = best_match(L[pick], L, top=3)
    np.testing.assert_array_equal(top[:, 0], pick)
    assert (top[:, 1] != pick).all()


@given(st.floats(0.01, 100.0), st.integers(0, 10**6))
def test_eq17_ignores_scale(scale, seed):
    rng = np.random.default_rng(seed)
    refs = rng.uniform(0, 1, (30, 50))
    r = rng.uniform(0, 1, (5, 50))
    a, _ = best_match(r, refs)
    b, _ = best_match(scale * r, refs)
    # the slow reference: argmax of the normalized inner product, row by row
    ref = [np.argmax([x @ y / np.linalg.norm(x) / np.linalg.norm(y) for y in refs]) for x in r]
    np.testing.assert_array_equal(a[:, 0], ref)
    np.testing.assert_array_equal(b[:, 0], ref)


# --- diffuse / specular test and Eq. 19 -------------------------------------------------------


def test_specular_ratio_of_lambertian_is_one_and_peaks_show():
    t = np.linspace(0, 1, 300)
    L = 0.2 + np.sin(np.pi * t) * 0.8
    drift = 1.0 + 0.3 * t - 0.2 * t**2  # locality: a slow drift of r / L
    r = np.stack(
        [0.4 * L * drift, 0.4 * L * drift * (1 + 0.25 * np.exp(-(((t - 0.6) / 0.01) ** 2)))]
    )
    ratio = specular_ratio(r, np.stack([L, L]))
    assert ratio[0] == pytest.approx(1.0, abs=1e-9)
    assert ratio[1] == pytest.approx(1.25, rel=0.02)  # the peak over the trend
    pr = peak_ratios(r, np.stack([L, L]), [(0, 150), (150, 300)])
    assert pr[1, 1] > 1.2 and pr[1, 0] == pytest.approx(1.0, abs=1e-9)


def test_sigmoid_blend_limits():
    # h = 1 / (1 + exp(-100 (ratio - 1.1))) (Eq. 19): 1/2 at 1.1, -> 0 below 1.05, -> 1 above 1.15
    assert blend_weight(1.1) == pytest.approx(0.5, abs=1e-15)
    for x in (0.9, 1.0, 1.05, 1.12, 1.15, 1.3):
        assert blend_weight(x) == pytest.approx(1 / (1 + math.exp(-100 * (x - 1.1))), rel=1e-12)
    assert blend_weight(1.0) < 1e-4 and blend_weight(1.2) > 1 - 1e-4
    assert np.isfinite(blend_weight(np.array([-1e6, 1e6]))).all()
    nd = _unit(np.array([[0.2, 0, 1.0], [0.2, 0, 1.0], [0.2, 0, 1.0]]))
    ns = _unit(np.array([[-0.2, 0, 1.0], [-0.2, 0, 1.0], [np.nan, np.nan, np.nan]]))
    n = blend_normals(nd, ns, np.array([1.0, 1.3, 1.3]))
    np.testing.assert_allclose(n[0], nd[0], atol=1e-4)
    np.testing.assert_allclose(n[1], ns[1], atol=1e-4)
    np.testing.assert_allclose(n[2], nd[2], atol=1e-15)  # no n_s: n_d
    mid = blend_normals(nd[:1], ns[:1], np.array([1.1]))
    np.testing.assert_allclose(mid[0], [0, 0, 1], atol=1e-15)


# --- low-frequency removal ---------------------------------------------------------------------


@pytest.mark.parametrize("spans", [1, 2, 5])
def test_bspline_basis_matches_scipy(spans):
    u = np.linspace(0, 1, 57)
    t = np.concatenate([[0, 0], np.linspace(0, 1, spans + 1), [1, 1]])
    nb = spans + 2
    ref = np.stack([BSpline(t, np.eye(nb)[i], 2, extrapolate=False)(u) for i in range(nb)], 1)
    ref[-1] = np.eye(nb)[-1]  # scipy leaves u = 1 (the closed end) to the last basis: 1
    np.testing.assert_allclose(bspline_basis(u, spans), np.nan_to_num(ref), atol=1e-12)


def test_low_frequency_removal_of_a_known_tilt():
    ry, rx = 24, 32
    y, x = np.mgrid[0:ry, 0:rx]
    X, Y = (x + 0.5) / rx, (y + 0.5) / ry
    # a smooth tilt field whose x and y components are quadratic: reproduced by the fit
    bx = 0.10 + 0.05 * X - 0.08 * Y + 0.04 * X * Y
    by = -0.06 + 0.07 * X**2 - 0.03 * Y
    nb = np.stack([bx, by, np.sqrt(1 - bx**2 - by**2)], -1)
    out, fit = remove_low_frequency(nb, spans=2)
    np.testing.assert_allclose(fit, nb, atol=1e-12)
    np.testing.assert_allclose(out, np.broadcast_to([0, 0, 1.0], out.shape), atol=1e-12)
    f = fit_bspline_surface(bx, spans=3)
    np.testing.assert_allclose(f, bx, atol=1e-12)


@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.integers(0, 10**6))
def test_rotate_to_z_is_the_minimal_rotation(a, b, seed):
    nb = _unit(np.array([a, b, 1.0]))
    v = _unit(np.random.default_rng(seed).normal(size=(6, 3)))
    out = rotate_to_z(v, np.broadcast_to(nb, v.shape))
    np.testing.assert_allclose(rotate_to_z(nb, nb), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(out @ out.T, v @ v.T, atol=1e-12)  # a rotation: angles kept
    axis = np.cross(nb, [0, 0, 1.0])
    if np.linalg.norm(axis) > 1e-9:  # the axis nb x z is left where it is
        axis /= np.linalg.norm(axis)
        np.testing.assert_allclose(rotate_to_z(axis, nb), axis, atol=1e-12)


# --- Eq. 18: temporal distortion ---------------------------------------------------------------


def _scratch(n, m):
    return (
        np.empty(m),
        np.empty(m, np.int64),
        np.empty(n * m, np.uint8),
        np.empty(n + m, np.int64),
        np.empty(n + m, np.int64),
        np.empty(m),
        np.empty(m, np.uint8),
        np.empty(n),
    )


def naive_distortion(p, q, tau=0.5):
    """Eq. 18 from the slow DTW: mean (w(t) - t)^2 over the reference's peak (p >= 0.5)."""
    lam = 0.01 * float(np.mean(p))
    pi, pj, cost = dtw_naive(p, q, lam, tau)
    if not math.isfinite(cost):
        pi, pj, cost = dtw_naive(p, q, lam, None)
    w = {}
    for i, j in zip(pi, pj, strict=True):
        w.setdefault(i, []).append(j)
    d = [(np.mean(w[t]) - t) ** 2 for t in range(len(p)) if p[t] >= 0.5]
    return float(np.mean(d)) if d else 0.0


@settings(max_examples=30)
@given(st.integers(0, 10**6), st.integers(8, 30))
def test_distortion_kernel_matches_naive(seed, n):
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    c = rng.uniform(0.3, 0.7) * n
    p = np.exp(-(((t - c) / rng.uniform(1, 4)) ** 2)) + 0.05 * rng.uniform(size=n)
    q = np.exp(-(((t - c - rng.uniform(-4, 4)) / rng.uniform(1, 4)) ** 2))
    q += 0.05 * rng.uniform(size=n)
    p = (p - p.min()) / (p.max() - p.min())
    q = (q - q.min()) / (q.max() - q.min())
    E, ins, pred, pi, pj, q3, mo, p3 = _scratch(n, n)
    d = K.warp_distortion(p, q, 0.5, E, ins, pred, pi, pj, q3, mo, p3)
    assert d == pytest.approx(naive_distortion(p, q), rel=1e-12, abs=1e-12)


def test_distortion_of_a_shift_is_its_square():
    n = 80
    t = np.arange(n, dtype=float)
    g = lambda c: np.exp(-(((t - c) / 6.0) ** 2))  # noqa: E731
    E, ins, pred, pi, pj, q3, mo, p3 = _scratch(n, n)
    assert K.warp_distortion(g(40), g(40), 0.5, E, ins, pred, pi, pj, q3, mo, p3) == 0.0
    for s in (2, 5):  # the source's peak s frames late: w(t) - t = s about the peak
        d = K.warp_distortion(g(40), g(40 + s), 0.5, E, ins, pred, pi, pj, q3, mo, p3)
        assert d == pytest.approx(s * s, rel=0.1)


def test_candidate_distortions_match_a_loop():
    rng = np.random.default_rng(3)
    T, M, P = 120, 12, 5
    t = np.arange(T)
    peaks_s = rng.integers(20, 100, (M, 2))
    S = (
        np.stack(
            [np.exp(-(((t - a) / 5.0) ** 2)) + np.exp(-(((t - b) / 5.0) ** 2)) for a, b in peaks_s]
        )
        + 0.01
    )
    q = S[rng.integers(0, M, P)] + 0.02 * rng.uniform(size=(P, T))
    ranges = [(0, 60), (60, 120)]
    pq = np.stack([a + np.argmax(q[:, a:b], 1) for a, b in ranges], 1)
    ps = np.stack([a + np.argmax(S[:, a:b], 1) for a, b in ranges], 1)
    nwin = np.array([20, 10])
    dec = np.array([1, 2])
    ws = np.stack([np.clip(pq[:, k] - 10, a, b - 20) for k, (a, b) in enumerate(ranges)], 1)
    act = np.ones((P, 2), np.uint8)
    act[0, 1] = 0
    cand = rng.integers(0, M, (P, 6))
    cand[1, 2] = -1
    out = np.empty(cand.shape)
    K.candidate_distortions(q, S, ws, nwin, dec, act, pq, ps, cand, 0.5, out)
    for p in range(P):
        for c in range(6):
            i = cand[p, c]
            if i < 0:
                assert out[p, c] == np.inf
                continue
            tot = 0.0
            for k in range(2):
                if not act[p, k]:
                    continue
                a, n, d = ws[p, k], nwin[k], dec[k]
                if not (a <= ps[i, k] < a + n * d):
                    tot += float(ps[i, k] - pq[p, k]) ** 2
                    continue
                qw = q[p, a : a + n * d].reshape(n, d).mean(1)
                pw = S[i, a : a + n * d].reshape(n, d).mean(1)
                qw = (qw - qw.min()) / (qw.max() - qw.min())
                pw = (pw - pw.min()) / (pw.max() - pw.min())
                tot += naive_distortion(pw, qw) * d * d
            assert out[p, c] == pytest.approx(tot, rel=1e-9, abs=1e-9)
