"""Per-pixel reconstruction (Eqs. 14-16 of Ren et al. 2011): round trips, saturation, naive."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl._shared.errors import ShapeError
from pocketrefl.reconstruct.neighbourhoods import candidate_neighbourhoods
from pocketrefl.reconstruct.solve import SolveResult, solve_pixels

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "naive"))
from nnls_naive import solve_pixels_naive  # noqa: E402

T, J, K = 400, 14, 5
FIELDS = [
    "u0",
    "neighbourhood",
    "members",
    "weights",
    "diffuse",
    "specular",
    "lobe_weights",
    "diffuse_colour",
    "specular_colour",
    "residual_rms",
    "residual_relative",
    "n_dropped",
]


def compact_lobes(J: int = J, T: int = T, seed: int = 0) -> np.ndarray:
    """Smooth lobes of compact support (zero over most of the sequence), distinct shapes.

    Compact support keeps >= 10 samples purely diffuse, so the colour estimate of Eq. 15 is exact
    for noise-free data.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(T)
    c = T / 2 + rng.uniform(-T / 12, T / 12, J)
    w = rng.uniform(T / 40, T / 4, J)
    p = rng.uniform(1.5, 4.0, J)
    x = (t[None] - c[:, None]) / w[:, None]
    B = np.maximum(1 - x**2, 0.0) ** p[:, None]
    return B / B.sum(axis=1, keepdims=True) * (T / 8)


@pytest.fixture(scope="module")
def chart():
    B = compact_lobes()
    a = np.full(T, 1.0 / 0.8)
    nb = candidate_neighbourhoods(B, k=K, samples=3000)
    return a, B, nb


def synthesize(a, B, nb, P, rng, *, sparse=False):
    """R = d a + s sum_j u_j b_j on candidate neighbourhoods; returns R and the truth."""
    f = rng.integers(0, nb.shape[0], P)
    u = rng.uniform(0.2, 1.0, (P, K))
    if sparse:
        u *= rng.random((P, K)) < 0.5
        u[:, 0] += 0.3
    u /= u.sum(axis=1, keepdims=True)
    lobe = np.einsum("pk,pkt->pt", u, B[nb[f]])
    d = rng.uniform(0.05, 0.8, (P, 3))
    s = rng.uniform(0.1, 1.0, (P, 3))
    R = d[:, None, :] * a[None, :, None] + s[:, None, :] * lobe[:, :, None]
    dense = np.zeros((P, B.shape[0]))
    np.put_along_axis(dense, nb[f], u, axis=1)
    return R, dict(f=f, u=u, d=d, s=s, dense=dense)


