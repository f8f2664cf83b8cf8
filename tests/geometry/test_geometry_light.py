"""estimate_light_path on a small simulated capture (ground truth read here only).

The capture is 320 x 180 px, 200 frames: its chart tiles cover about 30-40 pixels each, so the
default step (:func:`auto_step`, at least ``TILE_POINTS`` points a tile) renders every pixel
(``step=1``), the density of the demo's 1280 x 720 at step 4 (~35 points per tile). Coarser
sampling of the tiles biases the path (the sharp tiles' robust means are under-sampled), as the
prototype found at 1280 x 720 with step 6.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from pocketrefl._shared.errors import InputError
from pocketrefl.capture.sample import TILE_INSET
from pocketrefl.geometry import LightEstimate, estimate_camera, estimate_light_path
from pocketrefl.geometry.light import DATA_WEIGHT, SHARP_ROUGHNESS, _TileModel, auto_step

STEP = 1


def path_errors(est, ends_gt):
    """Per-frame error of the tube centre's y and z, mm."""
    c, cg = est.ends.mean(axis=1), ends_gt.mean(axis=1)
    return c[:, 1] - cg[:, 1], c[:, 2] - cg[:, 2]


def highlight_band(samples, chart):
    """Frames where the sharp tiles' highlights happen (above half their peak), from the
    samples: [first, last + 1)."""
    names = list(samples.tile_names)
    L = samples.lambertian_index
    frames = []
    for t in chart.specular:
        if t.brdf.pack()[7] >= 0.05:
            continue
        j = names.index(t.name)
        s = ((samples.tiles[j] - samples.light_off.tiles[j]) / samples.tiles[L]).sum(-1)
        s[samples.tiles_saturated[j]] = s.max()
        base = np.median(s)
        frames += list(np.nonzero(s - base > 0.5 * (s.max() - base))[0])
    return min(frames), max(frames) + 1


@pytest.fixture(scope="module")
def fit(small_capture):
    cam = estimate_camera(small_capture.samples, small_capture.chart)
    return cam, estimate_light_path(small_capture.samples, small_capture.chart, cam)


