"""render_points against brute-force integration along the tube (many-point midpoint rule)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from pocketrefl._shared.errors import InputError, ShapeError
from pocketrefl.chart import load_chart
from pocketrefl.geometry import render_points
from pocketrefl.geometry.light import ends_from_path
from pocketrefl.geometry.render import SKIP_TOL

CHART = load_chart()
# the sharpest, a medium and the broadest specular reference of the default chart
_SPEC = sorted(CHART.specular, key=lambda t: t.brdf.pack()[7])
TILES = [_SPEC[0], _SPEC[len(_SPEC) // 2], _SPEC[-1]]
PARAMS = np.stack([t.brdf.pack() for t in TILES])
EYE = np.array([47.5, 400.0, 500.0])


def naive_render(point, eye, ends, brdfs, n=100_000):
    """E = ∫ sinψ cosθ / r² dl and S_j = ∫ ρ_s,j(wi, wo) cosθ sinψ / r² dl (I0 = 1) by the
    midpoint rule with ``n`` points along each segment; ρ_s from ``BRDF.eval_specular``."""
    x = np.array([point[0], point[1], 0.0])
    wo = (eye - x) / np.linalg.norm(eye - x)
    E = np.empty(len(ends))
    S = np.empty((len(brdfs), len(ends), 3))
    u = (np.arange(n) + 0.5) / n
    for t, (p0, p1) in enumerate(ends):
        axis = p1 - p0
        length = np.linalg.norm(axis)
        a = axis / length
        v = p0[None] + u[:, None] * axis[None] - x[None]
        r = np.linalg.norm(v, axis=1)
        wi = v / r[:, None]
        sin_psi = np.linalg.norm(np.cross(a[None], wi), axis=1)
        cos_t = np.clip(wi[:, 2], 0.0, None)
        dl = length / n
        g = sin_psi * cos_t / r**2 * dl
        E[t] = g.sum()
        for j, b in enumerate(brdfs):
            f = b.eval_specular(wi, np.broadcast_to(wo, wi.shape))
            S[j, t] = (f * g[:, None]).sum(axis=0)
    return E, S


@settings(max_examples=8, deadline=None, phases=[Phase.explicit, Phase.generate])
@given(
    px=st.floats(-50.0, 140.0),
    py=st.floats(-50.0, 50.0),
    xc=st.floats(20.0, 80.0),
    z=st.floats(700.0, 1300.0),
    yaw=st.floats(-0.1, 0.1),
)
def test_render_points_matches_brute_force(px, py, xc, z, yaw):
    # tube positions around the point's mirror position (y_L = 3 Y - 800 at z = 1000): the
    # sharp highlights are inside the sampled range
    y = np.linspace(3 * py - 900.0, 3 * py - 700.0, 9)
    ends = ends_from_path(xc, y, np.full(9, z), np.full(9, yaw), 600.0)
    E, S = render_points(np.array([[px, py]]), EYE, ends, PARAMS)
    assert E.shape == (1, 9) and S.shape == (1, len(TILES), 9, 3)
    assert E.dtype == np.float64 and S.dtype == np.float64
    E_ref, S_ref = naive_render((px, py), EYE, ends, [t.brdf for t in TILES])
    np.testing.assert_allclose(E[0], E_ref, rtol=1e-4)
    for j in range(len(TILES)):
        # the kernel skips a highlight whose peak integrand x span is below SKIP_TOL
        atol = 1e-3 * S_ref[j].max() + 2 * SKIP_TOL
        np.testing.assert_allclose(S[0, j], S_ref[j], rtol=1e-3, atol=atol)


def test_render_points_highlight_peak_and_blocks():
    # a sharp tile's highlight (chrome-like, m ~ 0.01) at full resolution of the sweep: the
    # peak and its neighbours agree with brute force, and blocks of points give the same
    pts = np.array([[0.0, 0.0], [30.0, 10.0], [100.0, -20.0]])
    y = np.linspace(-860.0, -740.0, 31)
    ends = ends_from_path(47.5, y, np.full(31, 1000.0), np.zeros(31), 600.0)
    E, S = render_points(pts, EYE, ends, PARAMS[:1])
    E_ref, S_ref = naive_render(pts[0], EYE, ends, [TILES[0].brdf])
    np.testing.assert_allclose(E[0], E_ref, rtol=1e-4)
    np.testing.assert_allclose(S[0, 0], S_ref[0], rtol=1e-3, atol=1e-3 * S_ref[0].max())
    # the highlight peaks inside the sampled range
    peak = int(np.argmax(S_ref[0].sum(-1)))
    assert 5 < peak < 25 and S_ref[0, 0].sum() < 0.1 * S_ref[0, peak].sum()
    E1, S1 = render_points(pts[1:], EYE, ends, PARAMS[:1])
    np.testing.assert_array_equal(E1, E[1:])
    np.testing.assert_array_equal(S1, S[1:])


def test_render_points_irradiance_only():
    ends = ends_from_path(47.5, np.linspace(-900, 0, 5), np.full(5, 1000.0), np.zeros(5), 600.0)
    E, S = render_points(np.zeros((4, 2)), EYE, ends, PARAMS, irradiance_only=True)
    E2, _ = render_points(np.zeros((4, 2)), EYE, ends, PARAMS)
    np.testing.assert_array_equal(E, E2)
    assert S.shape == (4, 0, 5, 3)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        (dict(points=np.full((2, 2), np.nan)), "points"),
        (dict(points=np.zeros((2, 3))), "points"),
        (dict(eye=np.array([0.0, 0.0, -1.0])), "eye"),
        (dict(ends=np.zeros((3, 2, 3))), "ends"),
        (dict(ends=np.zeros((3, 3))), "ends"),
        (dict(brdf_params=np.full((1, 24), np.nan)), "brdf_params"),
    ],
)
def test_render_points_bad_input(kw, field):
    ends = ends_from_path(47.5, np.linspace(-900, 0, 3), np.full(3, 1000.0), np.zeros(3), 600.0)
    args = dict(points=np.zeros((2, 2)), eye=EYE, ends=ends, brdf_params=PARAMS)
    args.update(kw)
    with pytest.raises((InputError, ShapeError), match=field):
        render_points(args["points"], args["eye"], args["ends"], args["brdf_params"])
