"""The simulator's side of normal recovery: caps, height fields, two sweeps (method.md §7)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pocketrefl._shared.errors import InputError
from pocketrefl.normals.lowfreq import rotate_to_z
from pocketrefl.simulate import Renderer, Scene, default_camera, simulate_capture
from pocketrefl.simulate.bumpy import bumpy_target, two_pass_path
from pocketrefl.simulate.caps import CapRenderer, caps_chart
from pocketrefl.simulate.heightfield import HEIGHTFIELD_METHODS, normal_map, weave
from pocketrefl.simulate.light import LinearLight, segment_irradiance
from pocketrefl.simulate.targets import SVBRDFTarget


@pytest.fixture(scope="module")
def cap_frame():
    """One frame of the chart with caps, rendered with and without the caps."""
    chart = caps_chart()
    sv = bumpy_target("weave", "diffuse", resolution=64, chart=chart)
    scene = Scene(SVBRDFTarget(sv), chart)
    cam = default_camera(scene, 480, 270)
    light = LinearLight(length_mm=1000.0)
    base = Renderer(scene, cam, light, 0.02)
    caps = CapRenderer(base)
    p0 = np.array([scene.x_center - 500.0, -700.0, 1000.0])
    p1 = np.array([scene.x_center + 500.0, -700.0, 1000.0])
    return scene, base, caps, caps.render(p0, p1), p0, p1


def test_lambertian_cap_pixels_are_closed_form(cap_frame):
    scene, base, caps, out, p0, p1 = cap_frame
    sel = caps.cap == 0  # the cap_lambertian cap
    assert caps.n_cap_pixels > 200 and sel.sum() > 100
    k = caps.idx[sel]
    pts = np.c_[base.pts[k], np.zeros(len(k))]
    e = segment_irradiance(pts, caps.nrm[sel], p0, p1, base.light.intensity)
    expect = caps.amb[sel] + 0.8 / math.pi * e[:, None]  # albedo 0.8 (the shipped cap)
    np.testing.assert_allclose(out[k], expect, rtol=2e-6)


def test_specular_cap_pixels_match_brute_force(cap_frame):
    scene, base, caps, out, p0, p1 = cap_frame
    cap = scene.chart.caps[1]
    sel = np.flatnonzero(caps.cap == 1)
    spec = out[caps.idx[sel]].sum(axis=1) - caps.amb[sel].sum(axis=1)
    picks = sel[np.argsort(spec)[-3:]]  # the highlight: where the integral matters most
    m = 40000
    s = (np.arange(m) + 0.5) / m
    q = p0[None] + s[:, None] * (p1 - p0)[None]
    a = (p1 - p0) / np.linalg.norm(p1 - p0)
    dl = np.linalg.norm(p1 - p0) / m
    for j in picks:
        k = caps.idx[j]
        x = np.array([*base.pts[k], 0.0])
        n = caps.nrm[j]
        v = q - x
        r = np.linalg.norm(v, axis=1)
        wi = v / r[:, None]
        sin_psi = np.linalg.norm(np.cross(wi, a), axis=1)
        wo = np.broadcast_to(base.wo[k], wi.shape)
        li, lo = rotate_to_z(wi, np.broadcast_to(n, wi.shape)), rotate_to_z(wo, n[None])
        rho = cap.brdf.eval(li, np.broadcast_to(lo, li.shape))
        cos = np.maximum(wi @ n, 0.0)
        ref = (rho * (cos * base.light.intensity * sin_psi / r**2 * dl)[:, None]).sum(axis=0)
        got = out[k] - caps.amb[j]
        np.testing.assert_allclose(got, ref, rtol=2e-3)


def test_cap_renderer_needs_caps():
    from pocketrefl.simulate import default_chart

    chart = default_chart()
    sv = bumpy_target("weave", "diffuse", resolution=16, chart=caps_chart())
    scene = Scene(SVBRDFTarget(sv), chart)
    base = Renderer(scene, default_camera(scene, 64, 36), LinearLight(), 0.02)
    with pytest.raises(InputError, match="no caps"):
        CapRenderer(base)


def test_weave_normals_closed_form():
    size, res = (100.0, 100.0), (512, 512)
    h = weave(size, res, height_mm=0.25, pitch_mm=6.0)
    n = normal_map(h, size)
    x = (np.arange(512) + 0.5) * 100 / 512
    X, Y = np.meshgrid(x, x)
    k = 2 * np.pi / 6.0
    hx = 0.25 * k * np.cos(k * X) * np.sin(k * Y)
    hy = 0.25 * k * np.sin(k * X) * np.cos(k * Y)
    ref = np.stack([-hx, -hy, np.ones_like(hx)], -1)
    ref /= np.linalg.norm(ref, axis=-1, keepdims=True)
    inner = (slice(1, -1), slice(1, -1))  # one-sided differences at the border
    np.testing.assert_allclose(n[inner], ref[inner], atol=3e-3)


@pytest.mark.parametrize("kind", sorted(HEIGHTFIELD_METHODS))
def test_height_fields_are_seeded_and_moderate(kind):
    f = HEIGHTFIELD_METHODS[kind]
    a = f((100.0, 100.0), (128, 128), 3)
    np.testing.assert_array_equal(a, f((100.0, 100.0), (128, 128), 3))
    tilt = np.degrees(np.arccos(normal_map(a, (100.0, 100.0))[..., 2]))
    assert np.isfinite(tilt).all() and 2.0 < tilt.max() < 25.0


def test_two_pass_path():
    path, passes = two_pass_path(30, 20, x_center=47.5, seed=1)
    assert len(path) == 51 and not path.on[0] and path.on[1:].all()
    assert passes == [
        {"first_frame": 1, "last_frame": 30, "light_motion": "y"},
        {"first_frame": 31, "last_frame": 50, "light_motion": "x"},
    ]
    assert np.all(np.abs(path.axes[1:31, 0]) > 0.99)  # tube along X while it moves along Y
    assert np.all(np.abs(path.axes[31:, 1]) > 0.99)  # tube along Y while it moves along X
    assert np.all(np.diff(path.centers[1:31, 1]) > 0) and np.all(np.diff(path.centers[31:, 0]) > 0)


def test_default_capture_keeps_one_y_pass(tmp_path):
    cap = simulate_capture(tmp_path / "c", width=48, height=27, frames=2, progress=False)
    doc = json.loads((cap / "capture.json").read_text())
    assert doc["passes"] == [{"first_frame": 1, "last_frame": 2, "light_motion": "y"}]


def test_bumpy_target_errors():
    with pytest.raises(InputError, match="height field"):
        bumpy_target("dimples")
    with pytest.raises(InputError, match="material"):
        bumpy_target("weave", "glass")