def test_round_trip_noise_free(chart):
    a, B, nb = chart
    rng = np.random.default_rng(1)
    R, truth = synthesize(a, B, nb, 60, rng)
    res = solve_pixels(a, B, R, neighbourhoods=nb)
    assert isinstance(res, SolveResult)
    np.testing.assert_array_equal(res.neighbourhood, truth["f"])
    np.testing.assert_allclose(res.diffuse, truth["d"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(res.specular, truth["s"], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(res.lobe_weights, truth["u"], atol=1e-6)
    np.testing.assert_allclose(res.dense_lobe_weights(J), truth["dense"], atol=1e-6)
    np.testing.assert_allclose(res.u0, np.linalg.norm(truth["d"], axis=1), rtol=1e-6)
    assert np.all(res.residual_relative < 1e-6)
    np.testing.assert_array_equal(res.n_dropped, 0)


def test_round_trip_sparse_weights(chart):
    # several candidate sets may fit exactly: compare the weights over all references
    a, B, nb = chart
    rng = np.random.default_rng(2)
    R, truth = synthesize(a, B, nb, 40, rng, sparse=True)
    res = solve_pixels(a, B, R.astype(np.float32), neighbourhoods=nb)
    # float32 input: ~1e-7 relative rounding of R
    np.testing.assert_allclose(res.diffuse, truth["d"], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(res.specular, truth["s"], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(res.dense_lobe_weights(J), truth["dense"], atol=2e-3)


def test_round_trip_noisy(chart):
    a, B, nb = chart
    rng = np.random.default_rng(3)
    R, truth = synthesize(a, B, nb, 60, rng)
    sigma = 0.003
    R = R + sigma * rng.normal(size=R.shape)
    res = solve_pixels(a, B, R, neighbourhoods=nb)
    np.testing.assert_allclose(res.diffuse, truth["d"], rtol=0.05, atol=0.01)
    np.testing.assert_allclose(res.specular, truth["s"], rtol=0.05, atol=0.02)
    # the lobe itself (sum_j w_j b_j) is what the data determine
    lobe_true = truth["dense"] @ B
    lobe_est = res.dense_lobe_weights(J) @ B
    err = np.linalg.norm(lobe_est - lobe_true, axis=1) / np.linalg.norm(lobe_true, axis=1)
    assert np.median(err) < 0.05 and err.max() < 0.2, err
    # residual at the noise level (a little above: the colours come from noisy samples)
    assert np.all(res.residual_rms > 0.9 * sigma) and np.all(res.residual_rms < 1.5 * sigma)


def test_saturated_components_are_dropped(chart):
    a, B, nb = chart
    rng = np.random.default_rng(4)
    R, truth = synthesize(a, B, nb, 40, rng)
    R_sat = rng.random(R.shape[:2]) < 0.03
    R_sat[0, 150:250] = True  # a clipped peak
    B_sat = rng.random(B.shape) < 0.01
    clean = solve_pixels(a, B, R, R_sat=R_sat, B_sat=B_sat, neighbourhoods=nb)
    Rc = np.where(R_sat[..., None], 1e9, R)
    Rc[1, np.nonzero(R_sat[1])[0][0]] = np.nan
    Bc = np.where(B_sat, -1e9, B)
    Bc[2, np.nonzero(B_sat[2])[0][0]] = np.inf
    bad = solve_pixels(a, Bc, Rc, R_sat=R_sat, B_sat=B_sat, neighbourhoods=nb)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(bad, name), getattr(clean, name), err_msg=name)
    # still an exact round trip on the remaining components (noise-free data); not pixel 0,
    # whose clipped run may hide narrow lobes entirely (then the weights are not identifiable)
    np.testing.assert_allclose(clean.diffuse[1:], truth["d"][1:], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(clean.specular[1:], truth["s"][1:], rtol=1e-6, atol=1e-9)
    dense = clean.dense_lobe_weights(J)
    np.testing.assert_allclose(dense[1:], truth["dense"][1:], atol=1e-5)
    assert clean.residual_relative[0] < 1e-6
    # literal row deletion + scipy nnls agrees
    naive = solve_pixels_naive(a, B, R[1:8], nb, R_sat=R_sat[1:8], B_sat=B_sat)
    compare(clean, naive, slice(1, 8))
    # dropped count = pixel's saturated t plus the chosen set's saturated t
    for p in range(5):
        F = clean.members[p]
        expect = int((R_sat[p] | B_sat[F].any(axis=0)).sum())
        assert clean.n_dropped[p] == expect


def test_many_saturated_and_degenerate_pixels(chart):
    a, B, nb = chart
    rng = np.random.default_rng(5)
    R, _ = synthesize(a, B, nb, 4, rng)
    R_sat = np.zeros(R.shape[:2], bool)
    R_sat[0, ::3] = True
    R_sat[0, 100:300] = True  # > half dropped: recomputation path
    R_sat[1] = True  # nothing valid
    R[2] = 0.0  # black pixel
    res = solve_pixels(a, B, R, R_sat=R_sat, neighbourhoods=nb)
    naive = solve_pixels_naive(a, B, R, nb, R_sat=R_sat)
    compare(res, naive, slice(None))
    assert res.neighbourhood[1] == -1 and res.n_dropped[1] == T
    np.testing.assert_array_equal(res.members[1], -1)
    assert res.u0[2] == 0 and np.all(res.weights[2] == 0)
    np.testing.assert_allclose(res.diffuse_colour[1], 1 / np.sqrt(3))


def compare(res, naive, sl, rtol=1e-6):
    """Kernel result vs the naive dicts, pixel by pixel.

    Where two candidate sets tie (a fit that leaves the differing members at 0 is shared), the
    rounding decides which one wins: then the chosen set must tie in the naive scores too, and
    only the set-independent outputs are compared.
    """
    J_ = max(int(np.max(d["members"])) for d in naive) + 1
    dense = res.dense_lobe_weights(max(J_, J)).reshape(-1, max(J_, J))[sl]
    flat = {name: np.asarray(getattr(res, name)) for name in FIELDS}
    npix = len(naive)
    for name in flat:
        lead = flat[name].shape[: res.u0.ndim]
        flat[name] = flat[name].reshape((int(np.prod(lead)),) + flat[name].shape[res.u0.ndim :])[sl]
    for p in range(npix):
        d = naive[p]
        rms_r = d["r_rms"]
        got_nb = int(flat["neighbourhood"][p])
        same = got_nb == d["neighbourhood"]
        if not same:
            s_best = d["scores"][d["neighbourhood"]]
            s_got = d["scores"][got_nb]
            assert s_got <= s_best * (1 + 1e-6) + 1e-12 * rms_r**2, (p, s_got, s_best)
        dd = np.zeros(dense.shape[1])
        if d["neighbourhood"] >= 0:
            dd[d["members"]] = d["lobe_weights"]
        np.testing.assert_allclose(dense[p], dd, atol=1e-6, err_msg=f"pixel {p} lobe weights")
        for name in FIELDS:
            got = flat[name][p]
            exp = np.asarray(d[name])
            if not same and name in ("neighbourhood", "members", "weights", "lobe_weights"):
                continue
            if name == "residual_rms":
                # Gram form: residual floor ~ sqrt(eps) * ||r||
                atol = 1e-7 * rms_r
            elif name == "residual_relative":
                atol = 1e-7
            else:
                atol = rtol * max(np.abs(exp).max(), 1e-12)
            if exp.dtype.kind == "i":
                if not same and name == "n_dropped":
                    continue
                np.testing.assert_array_equal(got, exp, err_msg=f"pixel {p} {name}")
            else:
                np.testing.assert_allclose(
                    got, exp, rtol=rtol, atol=atol, err_msg=f"pixel {p} {name}"
                )


@pytest.mark.parametrize("n_colour", [10, 3])
def test_kernel_matches_naive_on_random_pixels(chart, n_colour):
    a, B, nb = chart
    rng = np.random.default_rng(6 + n_colour)
    P = 24
    # not from the model: diffuse + a random reference lobe + noise, random colours
    R = (
        rng.uniform(0.02, 0.5, (P, 1, 3)) * a[None, :, None]
        + rng.uniform(0, 1, (P, 1, 3)) * B[rng.integers(0, J, P)][:, :, None]
        + 0.05 * rng.normal(size=(P, T, 3))
    )
    R_sat = rng.random((P, T)) < 0.04
    B_sat = rng.random((J, T)) < 0.01
    B_sat[3, 180:220] = True
    res = solve_pixels(a, B, R, R_sat=R_sat, B_sat=B_sat, neighbourhoods=nb, n_colour=n_colour)
    naive = solve_pixels_naive(a, B, R, nb, R_sat=R_sat, B_sat=B_sat, n_colour=n_colour)
    compare(res, naive, slice(None))


def test_general_a_and_pixel_shape(chart):
    _, B, nb = chart
    rng = np.random.default_rng(8)
    a = 1.0 + 0.2 * np.sin(np.arange(T) / 40.0)  # not constant
    R = rng.uniform(0, 1, (2, 3, T, 3))
    R_sat = rng.random((2, 3, T)) < 0.02
    res = solve_pixels(a, B, R, R_sat=R_sat, neighbourhoods=nb[:6])
    assert res.u0.shape == (2, 3)
    assert res.weights.shape == (2, 3, K) and res.diffuse.shape == (2, 3, 3)
    assert res.dense_lobe_weights(J).shape == (2, 3, J)
    naive = solve_pixels_naive(a, B, R.reshape(6, T, 3), nb[:6], R_sat=R_sat.reshape(6, T))
    flat = solve_pixels(a, B, R.reshape(6, T, 3), R_sat=R_sat.reshape(6, T), neighbourhoods=nb[:6])
    compare(flat, naive, slice(None))
    np.testing.assert_array_equal(res.weights.reshape(6, K), flat.weights)


def test_validation(chart):
    a, B, nb = chart
    R = np.ones((2, T, 3))
    with pytest.raises(ShapeError, match=r"\(\.\.\., 400, 3\)"):
        solve_pixels(a, B, np.ones((2, T)), neighbourhoods=nb)
    with pytest.raises(ShapeError):
        solve_pixels(a[:-1], B, R, neighbourhoods=nb)
    with pytest.raises(ShapeError):
        solve_pixels(a, B, R, R_sat=np.zeros((3, T), bool), neighbourhoods=nb)
    with pytest.raises(ShapeError):
        solve_pixels(a, B, R, B_sat=np.zeros((J, 3), bool), neighbourhoods=nb)
    Rn = R.copy()
    Rn[1, 5, 2] = np.nan
    with pytest.raises(InputError, match=r"non-finite.*\(1, 5, 2\)"):
        solve_pixels(a, B, Rn, neighbourhoods=nb)
    sat = np.zeros((2, T), bool)
    sat[1, 5] = True
    solve_pixels(a, B, Rn, R_sat=sat, neighbourhoods=nb)  # flagged: fine
    Bn = B.copy()
    Bn[0, 0] = np.inf
    with pytest.raises(InputError, match="B_sat"):
        solve_pixels(a, Bn, R, neighbourhoods=nb)
    with pytest.raises(InputError, match="diffuse response"):
        solve_pixels(np.full(T, np.nan), B, R, neighbourhoods=nb)
    with pytest.raises(InputError, match="indices must lie"):
        solve_pixels(a, B, R, neighbourhoods=[[0, J]])
    with pytest.raises(InputError, match="twice"):
        solve_pixels(a, B, R, neighbourhoods=[[0, 1], [2, 2]])
    with pytest.raises(InputError, match="integer"):
        solve_pixels(a, B, R, neighbourhoods=[[0.0, 1.0]])
    with pytest.raises(InputError, match="n_colour"):
        solve_pixels(a, B, R, neighbourhoods=nb, n_colour=0)
    with pytest.raises(InputError, match="boolean"):
        solve_pixels(a, B, R, R_sat=np.full((2, T), 0.5), neighbourhoods=nb)


def test_one_call_equals_slices_and_reports_progress(chart, monkeypatch):
    """One call over all pixels = calls over consecutive slices, bit for bit; ``progress`` gets
    the pixels of every chunk."""
    import pocketrefl.reconstruct.solve as solve_mod

    monkeypatch.setattr(solve_mod, "CHUNK", 8)
    a, B, nb = chart
    rng = np.random.default_rng(11)
    R, _ = synthesize(a, B, nb, 29, rng)
    R = R.astype(np.float32)
    R_sat = rng.random(R.shape[:2]) < 0.05
    B_sat = np.zeros(B.shape, bool)
    B_sat[3, 50:60] = True
    done = []
    whole = solve_pixels(a, B, R, R_sat=R_sat, B_sat=B_sat, neighbourhoods=nb, progress=done.append)
    assert done == [8, 8, 8, 5]
    parts = [
        solve_pixels(a, B, R[i : i + 16], R_sat=R_sat[i : i + 16], B_sat=B_sat, neighbourhoods=nb)
        for i in (0, 16)
    ]
    for name in FIELDS:
        got = getattr(whole, name)
        want = np.concatenate([getattr(p, name) for p in parts])
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), name


def _same_bits(x, y, name):
    x, y = np.asarray(x), np.asarray(y)
    assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), name


@pytest.mark.parametrize("case", ["model", "noise", "saturated", "dependent"])
def test_pruning_keeps_the_result_bit_for_bit(chart, case):
    """The lower-bound pruning (prune=True, the default) picks the neighbourhood, weights and
    residuals that solving every candidate does (prune=False), bit for bit: on model pixels, on
    noisy ones, with saturated pixel and chart components (both Gram paths), and with a chart
    whose references include exact duplicates (nearly singular Gram matrices, no bound)."""
    a, B, nb = chart
    rng = np.random.default_rng(21)
    P = 60
    R_sat = B_sat = None
    if case == "model":
        R, _ = synthesize(a, B, nb, P, rng, sparse=True)
    else:
        R = (
            rng.uniform(0.02, 0.5, (P, 1, 3)) * a[None, :, None]
            + rng.uniform(0, 1, (P, 1, 3)) * B[rng.integers(0, J, P)][:, :, None]
            + 0.05 * rng.normal(size=(P, T, 3))
        )
    if case == "saturated":
        R_sat = rng.random((P, T)) < 0.04
        R_sat[:5, 50:300] = True  # more than half dropped: the recomputed Gram matrices
        B_sat = rng.random((J, T)) < 0.02
        B_sat[2, 150:230] = True
    if case == "dependent":
        B = B.copy()
        B[5] = B[4]  # duplicate references: singular Gram matrices, the bound says nothing
        B[7] = 0.5 * B[6] + 0.5 * B[8]
        nb = candidate_neighbourhoods(B, k=K, samples=3000)
    kw = dict(R_sat=R_sat, B_sat=B_sat, neighbourhoods=nb)
    pruned = solve_pixels(a, B, R, **kw)
    every = solve_pixels(a, B, R, prune=False, **kw)
    for name in FIELDS:
        _same_bits(getattr(pruned, name), getattr(every, name), name)


def test_prune_must_be_a_bool(chart):
    a, B, nb = chart
    with pytest.raises(InputError, match="prune"):
        solve_pixels(a, B, np.ones((1, T, 3)), neighbourhoods=nb, prune=1)
