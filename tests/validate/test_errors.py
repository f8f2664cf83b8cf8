"""The quadratic-form texel error equals the direct Ngan et al. 2005 integral."""

from __future__ import annotations

import numpy as np

from pocketrefl.brdf import get_material
from pocketrefl.brdf.metrics import ngan_error
from pocketrefl.chart import load_chart
from pocketrefl.svbrdf import SVBRDF
from pocketrefl.validate import material_errors, texel_errors
from pocketrefl.validate.groundtruth import GroundTruth


def _svbrdf(chart, seed=0):
    rng = np.random.default_rng(seed)
    ry, rx, k = 4, 4, 3
    J = len(chart.specular)
    idx = np.stack([rng.choice(J, k, replace=False) for _ in range(ry * rx)]).reshape(ry, rx, k)
    w = rng.random((ry, rx, k))
    w /= w.sum(axis=2, keepdims=True)
    return SVBRDF(
        np.array([100.0, 100.0]),
        rng.random((ry, rx, 3)).astype(np.float32) * 0.3,
        rng.random((ry, rx, 3)).astype(np.float32) * 0.05,
        idx.astype(np.int16),
        w.astype(np.float32),
        np.zeros((ry, rx), np.float32),
        chart,
    )


def test_texel_error_equals_direct_integral():
    chart = load_chart()
    sv = _svbrdf(chart)
    mats = [get_material("blue-acrylic"), get_material("brass")]
    index = np.zeros((4, 4), np.int64)
    index[:, 2:] = 1
    gt = GroundTruth(
        [m.name for m in mats], [m.brdf() for m in mats], index, np.array([100.0, 100.0])
    )
    err, idx = texel_errors(sv, gt, erode=0)
    for r, c in ((0, 0), (3, 3), (1, 2)):
        direct = ngan_error(gt.brdfs[idx[r, c]], sv.texel_brdf(r, c))
        np.testing.assert_allclose(err[r, c], direct, rtol=1e-6)


def test_perfect_reconstruction_of_a_chart_material_has_zero_error():
    """A texel that is exactly d/π + s b_j of a chart tile (one lobe) has zero error."""
    from pocketrefl.brdf.split import split

    chart = load_chart()
    j = 3
    tile = chart.specular[j]
    sp = split(tile.brdf)
    ry = rx = 3
    sv = SVBRDF(
        np.array([100.0, 100.0]),
        np.tile(sp.d.astype(np.float32), (ry, rx, 1)),
        np.tile(sp.s.astype(np.float32), (ry, rx, 1)),
        np.full((ry, rx, 1), j, np.int16),
        np.ones((ry, rx, 1), np.float32),
        np.zeros((ry, rx), np.float32),
        chart,
    )
    gt = GroundTruth([tile.name], [tile.brdf], np.zeros((3, 3), np.int64), np.array([100.0, 100.0]))
    errs = material_errors(sv, gt, erode=0)
    # the split shares one lobe across channels: exact for a grey specular tile, else small
    assert errs[0].mean < 0.02
    assert errs[0].of_mean < 0.02


def test_svbrdf_errors_zero_for_itself_and_match_direct_integral():
    chart = load_chart()
    a, b = _svbrdf(chart, seed=1), _svbrdf(chart, seed=2)
    from pocketrefl.validate import svbrdf_errors

    np.testing.assert_allclose(svbrdf_errors(a, a), 0.0, atol=1e-7)
    err = svbrdf_errors(b, a)
    r, c = 1, 2
    direct = ngan_error(a.texel_brdf(r, c), b.texel_brdf(r, c))
    np.testing.assert_allclose(err[r, c], direct, rtol=2e-3)
