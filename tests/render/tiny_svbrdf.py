"""Tiny SVBRDFs built directly (no capture), shared by the render, viewer and report tests."""

from __future__ import annotations

import numpy as np

from pocketrefl.brdf.split import split
from pocketrefl.chart import load_chart
from pocketrefl.svbrdf import SVBRDF

_CACHE: dict[str, object] = {}


def shipped_chart():
    """The shipped chart, its packed lobes, splits and lobe norms (as ``svbrdf.lobe_norms``),
    computed once per test session."""
    if not _CACHE:
        chart = load_chart()
        splits = {t.name: split(t.brdf) for t in chart.specular}
        _CACHE.update(
            chart=chart,
            packed=np.stack([t.brdf.pack() for t in chart.specular]),
            splits=splits,
            norms=np.array([float(np.sum(splits[t.name].s)) for t in chart.specular]),
        )
    return _CACHE["chart"]


def shipped_split(tile):
    """``brdf.split`` of a tile of the shipped chart (cached)."""
    shipped_chart()
    return _CACHE["splits"][tile.name]


def shipped_packed():
    """The shipped chart's packed specular references (J, 24)."""
    shipped_chart()
    return _CACHE["packed"]


def _svbrdf(**kw):
    """An SVBRDF over the shipped chart with the chart's lobe data already cached."""
    shipped_chart()
    return SVBRDF(chart=_CACHE["chart"], _packed=_CACHE["packed"], _norms=_CACHE["norms"], **kw)


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_svbrdf(ry=6, rx=5, k=3, seed=0, normal=False, size_mm=(100.0, 80.0), lobes=None):
    """An SVBRDF with random d, s, lobes (from ``lobes``, default all) and weights over the
    shipped chart."""
    chart = shipped_chart()
    rng = np.random.default_rng(seed)
    pool = np.arange(len(chart.specular)) if lobes is None else np.asarray(lobes)
    idx = np.stack([rng.choice(pool, k, replace=False) for _ in range(ry * rx)])
    idx = idx.reshape(ry, rx, k)
    w = rng.random((ry, rx, k))
    w /= w.sum(axis=2, keepdims=True)
    n = None
    if normal:
        n = unit(np.dstack([rng.normal(0, 0.2, (ry, rx, 2)), np.ones((ry, rx, 1))]))
        n = n.astype(np.float32)
    return _svbrdf(
        size_mm=np.array(size_mm, float),
        diffuse=(rng.random((ry, rx, 3)) * 0.5).astype(np.float32),
        specular=(rng.random((ry, rx, 3)) * 0.1).astype(np.float32),
        lobe_index=idx.astype(np.int16),
        lobe_weight=w.astype(np.float32),
        residual=rng.random((ry, rx)).astype(np.float32),
        normal=n,
    )


def uniform_svbrdf(diffuse, specular=0.0, lobe=0, ry=4, rx=4, size_mm=(100.0, 100.0)):
    """The same BRDF everywhere: d = ``diffuse``, s = ``specular``, one chart lobe."""
    return _svbrdf(
        size_mm=np.array(size_mm, float),
        diffuse=np.full((ry, rx, 3), diffuse, np.float32),
        specular=np.full((ry, rx, 3), specular, np.float32),
        lobe_index=np.full((ry, rx, 1), lobe, np.int16),
        lobe_weight=np.ones((ry, rx, 1), np.float32),
        residual=np.zeros((ry, rx), np.float32),
    )
