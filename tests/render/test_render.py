"""The renderer (pocketrefl.render.renderer) against a slow Python reference and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from render_naive import env_light, point_light, render_naive, tube_light
from tiny_svbrdf import random_svbrdf, shipped_packed, uniform_svbrdf, unit

from pocketrefl import InputError
from pocketrefl.render import _kernels as K
from pocketrefl.render.lights import Environment, PointLight, TubeLight, sky
from pocketrefl.render.renderer import render, write_image
from pocketrefl.render.scene import Camera, default_camera, make_surface
from pocketrefl.svbrdf._kernels import _to_frame


def _camera(surface, w=12, h=10):
    return default_camera(surface, w, h)


@pytest.mark.parametrize("kind", ["plane", "cylinder", "sphere"])
@pytest.mark.parametrize("normal", [False, True])
def test_point_light_matches_reference(kind, normal):
    """Kernel = per-pixel Python (split lobes, own rotation) on a tiny image."""
    sv = random_svbrdf(ry=6, rx=5, k=3, normal=normal, seed=3)
    surf = make_surface(kind, sv.size_mm)
    cam = _camera(surf)
    light = PointLight((40.0, -120.0, 260.0), 1e5)
    got = render(sv, surface=kind, light=light, camera=cam)
    want = render_naive(sv, surf, cam, point_light(light.position_mm, light.intensity))
    assert np.count_nonzero(want.sum(2)) > 10
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-12)


@pytest.mark.parametrize("kind", ["plane", "sphere"])
def test_tube_light_matches_brute_force_quadrature(kind):
    """Closed-form diffuse + mirror-point quadrature = a 20,000-node midpoint rule."""
    sv = random_svbrdf(ry=4, rx=4, k=2, normal=True, seed=5)
    surf = make_surface(kind, sv.size_mm)
    cam = _camera(surf, 6, 5)
    tube = TubeLight((10.0, -250.0, 350.0), (1.0, 0.2, 0.0), 500.0, 2500.0)
    got = render(sv, surface=kind, light=tube, camera=cam)
    p0, a = tube.segment()
    want = render_naive(sv, surf, cam, tube_light(p0, a, tube.length_mm, tube.intensity))
    assert np.count_nonzero(want.sum(2)) > 5
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-9)


def test_lambertian_plane_under_point_light_closed_form():
    """L = albedo/π · I cos θ / r² (irradiance of a point source, inverse-square law)."""
    albedo, intensity, pos = 0.5, 2e5, np.array([30.0, -40.0, 300.0])
    sv = uniform_svbrdf(albedo)
    surf = make_surface("plane", sv.size_mm)
    cam = Camera([0.0, 0.0, 400.0], [0.0, 0.0, 0.0], 16, 16, 20.0)
    img = render(sv, light=PointLight(tuple(pos), intensity), camera=cam).reshape(-1, 3)
    d = cam.rays()
    t = surf.intersect(cam.eye, d)
    hit = np.isfinite(t)
    p = cam.eye + t[hit, None] * d[hit]
    w = pos - p
    r2 = np.sum(w * w, axis=1)
    want = albedo / np.pi * intensity * (w[:, 2] / np.sqrt(r2)) / r2
    assert hit.sum() > 100
    np.testing.assert_allclose(img[hit], np.repeat(want[:, None], 3, 1), rtol=1e-9)
    np.testing.assert_array_equal(img[~hit], 0)


@pytest.mark.parametrize("kind", ["plane", "sphere"])
def test_white_furnace_lambertian(kind):
    """Albedo 1 in a constant environment L: every surface pixel reflects exactly L."""
    sv = uniform_svbrdf(1.0)
    env = Environment.from_image(np.full((16, 32, 3), 0.7))
    img = render(sv, surface=kind, light=env, width=12, height=12)
    np.testing.assert_allclose(img, 0.7, rtol=1e-6)


def test_specular_furnace_at_normal_view():
    """A lobe alone (s = 1) under L = 1 seen along the normal reflects ∫ b(i, n) cos = 1 (Eq. 2)."""
    sv = uniform_svbrdf(0.0, 1.0, lobe=4)
    env = Environment.from_image(np.ones((16, 32, 3)), samples=1024)
    cam = Camera([0.0, 0.0, 5000.0], [0.0, 0.0, 0.0], 3, 3, 0.2)
    img = render(sv, light=env, camera=cam)
    np.testing.assert_allclose(img, 1.0, rtol=0.02)


def test_environment_matches_brute_force_sum():
    """SH diffuse + sampled lobes ≈ the sum over the map's texels, for a smooth sky
    (L = a + b z: order-1, so the SH irradiance is exact and only sampling noise remains).
    Rough chart lobes only (packed roughness ≥ 0.15), which a 64 × 128 texel sum resolves."""
    rough = np.flatnonzero(shipped_packed()[:, 7] >= 0.15)
    sv = random_svbrdf(ry=4, rx=4, k=2, seed=7, lobes=rough)
    h = 64
    z = np.cos((np.arange(h) + 0.5) / h * np.pi)
    rad = np.repeat((0.5 + 0.4 * z)[:, None, None] * [[[1.0, 0.8, 0.6]]], 2 * h, axis=1)
    env = Environment.from_image(rad, samples=2048)
    surf = make_surface("sphere", sv.size_mm)
    cam = _camera(surf, 6, 6)
    got = render(sv, surface="sphere", light=env, camera=cam)
    want = render_naive(sv, surf, cam, env_light(rad))
    hit = np.isfinite(surf.intersect(cam.eye, cam.rays())).reshape(6, 6)
    np.testing.assert_allclose(got[hit], want[hit], rtol=0.03)


def test_sh_irradiance_of_a_linear_sky():
    """∫ (a + b ω_z) max(0, n·ω) dω = π a + (2π/3) b n_z (order-1 radiance: SH is exact)."""
    h = 64
    z = np.cos((np.arange(h) + 0.5) / h * np.pi)
    rad = np.repeat((0.6 + 0.5 * z)[:, None, None] * np.ones((1, 1, 3)), 2 * h, axis=1)
    env = Environment.from_image(rad)
    out = np.empty(3)
    for n in unit(np.random.default_rng(0).normal(size=(10, 3))):
        K.sh_irradiance(env.sh, n[0], n[1], n[2], out)
        np.testing.assert_allclose(out, np.pi * 0.6 + 2 * np.pi / 3 * 0.5 * n[2], rtol=1e-3)


def test_from_frame_inverts_to_frame():
    rng = np.random.default_rng(1)
    a, b = np.empty(3), np.empty(3)
    for _ in range(20):
        n = unit(rng.normal(size=3) * [1, 1, 0.5] + [0, 0, 1])
        v = unit(rng.normal(size=3))
        _to_frame(n[0], n[1], n[2], v[0], v[1], v[2], a)
        K.from_frame(n[0], n[1], n[2], a[0], a[1], a[2], b)
        np.testing.assert_allclose(b, v, atol=1e-12)
        K.from_frame(n[0], n[1], n[2], 0.0, 0.0, 1.0, b)
        np.testing.assert_allclose(b, n, atol=1e-12)


@pytest.mark.parametrize("kind", ["plane", "cylinder", "sphere"])
@pytest.mark.parametrize("mapping", ["true", "stretch"])
def test_surface_frames(kind, mapping):
    """Frames are right-handed orthonormal, N is the outward normal, Tx follows x_mm."""
    surf = make_surface(kind, (100.0, 80.0), mapping=mapping)
    cam = default_camera(surf, 24, 24)
    d = cam.rays()
    t = surf.intersect(cam.eye, d)
    hit = np.isfinite(t)
    p = cam.eye + t[hit, None] * d[hit]
    xy, F = surf.frame(p)
    np.testing.assert_allclose(
        np.einsum("nij,nkj->nik", F, F), np.broadcast_to(np.eye(3), F.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(F), 1.0, atol=1e-9)
    assert np.all(np.einsum("ni,ni->n", F[:, 2], cam.eye - p) > 0)  # faces the camera
    eps = 1e-3  # moving along Tx increases x_mm and keeps y_mm
    xy2, _ = surf.frame(p + eps * F[:, 0])
    dxy = xy2 - xy
    assert np.all(dxy[:, 0] > 0)
    np.testing.assert_allclose(dxy[:, 1] / dxy[:, 0], 0.0, atol=0.02)


def test_true_scale_keeps_millimetres():
    """On the cylinder with true mapping, 1 mm along the arc is 1 mm of texture."""
    surf = make_surface("cylinder", (100.0, 80.0), radius_mm=30.0)
    phi = np.array([0.0, 0.5])
    p = np.stack([np.zeros(2), 30 * np.sin(phi), 30 * np.cos(phi)], 1)
    xy, _ = surf.frame(p)
    np.testing.assert_allclose(xy[1, 1] - xy[0, 1], 30 * 0.5)
    sph = make_surface("sphere", (100.0, 100.0))
    q = sph.position(np.array([[50.0, 50.0], [60.0, 50.0]]))
    np.testing.assert_allclose(sph.R * math.acos(q[1] @ q[0] / sph.R**2), 10.0, rtol=1e-9)


def test_write_image(tmp_path):
    img = render(uniform_svbrdf(0.5), light=PointLight(), width=8, height=6)
    write_image(tmp_path / "a.exr", img)
    write_image(tmp_path / "a.png", img, exposure=1.0)
    from pocketrefl.svbrdf.images import read_exr

    np.testing.assert_allclose(read_exr(tmp_path / "a.exr"), img, rtol=1e-6)
    assert (tmp_path / "a.png").stat().st_size > 0
    with pytest.raises(InputError, match="image type"):
        write_image(tmp_path / "a.jpg", img)


def test_bad_input():
    sv = uniform_svbrdf(0.5)
    with pytest.raises(InputError, match="surface"):
        render(sv, surface="torus")
    with pytest.raises(InputError, match="mapping"):
        render(sv, mapping="wrap")
    with pytest.raises(InputError, match="environment"):
        Environment.from_image(np.ones((4, 8)))
    with pytest.raises(InputError, match="intensity"):
        PointLight(intensity=-1.0)
    with pytest.raises(InputError, match="axis"):
        TubeLight(axis=(0.0, 0.0, 0.0))


def test_procedural_sky_is_brightest_at_the_sun():
    s = sky(32, sun_dir=(0.0, 0.0, 1.0))
    assert s[0].mean() > 10 * s[8].mean()
    assert np.all(s[-1] == s[-1, 0])  # uniform ground


def test_cli_render(tmp_path):
    """`pocketrefl render` writes the picture of a saved SVBRDF folder."""
    from click.testing import CliRunner

    from pocketrefl.cli import main
    from pocketrefl.svbrdf import save

    folder = save(random_svbrdf(ry=4, rx=4, k=2), tmp_path / "sv")
    out = tmp_path / "r.png"
    args = ["render", str(folder), "-o", str(out), "--width", "16", "--height", "12"]
    for extra in (
        ["--light", "tube"],
        ["--light", "env", "--samples", "4"],
        ["--surface", "sphere"],
    ):
        res = CliRunner().invoke(main, [*args, *extra, "--no-progress"])
        assert res.exit_code == 0, res.output
        assert out.exists()
    res = CliRunner().invoke(main, [*args, "--light-pos", "1,2"])
    assert res.exit_code == 2 and "three comma-separated" in res.output


@pytest.mark.parametrize("suffix", [".exr", ".hdr"])
def test_load_environment_files(tmp_path, suffix):
    """An equirect written as EXR (OpenEXR) or Radiance HDR (OpenCV) loads as the same sky."""
    import cv2

    from pocketrefl.render.lights import load_environment
    from pocketrefl.svbrdf.images import write_exr

    img = sky(16)
    path = tmp_path / f"sky{suffix}"
    if suffix == ".exr":
        write_exr(path, img)
    else:
        assert cv2.imwrite(str(path), np.ascontiguousarray(img[..., ::-1]))
    env = load_environment(path, samples=8)
    # RGBE shares one exponent per pixel: 8 bits of mantissa relative to the largest channel
    tol = (1e-6 if suffix == ".exr" else 0.01) * img.max(axis=2, keepdims=True)
    assert np.all(np.abs(env.levels[0] - img) <= tol)
    assert env.samples == 8
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(InputError, match="format"):
        load_environment(tmp_path / "a.txt")
    with pytest.raises(InputError, match="not found"):
        load_environment(tmp_path / "missing.exr")
