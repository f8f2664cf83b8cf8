"""The glTF 2.0 BRDF (closed forms of the spec) and the per-texel PBR fit (pocketrefl.export)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from export_fixtures import GLTF_TILES, gltf_svbrdf, random_svbrdf, unit
from gltf_naive import geometry, gltf_naive
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from pocketrefl import InputError
from pocketrefl.brdf import Fresnel, Microfacet
from pocketrefl.brdf.metrics import quadrature
from pocketrefl.brdf.split import directional_albedo
from pocketrefl.export import PBRFit, fit_pbr, gltf_brdf
from pocketrefl.export.pbr import DIELECTRIC_F0_MAX, f0_to_ior, ior_to_f0


def _dirs(rng, n):
    return (
        unit(rng.normal(size=(n, 3)) * [1, 1, 0.4] + [0, 0, 1]),
        unit(rng.normal(size=(n, 3)) * [1, 1, 0.4] + [0, 0, 1]),
    )


# --- the BRDF against the spec's formulas ---------------------------------------------------


def test_normal_incidence_closed_form():
    """i = o = n: S = 0, D = 1/(π α²), V = 1/4, so ρ = (1 − w max f0) c/π + w f0 / (4π α²)."""
    n = [[0.0, 0.0, 1.0]]
    base, w, r, sc, ior = np.array([0.6, 0.4, 0.2]), 0.7, 0.4, np.array([1.0, 2.0, 0.5]), 1.5
    f0 = 0.04 * sc  # ((1.5 − 1)/(1.5 + 1))² = 0.04 (KHR_materials_ior default)
    want = (1 - w * f0.max()) * base / math.pi + w * f0 / (4 * math.pi * r**4)
    got = gltf_brdf(n, n, base_color=base, metallic=0.0, roughness=r, specular=w,
                    specular_color=sc, ior=ior)  # fmt: skip
    np.testing.assert_allclose(got[0], want, rtol=1e-12)
    metal = gltf_brdf(n, n, base_color=base, metallic=1.0, roughness=r)
    np.testing.assert_allclose(metal[0], base / (4 * math.pi * r**4), rtol=1e-12)


def test_f0_is_clamped_product_of_ior_and_specular_color():
    """KHR_materials_specular: f0 = min(1, ((ior − 1)/(ior + 1))² specularColor)."""
    n = [[0.0, 0.0, 1.0]]
    kw = dict(base_color=(0, 0, 0), metallic=0.0, roughness=0.5, specular=1.0)
    dv = 1 / (4 * math.pi * 0.5**4)
    got = gltf_brdf(n, n, specular_color=(30.0, 2.0, 0.0), ior=1.5, **kw)[0]
    np.testing.assert_allclose(got, [1.0 * dv, 0.08 * dv, 0.0], rtol=1e-12)
    np.testing.assert_allclose(ior_to_f0(1.5), 0.04, rtol=1e-15)
    np.testing.assert_allclose(ior_to_f0(f0_to_ior(0.3)), 0.3, rtol=1e-12)


def test_metal_equals_walter_microfacet_with_height_correlated_smith():
    """A glTF metal is GGX × height-correlated Smith × Schlick(base) / (4 cos cos): the project's
    independent Microfacet model with the same choices must agree to rounding."""
    rng = np.random.default_rng(0)
    wi, wo = _dirs(rng, 500)
    for r, f0 in ((0.1, 1.0), (0.45, 0.7), (1.0, 0.3)):
        ref = Microfacet(
            alpha=r * r,
            distribution="ggx",
            shadowing="height-correlated",
            fresnel=Fresnel("schlick", f0=np.full(3, f0)),
        ).eval(wi, wo)
        got = gltf_brdf(wi, wo, base_color=(f0, f0, f0), metallic=1.0, roughness=r)
        np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_lambertian_when_not_specular():
    """metallic = 0, specular = 0: ρ = base/π everywhere above the horizon, 0 below."""
    rng = np.random.default_rng(1)
    wi, wo = _dirs(rng, 50)
    got = gltf_brdf(wi, wo, base_color=(0.2, 0.5, 0.9), metallic=0.0, roughness=0.3, specular=0.0)
    np.testing.assert_allclose(got, np.tile([0.2, 0.5, 0.9], (50, 1)) / math.pi, rtol=1e-14)
    below = gltf_brdf([[0, 0.6, -0.8]], [[0, 0, 1]], metallic=0.0)
    np.testing.assert_array_equal(below, 0.0)


@pytest.mark.parametrize("roughness", [0.06, 0.2, 0.5, 1.0])
@pytest.mark.parametrize("metallic", [0.0, 1.0])
def test_white_furnace_energy_bound(roughness, metallic):
    """Specular layer of a white material (metal of base 1, or a dielectric of black base with
    specular 1 and f0 = 1): directional albedo ≤ 1 at every view (single scattering loses
    energy, never gains it); a near-smooth one reflects everything at normal view (the GGX lobe
    integrates to 1 as α → 0).

    (A dielectric with a *white* base may exceed 1 at grazing views: the spec weighs the base by
    1 − F(o·h) per light direction, not by the layer's albedo; that is glTF, not a bug.)
    """
    base = (1, 1, 1) if metallic else (0, 0, 0)
    kw = dict(base_color=base, metallic=metallic, roughness=roughness, specular=1.0,
              specular_color=(25, 25, 25))  # fmt: skip
    for theta in (0.0, 40.0, 75.0):
        wo = [math.sin(math.radians(theta)), 0.0, math.cos(math.radians(theta))]
        alb = directional_albedo(lambda i, o: gltf_brdf(i, o, **kw), wo, n=8, n_phi=64)
        assert np.all(alb <= 1.0 + 1e-6), (theta, alb)
        assert np.all(alb > 0.0)
    if roughness == 0.06:
        alb = directional_albedo(lambda i, o: gltf_brdf(i, o, **kw), [0, 0, 1.0], n=8, n_phi=64)
        np.testing.assert_allclose(alb, 1.0, atol=2e-3)


@settings(max_examples=30)
@given(
    seed=st.integers(0, 2**31 - 1),
    r=st.floats(0.06, 1.0),
    m=st.floats(0, 1),
    w=st.floats(0, 1),
    ior=st.floats(1.0, 5.0),
)
def test_kernel_matches_spec_written_reference(seed, r, m, w, ior):
    rng = np.random.default_rng(seed)
    wi, wo = _dirs(rng, 16)
    base, sc = rng.random(3), rng.random(3) * 3
    got = gltf_brdf(wi, wo, base_color=base, metallic=m, roughness=r, specular=w,
                    specular_color=sc, ior=ior)  # fmt: skip
    np.testing.assert_allclose(got, gltf_naive(wi, wo, base, m, r, w, sc, ior), rtol=1e-10)


@settings(max_examples=30)
@given(
    seed=st.integers(0, 2**31 - 1),
    r=st.floats(0.06, 1.0),
    m=st.floats(0, 1),
    w=st.floats(0, 1),
)
def test_reciprocity(seed, r, m, w):
    rng = np.random.default_rng(seed)
    wi, wo = _dirs(rng, 8)
    kw = dict(base_color=rng.random(3), metallic=m, roughness=r, specular=w,
              specular_color=rng.random(3) * 2, ior=1.3 + rng.random())  # fmt: skip
    np.testing.assert_allclose(gltf_brdf(wi, wo, **kw), gltf_brdf(wo, wi, **kw), rtol=1e-12)


# --- the fit ----------------------------------------------------------------------------------


def _direct_error(sv, fit, row, col, q, max_angle=80.0):
    """The Ngan-style error of the fit at one texel, integrated directly on the quadrature."""
    ry, rx = sv.resolution
    uv = np.tile([(col + 0.5) / rx, (row + 0.5) / ry], (len(q), 1))
    ref = sv.eval(uv, q.wi, q.wo)
    est = fit.eval(uv, q.wi, q.wo)
    return _ngan(ref, est, sv.diffuse[row, col] + sv.specular[row, col], q, max_angle)


def _keep(q, max_angle):
    if max_angle is None:
        return np.ones(len(q), bool)
    c = math.cos(math.radians(max_angle))
    return (q.wi[:, 2] >= c) & (q.wo[:, 2] >= c)


def _ngan(ref, est, albedo_at_normal, q, max_angle=80.0):
    """E_N over θ_i, θ_o ≤ max_angle; A_max over the whole hemisphere (views and the normal)."""
    keep = _keep(q, max_angle)
    wc = (q.weights * q.wi[:, 2] ** 2)[keep]
    e2 = np.sum(wc * np.mean((ref[keep] - est[keep]) ** 2, axis=1)) / np.sum(wc)
    a_max = max(q.per_view(ref * q.wi[:, 2:3]).max(), float(np.max(albedo_at_normal)))
    return math.sqrt(e2) / a_max


@pytest.fixture(scope="module")
def gltf_fit():
    sv = gltf_svbrdf()
    return sv, fit_pbr(sv)


def test_round_trip_recovers_gltf_tiles(gltf_fit):
    """Texels whose BRDF IS a glTF metal (a chart tile built as one) come back with its
    roughness and its normal-incidence reflectance, with a fit error at the table floor; a
    Lambertian texel comes back as a pure diffuse base colour."""
    sv, fit = gltf_fit
    for j, (_, r, f0) in enumerate(GLTF_TILES):
        np.testing.assert_allclose(fit.roughness[0, j], r, rtol=2e-3)
        # f0 ≥ 0.6 is beyond any dielectric (f0 ≤ DIELECTRIC_F0_MAX): a metal of base f0
        np.testing.assert_allclose(fit.metallic[0, j], 1.0, atol=2e-3)
        np.testing.assert_allclose(fit.base_color[0, j], f0, atol=2e-3)
        assert fit.fit_error[0, j] < 2e-3
    lam = len(GLTF_TILES)
    np.testing.assert_allclose(fit.base_color[0, lam], [0.5, 0.3, 0.2], atol=1e-4)
    assert fit.metallic[0, lam] < 1e-4 and fit.specular[0, lam] < 1e-4
    assert fit.fit_error[0, lam] < 1e-4


def test_round_trip_eval_matches_svbrdf(gltf_fit):
    sv, fit = gltf_fit
    q = quadrature("coarse")
    for col in range(sv.resolution[1]):
        assert _direct_error(sv, fit, 0, col, q) < 3e-3


@pytest.fixture(scope="module")
def random_fit():
    sv = random_svbrdf(ry=3, rx=4, seed=3)
    return sv, fit_pbr(sv)


@pytest.mark.parametrize("max_angle", [80.0, None])
def test_fit_error_map_is_the_direct_integral(random_fit, max_angle):
    """The error from the Gram tables equals the integral of (ρ_fit − ρ)² over the directions
    the fit uses (θ ≤ 80°, or the whole hemisphere)."""
    sv, fit = random_fit
    if max_angle is None:
        fit = fit_pbr(sv, max_angle_deg=None)
    q = quadrature("coarse")
    direct = np.array(
        [
            [_direct_error(sv, fit, r, c, q, max_angle) for c in range(sv.resolution[1])]
            for r in range(3)
        ]
    )
    np.testing.assert_allclose(fit.fit_error, direct, rtol=1e-2, atol=1e-3)
    s = fit.summary()
    np.testing.assert_allclose(s["fit_error_mean"], direct.mean(), rtol=1e-2, atol=1e-3)
    np.testing.assert_allclose(s["fit_error_max"], direct.max(), rtol=1e-2, atol=1e-3)
    assert s["texels"] == 12 and s["fit_error_p95"] <= s["fit_error_max"]


def test_fit_is_as_good_as_scipy_least_squares(random_fit):
    """Slow reference: scipy's bounded least squares on the full quadrature residuals of the
    spec-written BRDF (IOR 1.5, dielectric f0 ≤ DIELECTRIC_F0_MAX as in the fit), from a
    dielectric and a metal start, finds no better glTF material."""
    sv, fit = random_fit
    q = quadrature("coarse")
    geom = geometry(q.wi, q.wo)
    sq = np.sqrt(q.weights * q.wi[:, 2] ** 2 * _keep(q, 80.0))[:, None]
    row, col = 2, 3
    uv = np.tile([(col + 0.5) / 4, (row + 0.5) / 3], (len(q), 1))
    ref = sv.eval(uv, q.wi, q.wo)

    def model(x):
        return gltf_naive(q.wi, q.wo, x[0:3], x[3], x[4], x[5], x[6:9], 1.5, geom=geom)

    d, s = sv.diffuse[row, col], sv.specular[row, col]
    cap = DIELECTRIC_F0_MAX / 0.04  # the same bound on the dielectric f0 as the fit's
    lo, hi = [0, 0, 0, 0, 0.06, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1, cap, cap, cap]
    best = np.inf
    for x0 in (
        np.r_[d, 0.0, 0.3, 1.0, np.minimum(s / 0.04, cap)],
        np.r_[np.minimum(s, 1), 1.0, 0.3, 1.0, np.ones(3)],
    ):
        res = least_squares(
            lambda x: (sq * (model(x) - ref)).ravel(), x0, bounds=(lo, hi), max_nfev=60
        )
        best = min(best, _ngan(ref, model(res.x), d + s, q))
    assert _direct_error(sv, fit, row, col, q) <= best + 1e-3, best


def test_identical_texels_share_a_cluster_and_a_result():
    sv = random_svbrdf(ry=2, rx=3, seed=5)
    for name in ("diffuse", "specular", "lobe_index", "lobe_weight", "residual"):
        a = getattr(sv, name)
        a[1] = a[0]
    fit = fit_pbr(sv)
    assert fit.info["clusters"] == 3
    for name in ("base_color", "metallic", "roughness", "specular", "fit_error"):
        a = getattr(fit, name)
        np.testing.assert_array_equal(a[1], a[0])


def test_unreconstructed_texels_are_nan_and_left_out():
    sv = random_svbrdf(ry=2, rx=2, seed=6)
    sv.residual[0, 1] = np.nan
    fit = fit_pbr(sv)
    assert np.isnan(fit.fit_error[0, 1]) and np.isfinite(fit.fit_error).sum() == 3
    assert fit.summary()["texels"] == 3


def test_eval_conventions(random_fit):
    """Texel centres give that texel's glTF BRDF; below the horizon is 0; a flat normal map
    changes nothing."""
    sv, fit = random_fit
    rng = np.random.default_rng(7)
    wi, wo = _dirs(rng, 9)
    r, c = 1, 2
    uv = np.tile([(c + 0.5) / 4, (r + 0.5) / 3], (9, 1))
    want = gltf_brdf(wi, wo, base_color=fit.base_color[r, c], metallic=fit.metallic[r, c],
                     roughness=fit.roughness[r, c], specular=fit.specular[r, c],
                     specular_color=fit.specular_color[r, c], ior=fit.ior)  # fmt: skip
    np.testing.assert_allclose(fit.eval(uv, wi, wo), want, rtol=1e-6)
    np.testing.assert_array_equal(fit.eval([[0.5, 0.5]], [[0, 0.6, -0.8]], [[0, 0, 1]]), 0)
    flat = PBRFit(**{**fit.__dict__, "normal": np.tile(np.float32([0, 0, 1]), (3, 4, 1))})
    uv = rng.random((9, 2))
    np.testing.assert_allclose(flat.eval(uv, wi, wo), fit.eval(uv, wi, wo), rtol=1e-12)


def test_maps_are_in_range(random_fit):
    _, fit = random_fit
    for name in ("base_color", "metallic", "specular", "specular_color"):
        a = getattr(fit, name)
        assert a.min() >= 0 and a.max() <= 1, name
    assert fit.roughness.min() >= 0.06 - 1e-6 and fit.roughness.max() <= 1
    assert 1.5 <= fit.ior <= f0_to_ior(DIELECTRIC_F0_MAX) + 1e-9
    assert fit.f0.max() <= DIELECTRIC_F0_MAX + 1e-6


def test_bad_input(random_fit):
    sv, fit = random_fit
    with pytest.raises(InputError, match="SVBRDF"):
        fit_pbr("out/")
    with pytest.raises(InputError, match="quadrature"):
        fit_pbr(sv, quadrature="bogus")
    with pytest.raises(InputError, match="max_angle_deg"):
        fit_pbr(sv, max_angle_deg=120)
    with pytest.raises(InputError, match="finite"):
        fit.eval([[np.nan, 0.5]], [[0, 0, 1]], [[0, 0, 1]])
    with pytest.raises(InputError, match="length"):
        fit.eval([[0.5, 0.5]] * 2, [[0, 0, 1]], [[0, 0, 1]])
    with pytest.raises(InputError, match="roughness"):
        gltf_brdf([[0, 0, 1]], [[0, 0, 1]], roughness=0.0)