def test_auto_step_keeps_the_points_per_tile(small_capture, fit):
    # the same chart imaged at k times the resolution: each tile covers k^2 times the pixels, so
    # the step that keeps >= TILE_POINTS points a tile is k times as large
    s, chart = small_capture.samples, small_capture.chart
    assert auto_step(s, chart) == STEP
    assert fit[1].step == STEP and fit[1].to_dict()["step"] == STEP
    assert fit[1].to_dict()["data_weight"] == DATA_WEIGHT
    H = np.asarray(s.chart_homography, dtype=np.float64)
    h, w = s.image_shape[:2]
    for k in (2, 3, 4, 12):
        # pixel centres at (i + 0.5) / k of the original ones
        Sk = np.array([[k, 0, 0], [0, k, 0], [0, 0, 1.0]])
        sk = dataclasses.replace(s, chart_homography=Sk @ H, image_shape=(h * k, w * k, 3))
        assert auto_step(sk, chart) == k * STEP
    # a coarser image than this keeps every pixel
    half = np.diag([0.5, 0.5, 1.0])
    sh = dataclasses.replace(s, chart_homography=half @ H, image_shape=(h // 2, w // 2, 3))
    assert auto_step(sh, chart) == 1


def test_tile_sampling_keeps_the_highlight_time(small_capture, fit):
    # Every step-th pixel of a tile has its centroid up to half a step off the tile's (the
    # parity of its rows and columns), so before the points were shifted onto the tile's
    # centroid the model's highlight crossed a sharp tile up to 0.74 frames off the full
    # sampling's on this capture (mean 0.12 at steps 2, 3 and 4), and the light fit moved the
    # path to match (the hold-out case at 640 x 360, simulated without noise: data cost 142
    # at the TRUE path against 102-119 at the fitted ones; 95 at the true path with the shift,
    # as with every pixel). Measured with the shift: at most 0.009 at step 2, 0.03 mean.
    cam, _ = fit
    s, chart = small_capture.samples, small_capture.chart
    sharp = [j for j, t in enumerate(chart.specular) if t.brdf.pack()[7] < SHARP_ROUGHNESS]

    def centroid(v):  # the highlight's time: mean frame above half the peak
        h = v > 0.5 * v.max()
        t = np.nonzero(h)[0]
        return float((t * v[h]).sum() / v[h].sum())

    def times(step):
        rad = _TileModel(cam, chart, s, step, TILE_INSET)(small_capture.ends_gt)[0].sum(-1)
        return np.array([centroid(rad[j]) for j in sharp])

    full = times(1)
    shift = np.abs(times(2) - full)
    assert shift.max() < 0.05, shift
    for step in (3, 4):
        assert np.abs(times(step) - full).mean() < 0.06


def test_light_path_matches_ground_truth(small_capture, fit):
    _, est = fit
    s = small_capture.samples
    T, J = s.n_frames, len(small_capture.chart.specular)
    assert isinstance(est, LightEstimate)
    assert est.converged, est.reason
    assert est.ends.shape == (T, 2, 3) and est.ends.dtype == np.float64
    assert est.exposure_ratio.shape == (T, 3)
    assert est.lambertian_irradiance.shape == (T,)
    assert est.tile_specular.shape == (J, T)
    assert est.brdf_params.shape == (J, 24)
    np.testing.assert_allclose(np.linalg.norm(est.ends[:, 1] - est.ends[:, 0], axis=1), 600.0)
    ey, ez = path_errors(est, small_capture.ends_gt)
    b0, b1 = highlight_band(s, small_capture.chart)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    # measured on this capture: y 3.9 / z 4.9 mm rms in the band, 3.4 / 7.4 over the sweep
    # (3.6 / 4.6 and 4.3 / 9.4 at data weight 1; the demo at 1280 x 720 x 900 at weight 1:
    # 5.2 / 6.4 and 5.1 / 7.9). Outside the band only broad lobes and
    # the smoothness priors fix the path, and the height (the distance along the ray from the
    # chart) is the weakly observed direction, so z is looser.
    assert rms(ey[b0:b1]) < 6.0
    assert rms(ez[b0:b1]) < 8.0
    assert rms(ey) < 7.0
    assert rms(ez) < 14.0


def test_light_path_exposure_ratio_and_gains(small_capture, fit):
    _, est = fit
    ratio = est.exposure_ratio / small_capture.exposure_ratio_gt
    scale = np.median(ratio, axis=0)
    shape = ratio / scale - 1
    # the overall scale of k is that of beta, which the ratios fix only weakly (the ambient is
    # ~3.5 % of the Lambertian's reading; beta is set by the sharp tiles' baseline between
    # highlights, i.e. by the lobe tails far from the highlight, where only the priors hold
    # the path): measured 0.79-0.83 here at the default data weight 4 (0.91-0.95 at weight
    # 1, 0.86-0.90 at 2), 1.09-1.10 on the demo at weight 1 and 1.05 with the TRUE geometry.
    # Its variation over the sweep (auto-exposure and white balance, a factor 3 here) is
    # recovered to 3.0 % (max; 3.8 % at weight 1).
    assert np.abs(scale - 1).max() < 0.25
    assert np.abs(shape).max() < 0.06
    np.testing.assert_allclose(est.gains, 1.0, atol=0.04)  # measured 0.993-1.025
    assert est.residual_rms < 0.15  # measured 0.07
    d = est.to_dict()
    assert d["converged"] and len(d["gains"]) == len(small_capture.chart.specular)


def test_roughness_error_is_corrected(small_capture, fit):
    cam, _ = fit
    chart = copy.deepcopy(small_capture.chart)
    rng = np.random.default_rng(7)
    factor = np.exp(0.1 * rng.normal(size=len(chart.specular)))
    for t, f in zip(chart.specular, factor, strict=True):
        t.brdf.m = float(t.brdf.m * f)
    est = estimate_light_path(small_capture.samples, chart, cam, step=STEP, fit_roughness=0.2)
    assert est.converged, est.reason
    sharp = np.array([t.brdf.pack()[7] < 0.05 for t in chart.specular])
    err = est.log_roughness + np.log(factor)
    ey, ez = path_errors(est, small_capture.ends_gt)
    # measured: the corrections cancel the injected errors to 0.006 (sharp tiles) and 0.049
    # (all); the path is as good as with the right chart (y 3.3, z 7.6 mm rms; 0.005, 0.044,
    # 4.7 and 10.4 at data weight 1). Without the
    # correction (checked by disabling it) the errors stay at 0.13 and the path is off by
    # 31 / 35 mm rms.
    assert np.abs(err[sharp]).max() < 0.03
    assert np.abs(err).max() < 0.08
    true_m = np.array([t.brdf.m for t in small_capture.chart.specular])
    np.testing.assert_allclose(est.brdf_params[:, 7], true_m, rtol=0.08)
    assert np.sqrt(np.mean(ey**2)) < 7.0
    assert np.sqrt(np.mean(ez**2)) < 14.0


def test_light_path_bad_input(small_capture, fit):
    cam, _ = fit
    s, chart = small_capture.samples, small_capture.chart
    tiles = s.tiles.copy()
    tiles[3, 10, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        estimate_light_path(dataclasses.replace(s, tiles=tiles), chart, cam)
    sat = np.ones_like(s.tiles_saturated)
    with pytest.raises(InputError, match="saturated"):
        estimate_light_path(dataclasses.replace(s, tiles_saturated=sat), chart, cam)
    # the chart never lit: every tile reads its light-off value times a constant
    dark = np.broadcast_to(s.light_off.tiles[:, None] * 1.02, s.tiles.shape).copy()
    with pytest.raises(InputError, match="does not light the chart"):
        estimate_light_path(dataclasses.replace(s, tiles=dark), chart, cam)
    # the Lambertian tile lit, the specular tiles never show a highlight
    flat = s.tiles.copy()
    lam = s.lambertian_index
    for i in range(len(flat)):
        if i != lam:
            flat[i] = flat[lam] * (s.light_off.tiles[i] / s.light_off.tiles[lam])[None]
    with pytest.raises(InputError, match="highlight"):
        estimate_light_path(dataclasses.replace(s, tiles=flat), chart, cam)
    with pytest.raises(InputError, match="knots"):
        estimate_light_path(s, chart, cam, knots=(3, 0, 2))
    with pytest.raises(InputError, match="step"):
        estimate_light_path(s, chart, cam, step=0)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(InputError, match="data_weight"):
            estimate_light_path(s, chart, cam, data_weight=bad)
    for bad in (-0.1, 1.0, np.nan):
        with pytest.raises(InputError, match="init_share"):
            estimate_light_path(s, chart, cam, init_share=bad)


def test_light_path_flags_a_bad_fit(small_capture, fit):
    # the readings of two tiles swapped (a wrong chart file): no path explains them, and the
    # estimate says so instead of raising (the caller falls back to the paper's path)
    cam, _ = fit
    s, chart = small_capture.samples, small_capture.chart
    names = list(s.tile_names)
    i, k = names.index("chrome"), names.index("gold-metallic-paint")
    tiles = s.tiles.copy()
    tiles[[i, k]] = tiles[[k, i]]
    est = estimate_light_path(dataclasses.replace(s, tiles=tiles), chart, cam, step=4,
                              knots=(6, 3, 3), fit_roughness=None)  # fmt: skip
    assert not est.converged
    assert est.reason
    assert not est.ok


def test_light_path_several_passes(small_capture, fit):
    # two passes (here the same sweep twice): each is fitted on its own and the columns are
    # concatenated in the samples' order
    cam, _ = fit
    s, chart = small_capture.samples, small_capture.chart
    T = s.n_frames
    twice = dataclasses.replace(
        s,
        tiles=np.concatenate([s.tiles, s.tiles], axis=1),
        tiles_saturated=np.concatenate([s.tiles_saturated, s.tiles_saturated], axis=1),
        frame_indices=np.r_[s.frame_indices, s.frame_indices + T],
        pass_ids=np.r_[np.zeros(T, np.int32), np.ones(T, np.int32)],
    )
    two = estimate_light_path(twice, chart, cam, step=4, knots=(6, 3, 3), fit_roughness=None)
    assert two.ends.shape == (2 * T, 2, 3) and two.exposure_ratio.shape == (2 * T, 3)
    assert two.x_center_mm.shape == (2,)
    np.testing.assert_allclose(two.ends[T:], two.ends[:T], atol=1e-6)
    np.testing.assert_allclose(two.exposure_ratio[T:], two.exposure_ratio[:T], rtol=1e-6)
    # the path is a sensible one (the coarse options of this test: a few mm in y)
    ey, _ = path_errors(two, np.concatenate([small_capture.ends_gt] * 2))
    assert np.sqrt(np.mean(ey**2)) < 30.0


def test_highlight_frames_with_a_share_keep_the_strongest():
    """The initialisation's highlight times: a tile with no clear rise is dropped; with
    ``share`` only the tiles rising by that share of the strongest one's are kept, the same
    centroids (share 0: every clear one, in order)."""
    from pocketrefl.geometry.light import _highlight_frames

    T = 200
    t = np.arange(T)
    base = 0.05
    rises = [10.0, 2.0, 0.5, 0.001]  # the last: under 5 % of its baseline
    centres = [50, 90, 130, 170]
    u = np.stack(
        [
            base + a * np.exp(-0.5 * ((t - c) / 3.0) ** 2)
            for a, c in zip(rises, centres, strict=True)
        ]
    )
    u = np.repeat(u[:, :, None] / 3, 3, axis=2)
    valid = np.ones((4, T), bool)
    keep, frames = _highlight_frames(u, valid, [0, 1, 2, 3])
    assert keep == [0, 1, 2]
    np.testing.assert_allclose(frames, centres[:3], atol=1e-6)
    keep, frames = _highlight_frames(u, valid, [0, 1, 2, 3], 0.1)
    assert keep == [0, 1]  # 0.5 < 0.1 x 10
    np.testing.assert_allclose(frames, centres[:2], atol=1e-6)
