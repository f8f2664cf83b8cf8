"""Locality-aware references (pocketrefl.reconstruct.locality) and the per-pixel solver.

The solver with per-pixel responses is checked against :func:`solve_pixels` (shared responses:
bit for bit; distinct ones: pixel by pixel); the references' interpolation against rendering
every texel; the gains against their closed form; the measured tile responses against the
calibration's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pocketrefl._shared.errors import InputError, ShapeError
from pocketrefl.calibrate import calibrate
from pocketrefl.chart import load_chart
from pocketrefl.geometry import render_points
from pocketrefl.pipeline import normalized_responses
from pocketrefl.reconstruct.locality import (
    MAX_GAIN_ERROR,
    LocalReferences,
    gain_errors,
    leave_out_unobserved,
    measured_tile_responses,
    reference_gains,
    unlit_tiles,
)
from pocketrefl.reconstruct.solve import bounded_components, solve_pixels, solve_pixels_local

FIELDS = ("u0", "weights", "diffuse", "specular", "residual_rms", "n_dropped", "neighbourhood")


def _lobes(rng, J, T):
    t = np.arange(T)
    centre = rng.uniform(0.1 * T, 0.9 * T, J)
    width = rng.uniform(2, 0.1 * T, J)
    return np.exp(-0.5 * ((t[None] - centre[:, None]) / width[:, None]) ** 2) / width[:, None]


def _pixels(rng, B, P):
    """Mixtures of 3 random lobes of ``B`` (shared (J, T) or per pixel (P, J, T)) + diffuse."""
    Bp = np.broadcast_to(B, (P,) + B.shape[-2:])
    idx = rng.integers(0, B.shape[-2], (P, 3))
    w = rng.dirichlet(np.ones(3), P)
    spec = np.einsum("pk,pkt->pt", w, Bp[np.arange(P)[:, None], idx])
    R = (0.3 + 2 * spec)[..., None] * np.array([1.0, 0.8, 0.6])
    return (R * (1 + 0.01 * rng.standard_normal(R.shape))).astype(np.float32)


def _neighbourhoods(rng, J, S=12, k=6):
    return np.array([rng.choice(J, k, replace=False) for _ in range(S)])


def test_shared_responses_give_solve_pixels_bit_for_bit():
    rng = np.random.default_rng(0)
    J, T, P = 10, 200, 40
    B = _lobes(rng, J, T)
    R = _pixels(rng, B, P)
    Rs = rng.random((P, T)) < 0.1
    Rs[0] = True  # a pixel without a valid component
    nb = _neighbourhoods(rng, J)
    a = np.ones(T)
    ref = solve_pixels(a, B, R, R_sat=Rs, neighbourhoods=nb)
    got = solve_pixels_local(
        np.broadcast_to(a, (P, T)), np.broadcast_to(B, (P, J, T)), R, R_sat=Rs, neighbourhoods=nb
    )
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(got, f), getattr(ref, f), err_msg=f)
    assert got.neighbourhood[0] == -1


def test_per_pixel_responses_match_one_solve_per_pixel():
    rng = np.random.default_rng(1)
    J, T, P = 8, 150, 25
    B = _lobes(rng, J, T)[None] * rng.uniform(0.7, 1.3, (P, J, 1))
    a = rng.uniform(0.8, 1.2, (P, 1)) * np.ones((P, T))
    R = _pixels(rng, B, P)
    Rs = rng.random((P, T)) < 0.2
    nb = _neighbourhoods(rng, J, S=10, k=5)
    got = solve_pixels_local(a, B, R, R_sat=Rs, neighbourhoods=nb)
    for p in range(P):
        one = solve_pixels(a[p], B[p], R[p : p + 1], R_sat=Rs[p : p + 1], neighbourhoods=nb)
        assert got.neighbourhood[p] == one.neighbourhood[0]
        for f in ("u0", "weights", "diffuse", "specular", "residual_rms"):
            np.testing.assert_allclose(
                getattr(got, f)[p], getattr(one, f)[0], rtol=1e-9, atol=1e-12, err_msg=f
            )


def test_per_pixel_responses_are_used():
    """Swapping two pixels' responses changes their solutions (no silent sharing)."""
    rng = np.random.default_rng(2)
    J, T = 6, 120
    B = np.stack([_lobes(rng, J, T), _lobes(rng, J, T)])
    R = _pixels(rng, B[0], 2)
    R[1] = R[0]
    nb = _neighbourhoods(rng, J, S=4, k=4)
    got = solve_pixels_local(np.ones((2, T)), B, R, neighbourhoods=nb)
    assert not np.allclose(got.weights[0], got.weights[1])


