"""The fused calibration kernel and the refactored Eq. 7 / repair kernels against the previous
numpy definitions, bit for bit, on random inputs (zero rows, all-saturated rows, invalid frames,
short sequences)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from pocketrefl._shared.errors import InputError, ShapeError
from pocketrefl.calibrate import calibrate, fill_invalid_frames, normalize_robust
from pocketrefl.calibrate._kernels import _fit_gaussian
from pocketrefl.calibrate.calibrate import LAMBERTIAN_FLOOR, repair_saturated
from pocketrefl.capture.sample import LightOff, Samples


# --- slow references: the definitions before the fused kernel ---------------------------------
def ref_normalize(x, valid, n):
    """Eq. 7 as the kernel did it before: full sort, extremes summed in sorted order."""
    x = np.asarray(x, np.float32)
    out = np.zeros(x.shape, np.float32)
    for i in range(x.shape[0]):
        v = np.sort(x[i][valid[i] & np.isfinite(x[i])].astype(np.float64))
        if v.size == 0:
            continue
        k = min(n, v.size)
        lo = hi = 0.0
        for j in range(k):
            lo += float(v[j])
            hi += float(v[v.size - 1 - j])
        lo /= k
        hi /= k
        rng = hi - lo
        if not (rng > 1e-12 and rng > 1e-6 * max(abs(hi), abs(lo))):
            continue
        inv = 1.0 / rng
        fin = np.isfinite(x[i])
        out[i] = np.where(fin, (x[i].astype(np.float64) - lo) * inv, 0.0).astype(np.float32)
    return out


@numba.njit(cache=False)
def old_repair_rows(x, sat, n_side, max_gain, out):
    """The row loop of ``_kernels.repair_rows`` before the per-row refactor, verbatim."""
    N, T = x.shape
    for i in range(N):
        ts = np.empty(2 * n_side, dtype=np.float64)
        ys = np.empty(2 * n_side, dtype=np.float64)
        for t in range(T):
            out[i, t] = x[i, t]
        t = 0
        while t < T:
            if not sat[i, t]:
                t += 1
                continue
            a = t
            while t < T and sat[i, t]:
                t += 1
            b = t  # run is [a, b)
            top = 0.0
            for j in range(a, b):
                v = x[i, j]
                if np.isfinite(v) and v > top:
                    top = v
            m = 0
            nl = 0
            j = a - 1
            while j >= 0 and nl < n_side and not sat[i, j]:
                v = x[i, j]
                if np.isfinite(v) and v > 0.0:
                    ts[m] = j
                    ys[m] = v
                    m += 1
                nl += 1
                j -= 1
            left = m
            nr = 0
            j = b
            while j < T and nr < n_side and not sat[i, j]:
                v = x[i, j]
                if np.isfinite(v) and v > 0.0:
                    ts[m] = j
                    ys[m] = v
                    m += 1
                nr += 1
                j += 1
            right = m - left
            if m < 3 or (left > 0 and right > 0 and (left < 2 or right < 2)):
                continue
            if left == 0 and right == 0:
                continue
            tc = 0.5 * (a + b - 1)
            sc = 0.5 * (b - a) + n_side
            ok, amp, mu, sigma = _fit_gaussian(ts, ys, m, tc, sc)
            if not ok:
                continue
            span = max(b - a, 1)
            lo_mu = a - 1 - 0.5 * span
            hi_mu = b + 0.5 * span
            if left == 0:
                lo_mu = -np.inf  # the peak may lie before the sequence start
            if right == 0:
                hi_mu = np.inf
            if not (lo_mu <= mu <= hi_mu):
                continue
            cap = max_gain * top if top > 0.0 else np.inf
            for j in range(a, b):
                f = amp * np.exp(-((j - mu) ** 2) / (2.0 * sigma * sigma))
                if f > cap:
                    f = cap
                v = x[i, j]
                if not np.isfinite(v):
                    v = 0.0
                out[i, j] = f if f > v else v


def ref_calibrate_target(samples, floor=LAMBERTIAN_FLOOR, n=10, n_side=15, off_scale=None):
    """(partial, calibrated, valid, match) of the target as calibrate() computed them before."""
    with np.errstate(over="ignore", invalid="ignore"):
        return _ref_calibrate_target(samples, floor, n, n_side, off_scale)


def _ref_calibrate_target(samples, floor, n, n_side, off_scale):
    lamb = samples.lambertian_index
    k = np.ones(samples.tiles.shape[1:], np.float32) if off_scale is None else off_scale
    k = k.astype(np.float32)
    off_t = np.multiply(samples.light_off.tiles[:, None, :], k[None], dtype=np.float32)
    tiles_partial = np.subtract(samples.tiles, off_t, dtype=np.float32, casting="unsafe")
    np.maximum(tiles_partial, 0.0, out=tiles_partial)
    off = np.multiply(samples.light_off.target[:, None, :], k[None], dtype=np.float32)
    partial = np.subtract(samples.target, off, dtype=np.float32, casting="unsafe")
    np.maximum(partial, 0.0, out=partial)
    lam = tiles_partial[lamb]
    ok = np.all(np.isfinite(lam) & (lam >= floor), axis=-1)
    fv = ok & ~samples.tiles_saturated[lamb]
    cal = np.zeros(partial.shape, np.float32)
    safe = np.where(ok[:, None], lam, np.float32(1.0))
    np.divide(partial, safe, out=cal, where=np.broadcast_to(ok[:, None], lam.shape))
    cal[:, ~fv] = 0.0
    lum = (cal[..., 0] + cal[..., 1] + cal[..., 2]) * np.float32(1.0 / 3.0)
    valid = ~samples.target_saturated & fv[None, :] & np.isfinite(lum)
    lum = np.where(np.isfinite(lum), lum, np.float32(0.0))
    lum = fill_invalid_frames(lum, fv)
    rep = np.empty_like(lum)
    old_repair_rows(
        np.ascontiguousarray(lum),
        np.ascontiguousarray(samples.target_saturated & fv).astype(np.uint8),
        n_side,
        10.0,
        rep,
    )
    rep = np.where(np.isfinite(rep), rep, np.float32(0.0))
    match = ref_normalize(rep, np.broadcast_to(fv, rep.shape), n)
    return partial, cal, valid, match, fv


def _samples(rng, P, T, *, dark=(), lam_clipped=(), scale=1.0):
    """Random samples: 2 tiles (Lambertian, a lit specular one), P texels, T frames."""
    target = (rng.random((P, T, 3)) * scale).astype(np.float32)
    sat = rng.random((P, T)) < 0.15
    if P >= 4:
        target[0] = 0.0  # a zero row
        sat[1] = True  # an all-saturated row
        target[2] = 1.0  # flat at the top
        sat[2] = True
        target[3, :, 1] = 3e38  # a channel near overflow: infinite calibrated values
    lam = (0.2 + rng.random((T, 3))).astype(np.float32)
    lam[list(dark)] = 1e-5
    tiles = np.stack([lam, (0.1 + rng.random((T, 3))).astype(np.float32)])
    tsat = np.zeros((2, T), bool)
    tsat[0, list(lam_clipped)] = True
    off_t = (0.05 * rng.random((P, 3))).astype(np.float32)
    off_c = np.zeros((2, 3), np.float32)
    tiles = tiles + off_c[:, None]
    return Samples(
        target=target,
        target_saturated=sat,
        tiles=tiles,
        tiles_saturated=tsat,
        light_off=LightOff(0, False, off_t, off_c),
        frame_indices=np.arange(1, T + 1),
        pass_ids=np.zeros(T, np.int32),
        passes=[],
        resolution=(1, P),
        size_mm=np.array([10.0, 10.0]),
        target_homography=np.eye(3),
        chart_homography=np.eye(3),
        tile_names=["lambertian", "gloss"],
        tile_roles=["lambertian", "specular"],
        lambertian_index=0,
        tile_pixel_counts=np.array([10, 10]),
        image_shape=(10, 10),
        max_code=255,
        saturation_level=254,
    )


def _same(a, b):
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


CASES = [
    # (P, T, dark frames, Lambertian-clipped frames)
    (37, 1, (), ()),
    (5, 2, (), (0,)),
    (9, 3, (0,), ()),
    (70, 40, (), ()),
    (70, 40, (0, 1, 17, 39), (5, 6, 7)),
    (130, 200, tuple(range(0, 200, 9)), (100, 101, 102, 103)),
    (3, 60, tuple(range(30)), ()),  # invalid head: held from the first valid frame
    (65, 61, tuple(range(31, 61)), ()),  # invalid tail: held from the last valid frame
]


@pytest.mark.parametrize(("P", "T", "dark", "clipped"), CASES)
def test_fused_calibration_equals_old_definitions(P, T, dark, clipped):
    rng = np.random.default_rng(P * 1000 + T)
    smp = _samples(rng, P, T, dark=dark, lam_clipped=clipped)
    cal = calibrate(smp)
    partial, target, valid, match, fv = ref_calibrate_target(smp)
    assert _same(cal.frame_valid, fv)
    assert _same(cal.target_partial, partial)
    assert _same(cal.target, target)
    assert _same(cal.target_valid, valid)
    assert _same(cal.target_match, match)


@pytest.mark.parametrize(("P", "T", "dark", "clipped"), CASES[2:5])
def test_fused_calibration_with_off_scale(P, T, dark, clipped):
    """A per-frame light-off scale k(t) (the exposure-aware subtraction) in the fused kernel is
    the numpy chain with ``off * k`` subtracted; k = 1 is bit for bit the plain Eq. 5."""
    rng = np.random.default_rng(P + T)
    smp = _samples(rng, P, T, dark=dark, lam_clipped=clipped)
    smp.light_off.target[:] = 0.3 * rng.random(smp.light_off.target.shape)
    smp.light_off.tiles[:] = 0.1 * rng.random(smp.light_off.tiles.shape)
    k = rng.uniform(0.3, 2.0, (T, 3)).astype(np.float32)
    cal = calibrate(smp, off_scale=k)
    partial, target, valid, match, fv = ref_calibrate_target(smp, off_scale=k)
    assert _same(cal.frame_valid, fv) and _same(cal.target_partial, partial)
    assert _same(cal.target, target) and _same(cal.target_valid, valid)
    assert _same(cal.target_match, match)
    plain = calibrate(smp)
    assert not np.array_equal(plain.target, cal.target)  # the scale reached the kernel
    ones = calibrate(smp, off_scale=np.ones((T, 3)))
    assert _same(ones.target, plain.target) and _same(ones.tiles, plain.tiles)


def test_off_scale_is_checked():
    rng = np.random.default_rng(1)
    smp = _samples(rng, 5, 8)
    with pytest.raises(ShapeError, match="off_scale"):
        calibrate(smp, off_scale=np.ones((7, 3)))
    with pytest.raises(InputError, match="finite and positive"):
        calibrate(smp, off_scale=np.full((8, 3), np.nan))


def test_fused_calibration_with_peaks_and_clipped_runs():
    """Gaussian peaks clipped in runs (the repair fits), with a few dark frames."""
    rng = np.random.default_rng(7)
    P, T = 48, 150
    smp = _samples(rng, P, T, dark=(3, 80), lam_clipped=(90,))
    t = np.arange(T)
    mu = rng.uniform(20, 130, P)
    sig = rng.uniform(3, 12, P)
    g = np.exp(-0.5 * ((t[None] - mu[:, None]) / sig[:, None]) ** 2)
    g = 0.02 + 1.5 * g * (1 + 0.01 * rng.standard_normal((P, T)))
    smp.target[:] = np.minimum(g, 0.9)[..., None].astype(np.float32)
    smp.target_saturated[:] = g >= 0.9
    cal = calibrate(smp)
    partial, target, valid, match, _ = ref_calibrate_target(smp)
    assert _same(cal.target_partial, partial) and _same(cal.target, target)
    assert _same(cal.target_valid, valid) and _same(cal.target_match, match)
    assert (cal.target_match > 1.05).any()  # some runs were repaired above the clip


def test_fused_calibration_float64_input_and_n():
    rng = np.random.default_rng(3)
    smp = _samples(rng, 20, 30, dark=(4,))
    smp.target = smp.target.astype(np.float64) * 1.0001
    for n, n_side in ((1, 2), (3, 5), (50, 15)):
        cal = calibrate(smp, n=n, n_side=n_side)
        partial, target, valid, match, _ = ref_calibrate_target(smp, n=n, n_side=n_side)
        assert _same(cal.target_partial, partial) and _same(cal.target, target)
        assert _same(cal.target_valid, valid) and _same(cal.target_match, match)


def test_fused_kernel_with_no_valid_frame():
    """calibrate() refuses such captures earlier; the kernel still gives zeros."""
    from pocketrefl.calibrate.calibrate import _calibrate_target

    rng = np.random.default_rng(0)
    seq = rng.random((6, 9, 3)).astype(np.float32)
    lam = np.ones((9, 3), np.float32)
    fv = np.zeros(9, bool)
    sat = rng.random((6, 9)) < 0.5
    k = np.ones((9, 3), np.float32)
    p, c, v, m = _calibrate_target(seq, np.zeros((6, 3)), k, lam, fv, sat, n=10, n_side=15)
    assert _same(p, seq) and not c.any() and not v.any() and not m.any()


# --- the refactored row kernels -----------------------------------------------------------------
@pytest.mark.parametrize("T", [1, 2, 5, 11, 64, 300])
def test_normalize_rows_equals_full_sort(T):
    rng = np.random.default_rng(T)
    x = rng.standard_normal((40, T)).astype(np.float32)
    x[::3] = np.round(x[::3] * 2) / 2  # many ties
    x[1] = 0.0
    x[2, ::4] = np.nan
    x[3, ::5] = np.inf
    x[4] = -0.0
    valid = rng.random((40, T)) < 0.7
    valid[5] = False
    for n in (1, 3, 10, T + 2):
        got = normalize_robust(x, n=n, valid=valid)
        assert _same(got, ref_normalize(x, valid, n))


@pytest.mark.parametrize("T", [1, 3, 30, 200])
def test_repair_rows_equals_old_kernel(T):
    rng = np.random.default_rng(10 + T)
    t = np.arange(T)
    x = np.exp(-0.5 * ((t[None] - rng.uniform(0, T, (30, 1))) / rng.uniform(2, 9, (30, 1))) ** 2)
    x = (x * rng.uniform(0.5, 2, (30, 1)) + 0.01 * rng.random((30, T))).astype(np.float32)
    sat = x > 0.6
    sat[0] = True
    sat[1] = False
    sat[2, ::2] = True
    x[3, ::7] = 0.0
    for n_side in (2, 5, 15):
        want = np.empty_like(x)
        old_repair_rows(x, sat.astype(np.uint8), n_side, 10.0, want)
        want = np.where(np.isfinite(want), want, np.float32(0.0))
        assert _same(repair_saturated(x, sat, n_side=n_side), want)


def test_keep_partial_false_changes_nothing_else():
    """``keep_partial=False`` drops r̃ and leaves every other output bit-identical."""
    smp = _samples(np.random.default_rng(7), P=37, T=41)
    a = calibrate(smp)
    b = calibrate(smp, keep_partial=False)
    assert b.target_partial is None and a.target_partial is not None
    for name in ("target", "target_valid", "target_match", "tiles", "tiles_match", "frame_valid"):
        assert _same(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("P, T, dark, lam_clipped", CASES)
def test_scale_and_overwrite_match_the_product_after(P, T, dark, lam_clipped):
    """``scale`` = ``cal.target *= scale; cal.tiles *= scale`` afterwards, bit for bit, and the
    rest unscaled; ``overwrite`` writes the same r̄ over ``samples.target`` (no new array)."""
    rng = np.random.default_rng(P * 1000 + T)
    smp = _samples(rng, P, T, dark=dark, lam_clipped=lam_clipped)
    d = np.array([0.81, 0.79, 0.73], np.float32)
    want = calibrate(smp, keep_partial=False)
    want.target *= d
    want.tiles *= d
    got = calibrate(smp, keep_partial=False, scale=d)
    linear = smp.target.copy()
    over = calibrate(smp, scale=d, overwrite=True)
    assert over.target is smp.target  # written in place
    for c in (got, over):
        for name in (
            "target", "target_valid", "target_match", "tiles", "tiles_partial", "tiles_valid",
            "tiles_match", "frame_valid",
        ):  # fmt: skip
            assert _same(getattr(c, name), getattr(want, name)), name
    # the partial sequences of an overwriting call still come from the linear samples
    smp.target = linear
    assert _same(over.target_partial, calibrate(smp).target_partial)


def test_overwrite_of_a_read_only_target_allocates():
    smp = _samples(np.random.default_rng(3), P=9, T=12)
    want = calibrate(smp, scale=[2.0, 1.0, 0.5])
    smp.target.flags.writeable = False
    got = calibrate(smp, scale=[2.0, 1.0, 0.5], overwrite=True)
    assert got.target is not smp.target and _same(got.target, want.target)


def test_scale_shape_is_checked():
    from pocketrefl._shared.errors import ShapeError

    smp = _samples(np.random.default_rng(4), P=4, T=5)
    with pytest.raises(ShapeError):
        calibrate(smp, scale=[1.0, 2.0])


def test_a_dark_specular_tile_is_refused_unless_named_unlit():
    """A specular tile that stays dark in every frame is a covered tile or wrong corners
    (check_chart_signal), unless ``unlit`` names it: a light model says the sweep never
    reaches it (the 20 cm target at -1 EV, chrome). Nothing else of the calibration moves."""
    rng = np.random.default_rng(11)
    smp = _samples(rng, 5, 8)
    lit = calibrate(smp)
    dark = Samples(**{**smp.__dict__, "tiles": smp.tiles.copy()})
    dark.tiles[1] = 0.0
    with pytest.raises(InputError, match="'gloss' never lights up"):
        calibrate(dark)
    cal = calibrate(dark, unlit=["gloss"])
    assert _same(cal.target, lit.target) and _same(cal.target_valid, lit.target_valid)
    assert not cal.tiles[1].any()
    with pytest.raises(InputError, match="'gloss' never lights up"):
        calibrate(dark, unlit=["lambertian"])  # only the named tile may stay dark
