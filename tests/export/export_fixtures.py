"""Tiny SVBRDFs built in memory for the export tests (no simulation: fast)."""

from __future__ import annotations

import numpy as np

from pocketrefl.brdf.split import split
from pocketrefl.chart import load_chart
from pocketrefl.chart.spec import chart_from_dict
from pocketrefl.svbrdf import SVBRDF

# glTF-like chart tiles: GGX, height-correlated Smith, Schlick F0 (grey), no diffuse; a glTF
# metal of base colour f0 and roughness r is exactly such a tile (glTF 2.0 Appendix B).
GLTF_TILES = (
    ("ggx-r0.3-f0.9", 0.3, 0.9),
    ("ggx-r0.5-f0.6", 0.5, 0.6),
    ("ggx-r0.15-f0.7", 0.15, 0.7),
)


def gltf_chart():
    """A chart whose specular tiles ARE glTF metals (``GLTF_TILES``)."""
    tiles = [
        {
            "name": "lambert",
            "role": "lambertian",
            "rect_mm": [40, 0, 45, 5],
            "brdf": {"model": "lambert", "albedo": [0.8, 0.8, 0.8]},
        }
    ]
    for i, (name, r, f0) in enumerate(GLTF_TILES):
        tiles.append(
            {
                "name": name,
                "role": "specular",
                "rect_mm": [10 * i, 0, 10 * i + 5, 5],
                "brdf": {
                    "model": "microfacet",
                    "distribution": "ggx",
                    "alpha": r * r,
                    "shadowing": "height-correlated",
                    "fresnel": {"type": "schlick", "f0": [f0, f0, f0]},
                    "diffuse": [0, 0, 0],
                },
            }
        )
    return chart_from_dict(
        {"format": "pocketrefl-chart/1", "name": "gltf-test", "size_mm": [50, 10], "tiles": tiles}
    )


def gltf_svbrdf(chart=None):
    """One texel per glTF tile (d = 0, s = the tile's own s: the SVBRDF IS the tile) and one
    Lambertian texel (d = (0.5, 0.3, 0.2), s = 0). Shape (1, len(GLTF_TILES) + 1)."""
    chart = chart or gltf_chart()
    n = len(GLTF_TILES)
    spec = [split(t.brdf).s for t in chart.specular] + [np.zeros(3)]
    diff = [np.zeros(3)] * n + [np.array([0.5, 0.3, 0.2])]
    idx = np.array([[[j] for j in range(n)] + [[0]]], np.int16)
    w = np.array([[[1.0]] * n + [[0.0]]], np.float32)
    return SVBRDF(
        size_mm=np.array([40.0, 10.0]),
        diffuse=np.array([diff], np.float32),
        specular=np.array([spec], np.float32),
        lobe_index=idx,
        lobe_weight=w,
        residual=np.zeros((1, n + 1), np.float32),
        chart=chart,
    )


def random_svbrdf(ry=4, rx=5, k=3, seed=0, normal=False, chart=None):
    """Random mixtures of the shipped chart's lobes (as tests/svbrdf do)."""
    chart = chart or load_chart()
    rng = np.random.default_rng(seed)
    J = len(chart.specular)
    idx = np.stack([rng.choice(J, k, replace=False) for _ in range(ry * rx)]).reshape(ry, rx, k)
    w = rng.random((ry, rx, k))
    w /= w.sum(axis=2, keepdims=True)
    n = None
    if normal:
        n = np.dstack([rng.normal(0, 0.2, (ry, rx, 2)), np.ones((ry, rx, 1))])
        n = (n / np.linalg.norm(n, axis=2, keepdims=True)).astype(np.float32)
    return SVBRDF(
        size_mm=np.array([100.0, 80.0]),
        diffuse=(rng.random((ry, rx, 3)) * 0.5).astype(np.float32),
        specular=(rng.random((ry, rx, 3)) * 0.1).astype(np.float32),
        lobe_index=idx.astype(np.int16),
        lobe_weight=w.astype(np.float32),
        residual=rng.random((ry, rx)).astype(np.float32),
        chart=chart,
        normal=n,
    )


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