def test_solve_pixels_local_rejects_bad_input():
    T, J, P = 20, 3, 2
    a, B, R = np.ones((P, T)), np.ones((P, J, T)), np.ones((P, T, 3))
    nb = np.array([[0, 1]])
    with pytest.raises(ShapeError, match="B must have shape"):
        solve_pixels_local(a, B[:, :, :5], R, neighbourhoods=nb)
    with pytest.raises(ShapeError, match="R must have shape"):
        solve_pixels_local(a, B, R[:, :5], neighbourhoods=nb)
    Bn = B.copy()
    Bn[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="NaN or inf"):
        solve_pixels_local(a, Bn, R, neighbourhoods=nb)
    Rn = R.copy()
    Rn[1, 3, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        solve_pixels_local(a, B, Rn, neighbourhoods=nb)
    ok = solve_pixels_local(a, B, Rn, R_sat=np.isnan(Rn).any(axis=2), neighbourhoods=nb)
    assert np.all(np.isfinite(ok.u0))


def test_reference_gains_closed_form():
    rng = np.random.default_rng(3)
    model = rng.random((4, 50))
    g = np.array([0.9, 1.0, 1.2, 0.5])
    meas = g[:, None] * model
    sat = np.zeros((4, 50), bool)
    sat[1, :10] = True
    meas[1, :10] = 99.0  # ignored where saturated
    np.testing.assert_allclose(reference_gains(model, meas, sat), g, rtol=1e-12)
    model[3] = 0.0
    assert np.isnan(reference_gains(model, meas, sat)[3])


def test_gain_errors_are_the_slopes_standard_errors():
    """For y = g m + ε, ε ~ N(0, σ²), the least-squares slope's standard error is σ / ‖m‖
    (ordinary least squares through the origin); relative to g, σ / (g ‖m‖)."""
    rng = np.random.default_rng(5)
    T = 20_000
    model = np.vstack([rng.random(T), 0.002 * rng.random(T), np.zeros(T), rng.random(T)])
    g, sigma = np.array([1.1, 0.9, 1.0, 1.0]), 0.02
    meas = g[:, None] * model + sigma * rng.standard_normal(model.shape)
    sat = np.zeros(model.shape, bool)
    sat[0, :100] = True
    meas[0, :100] = 1e6  # saturated frames are not read
    gains = reference_gains(model, meas, sat)
    gains[3] = np.nan
    err = gain_errors(model, meas, sat, gains)
    norm = np.sqrt(np.sum(np.where(sat, 0.0, model)[:2] ** 2, axis=1))
    np.testing.assert_allclose(err[:2], sigma / (np.abs(gains[:2]) * norm), rtol=0.03)
    assert err[0] < 1e-3 < 0.05 < err[1]  # a lit tile, a tile that never rises above the noise
    assert np.isinf(err[2]) and np.isinf(err[3])  # no model at all, no gain
    absolute = gain_errors(model, meas, sat, gains, relative=False)
    np.testing.assert_allclose(absolute[:2], sigma / norm, rtol=0.03)
    assert np.isinf(absolute[2]) and np.isinf(absolute[3])


def test_unlit_tiles_tell_a_highlight_never_reached_from_a_covered_tile():
    """Unlit: the model's own response is within the noise (σ / ‖m‖ > MAX_GAIN_ERROR). A
    covered tile (the model lit, the reading 0) has a well-measured gain of ~0, so it is lit
    although its gain's *relative* error is huge: calibration still refuses it as dark."""
    rng = np.random.default_rng(6)
    T, sigma = 900, 0.01
    t = np.linspace(-1, 1, T)
    model = np.vstack([np.exp(-((t / 0.05) ** 2)), 1e-4 * np.exp(-((t / 0.05) ** 2)),
                       np.exp(-((t / 0.05) ** 2)), np.zeros(T)])  # fmt: skip
    meas = np.vstack([model[0], model[1], 0 * model[2], model[3]])
    meas = meas + sigma * rng.standard_normal(meas.shape)
    sat = np.zeros(model.shape, bool)
    gains = reference_gains(model, meas, sat)
    unlit = unlit_tiles(model, meas, sat, gains)
    assert unlit.tolist() == [False, True, False, True]
    assert abs(gains[2]) < 0.05  # the covered tile: measured, near 0
    assert gain_errors(model, meas, sat, gains)[2] > MAX_GAIN_ERROR


@dataclass
class _Light:
    ends: np.ndarray
    brdf_params: np.ndarray
    lambertian_irradiance: np.ndarray
    tile_specular: np.ndarray


class _Camera:
    """A fixed pinhole eye over a 100 mm target (only what LocalReferences uses)."""

    eye = np.array([40.0, 400.0, 500.0])
    size_mm = np.array([100.0, 100.0])

    def texel_points(self, resolution, rows, cols):
        ry, rx = resolution
        x = (np.asarray(cols, float) + 0.5) * 100.0 / rx - 50.0
        y = (np.asarray(rows, float) + 0.5) * 100.0 / ry - 50.0
        out = np.empty((len(y), len(x), 2))
        out[..., 0], out[..., 1] = x[None], y[:, None]
        return out


@pytest.fixture(scope="module")
def local_setup():
    chart = load_chart()
    T = 40
    y = np.linspace(-900.0, 200.0, T)
    c = np.stack([np.full(T, 40.0), y, np.full(T, 1000.0)], axis=1)
    ends = np.stack([c - [300.0, 0, 0], c + [300.0, 0, 0]], axis=1)
    params = np.stack([np.asarray(t.brdf.pack(), float) for t in chart.specular])
    EL = np.full(T, 0.001)
    light = _Light(ends, params, EL, np.zeros((len(params), T)))
    gains = np.linspace(0.9, 1.1, len(params))
    return chart, light, gains


def test_local_references_render_every_texel_with_all_columns(local_setup):
    chart, light, gains = local_setup
    cam = _Camera()
    res = (6, 5)
    refs = LocalReferences(cam, light, gains, res, chart, columns=5, support=0.0)
    a, B = refs.rows(2, 4)
    pts = cam.texel_points(res, np.arange(2, 4), np.arange(5)).reshape(-1, 2)
    E, S = render_points(pts, cam.eye, light.ends, light.brdf_params)
    from pocketrefl.brdf.split import split

    s_sum = np.array([float(np.sum(split(t.brdf).s)) for t in chart.specular])
    EL = light.lambertian_irradiance
    np.testing.assert_allclose(a, E / EL, rtol=1e-12)
    want = np.pi * gains[None, :, None] * S.sum(axis=3) / s_sum[None, :, None] / EL
    np.testing.assert_allclose(B, want, rtol=1e-12, atol=1e-300)


def test_local_references_interpolate_linearly_between_columns(local_setup):
    chart, light, gains = local_setup
    res = (3, 9)
    refs = LocalReferences(_Camera(), light, gains, res, chart, columns=3, support=0, tolerance=0)
    a, B = refs.rows(0, 3)  # columns 0, 4, 8 only
    full = LocalReferences(_Camera(), light, gains, res, chart, columns=9, support=0)
    af, Bf = full.rows(0, 3)
    a, B, af, Bf = (x.reshape((3, 9) + x.shape[1:]) for x in (a, B, af, Bf))
    for c in (0, 4, 8):  # the rendered columns are exact
        np.testing.assert_allclose(a[:, c], af[:, c], rtol=1e-12)
        np.testing.assert_allclose(B[:, c], Bf[:, c], rtol=1e-12)
    np.testing.assert_allclose(a[:, 1], 0.75 * af[:, 0] + 0.25 * af[:, 4], rtol=1e-12)
    np.testing.assert_allclose(B[:, 6], 0.5 * Bf[:, 4] + 0.5 * Bf[:, 8], rtol=1e-12)
    # a window of the map is the same as the map's rows cut
    aw, Bw = refs.rows(1, 3, 2, 7)
    np.testing.assert_array_equal(aw.reshape(2, 5, -1), a[1:3, 2:7])
    np.testing.assert_array_equal(Bw.reshape(2, 5, *B.shape[2:]), B[1:3, 2:7])


def test_intervals_are_split_where_linear_interpolation_misses(local_setup):
    """A tube 120 mm long over a 100 mm target: the sharp references' mirror points run off its
    ends inside the map, where b_j(x) falls steeply in x. Three columns alone miss the directly
    rendered responses by far more than the tolerance; split to it, the responses are within
    it of the direct ones (the exact error of a split interval is about a quarter of its last
    midpoint's miss), and the split renders fewer columns than the map has."""
    import dataclasses

    chart, light, gains = local_setup
    c = light.ends.mean(axis=1)
    short = dataclasses.replace(light, ends=np.stack([c - [60.0, 0, 0], c + [60.0, 0, 0]], 1))
    res, tol = (2, 41), 0.01
    direct = LocalReferences(_Camera(), short, gains, res, chart, columns=41, support=0)
    a0, B0 = direct.rows(0, 2)
    peak = np.maximum(B0.max(axis=(0, 2)), 1e-300)

    def miss(refs):
        a, B = refs.rows(0, 2)
        return np.abs(a - a0).max() / a0.max(), (np.abs(B - B0).max(axis=(0, 2)) / peak).max()

    def refs(tolerance):
        return LocalReferences(_Camera(), short, gains, res, chart, 3, 0.0, tolerance=tolerance)

    assert miss(refs(0.0))[1] > 10 * tol
    split = refs(tol)
    assert max(miss(split)) < tol
    nodes, _, _ = split._columns(np.arange(2), 0, 41)
    assert 3 < len(nodes) < 41 and np.all(np.diff(nodes) > 0)
    np.testing.assert_array_equal(nodes, np.round(nodes))  # splits at texel columns
    # a window splits only the intervals it needs, and stays within the tolerance
    nodes_w, _, _ = split._columns(np.arange(2), 0, 5)
    assert len(nodes_w) < len(nodes)
    aw, Bw = split.rows(0, 2, 0, 5)
    Bd = B0.reshape(2, 41, *B0.shape[1:])[:, :5].reshape(Bw.shape)
    assert (np.abs(Bw - Bd).max(axis=(0, 2)) / peak).max() < tol


def test_references_a_texel_does_not_see_are_left_out(local_setup):
    """b_j(x) is zeroed where its peak is below SUPPORT x the tile's (gain x model) peak."""
    import dataclasses

    chart, light, gains = local_setup
    res = (4, 3)
    _, B = LocalReferences(_Camera(), light, gains, res, chart, support=0).rows(0, 4)
    texel_peak = B.max(axis=2)  # (n, J)
    # tile peaks: reference 0 far above every texel's, reference 1 far below, the rest at the
    # texels' own peak (kept: not below)
    tile = np.ones_like(light.tile_specular) * (texel_peak.max(axis=0) / gains)[:, None]
    tile[0] *= 1e6
    tile[1] *= 1e-6
    lit = dataclasses.replace(light, tile_specular=tile)
    _, Bs = LocalReferences(_Camera(), lit, gains, res, chart, support=0.1).rows(0, 4)
    gone = texel_peak < 0.1 * gains * tile.max(axis=1)
    assert gone[:, 0].all() and not gone[:, 1:].any()
    np.testing.assert_array_equal(Bs[:, 0], 0.0)
    np.testing.assert_array_equal(Bs[:, 1:], B[:, 1:])


def test_an_unlit_references_support_is_its_peak_over_the_map(local_setup):
    """A tile the sweep never reaches has a peak of noise (here 1e-6 of the texels'): against
    it every texel would keep the reference, however faint (the 20 cm target at -1 EV: chrome
    at specular coefficients of 10^3-10^4 on matte texels). Flagged unlit, its support is
    measured against its largest b_j(x) over the map, which on a map no larger than the peak
    grid is every texel's (exact)."""
    import dataclasses

    chart, light, gains = local_setup
    res = (4, 3)
    _, B = LocalReferences(_Camera(), light, gains, res, chart, support=0).rows(0, 4)
    texel_peak = B.max(axis=2)
    tile = np.ones_like(light.tile_specular) * (texel_peak.max(axis=0) / gains)[:, None]
    tile[1] *= 1e-6
    dim = dataclasses.replace(light, tile_specular=tile)
    unlit = np.zeros(len(gains), bool)
    unlit[1] = True
    p1 = texel_peak[:, 1]
    support = float(np.median(p1) / p1.max())  # about half the texels under it
    refs = LocalReferences(_Camera(), dim, gains, res, chart, support=support, unlit=unlit)
    np.testing.assert_allclose(refs.map_peaks, texel_peak.max(axis=0), rtol=1e-12)
    _, Bu = refs.rows(0, 4)
    gone = p1 < support * p1.max()
    assert gone.any() and not gone.all()
    np.testing.assert_array_equal(Bu[gone, 1], 0.0)
    np.testing.assert_array_equal(Bu[~gone, 1], B[~gone, 1])
    _, Bk = LocalReferences(_Camera(), dim, gains, res, chart, support=support).rows(0, 4)
    assert (Bk[:, 1].max(axis=1) > 0).all()  # not flagged: kept at every texel
    with pytest.raises(InputError, match="unlit"):
        LocalReferences(_Camera(), light, gains, res, chart, unlit=unlit[:2])


def test_references_peaking_in_invalid_frames_are_left_out():
    """A reference whose peak falls in a texel's clipped frames, with only tails (< 10 % of the
    peak) in its valid ones, is zeroed at that texel; the others are untouched."""
    T = 60
    t = np.arange(T)
    sharp = np.exp(-0.5 * ((t - 30) / 1.0) ** 2)  # < 0.1 of its peak beyond 2.2 frames
    broad = np.exp(-0.5 * ((t - 30) / 15.0) ** 2)
    B = np.stack([np.stack([sharp, broad])] * 3)  # (3 texels, 2 refs, T)
    valid = np.ones((3, T), bool)
    valid[1, 27:34] = False  # texel 1 clipped over the sharp peak
    valid[2, 30] = False  # texel 2 clipped at the peak only: its neighbours still see 0.61
    B0 = B.copy()
    out = leave_out_unobserved(B, valid, 0.1)
    np.testing.assert_array_equal(out, [[False, False], [True, False], [False, False]])
    np.testing.assert_array_equal(B[1, 0], 0.0)
    B0[1, 0] = 0.0
    np.testing.assert_array_equal(B, B0)
    assert not leave_out_unobserved(B0.copy(), valid, 0.0).any()


def test_local_references_reject_bad_blocks_and_gains(local_setup):
    chart, light, gains = local_setup
    refs = LocalReferences(_Camera(), light, gains, (4, 4), chart)
    with pytest.raises(InputError, match="outside the 4 x 4 map"):
        refs.rows(3, 5)
    with pytest.raises(InputError, match="gains"):
        LocalReferences(_Camera(), light, gains[:3], (4, 4), chart)
    with pytest.raises(InputError, match="columns"):
        LocalReferences(_Camera(), light, gains, (4, 4), chart, columns=1)
    for bad in (-0.1, float("nan")):
        with pytest.raises(InputError, match="tolerance"):
            LocalReferences(_Camera(), light, gains, (4, 4), chart, tolerance=bad)


def test_measured_tile_responses_equal_the_calibrated_tiles(tiny_capture_samples):
    samples, chart = tiny_capture_samples
    cal = calibrate(samples, chart, scale=np.asarray(chart.lambertian.brdf.diffuse, np.float32))
    _, B_ref, sat_ref, _ = normalized_responses(chart, cal.tiles, ~cal.tiles_valid, cal.tile_names)
    B, sat = measured_tile_responses(samples, chart)
    np.testing.assert_array_equal(sat, sat_ref)
    np.testing.assert_allclose(np.where(sat, 0, B), np.where(sat, 0, B_ref), rtol=1e-5, atol=1e-5)
    k = np.full((samples.tiles.shape[1], 3), 0.5)
    B2, _ = measured_tile_responses(samples, chart, k)
    assert not np.allclose(B2[~sat], B[~sat])  # the scale reached the subtraction


@pytest.fixture(scope="module")
def tiny_capture_samples(tmp_path_factory):
    from pocketrefl.capture.sample import sample_capture
    from pocketrefl.capture.spec import load_capture
    from pocketrefl.simulate import simulate_capture

    out = tmp_path_factory.mktemp("locality") / "capture"
    simulate_capture(out, width=160, height=90, frames=40, seed=0, progress=False)
    cap = load_capture(out)
    chart = load_chart(cap.chart_spec)
    return sample_capture(cap, chart=chart, resolution=8, progress=False), chart


def test_a_bounded_fit_keeps_references_peaking_in_clipped_frames():
    """With ``clipped="bound"`` the pipeline passes the clipped frames that carry a bound as
    read (``bounded_components``): a sharp reference peaking inside a texel's clipped run is
    kept; where the clipped run holds no value (an invalid, all-NaN run) it is still left out."""
    T = 60
    t = np.arange(T)
    sharp = np.exp(-0.5 * ((t - 30) / 1.0) ** 2)
    broad = np.exp(-0.5 * ((t - 30) / 15.0) ** 2)
    B = np.stack([np.stack([sharp, broad])] * 2)  # (2 texels, 2 refs, T)
    R = np.ones((2, T, 3), np.float32)
    valid = np.ones((2, T), bool)
    valid[:, 27:34] = False  # both clipped over the sharp peak
    R[1, 27:34] = np.nan  # texel 1: those frames hold nothing
    read = valid | bounded_components(R, ~valid)
    np.testing.assert_array_equal(read[0], True)
    out = leave_out_unobserved(B, read, 0.1)
    np.testing.assert_array_equal(out, [[False, False], [True, False]])
