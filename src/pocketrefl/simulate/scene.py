"""The simulated scene: a flat target, the chart beside it along +X, a dark matte base.

Everything lies in the plane Z = 0 of the world frame (docs/conventions.md): the target centred
at the origin (``x_mm = X + W/2``, ``y_mm = Y + H/2``), the chart's corner (0, 0) at world
``(W/2 + gap, -Hc/2, 0)``, and a Lambertian base of albedo 0.04 everywhere else (also between
the chart's tiles).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..brdf import Lambert
from ..chart import Chart, chart_from_dict
from .markers import MarkerLayer
from .targets import SVBRDFTarget, Target

__all__ = ["Scene", "default_chart", "group_x_center", "BASE_ALBEDO", "DEFAULT_GAP_MM"]

#: Albedo of the dark matte base (docs/conventions.md).
BASE_ALBEDO = 0.04
#: Gap between the target and the chart along X, mm.
DEFAULT_GAP_MM = 10.0

# surface kinds of the material table rows
KIND_BASE, KIND_TARGET, KIND_CHART = 0, 1, 2


def group_x_center(chart_width_mm: float, gap_mm: float = DEFAULT_GAP_MM) -> float:
    """X of the centre of the target + gap + chart group (the target centred on X = 0, the
    chart to its right): half of the gap plus the chart's width, whatever the target's."""
    return 0.5 * (gap_mm + chart_width_mm)


def default_chart() -> Chart:
    """The shipped default chart (``pocketrefl.chart.load_chart()``).

    Until that exists, a 6 × 4 chart of 12 mm tiles in 85 × 55 mm: a Spectralon-like
    Lambertian tile (albedo 0.8) and 23 database materials spread over roughness.
    """
    try:
        from ..chart import load_chart

        return load_chart()
    except (ImportError, InputError, FileNotFoundError):
        return fallback_chart()


def fallback_chart(n_cols: int = 6, n_rows: int = 4, tile_mm: float = 12.0) -> Chart:
    """A stand-in 24-tile chart (see :func:`default_chart`)."""
    size = (85.0, 55.0)
    gx = (size[0] - n_cols * tile_mm) / (n_cols + 1)
    gy = (size[1] - n_rows * tile_mm) / (n_rows + 1)
    try:
        from ..brdf import load_database

        db = [m for m in load_database() if m.descriptor.get("model") != "measured"]
    except ImportError:  # pragma: no cover
        db = []
    n_spec = n_cols * n_rows - 1
    descs: list[tuple[str, dict[str, Any]]] = []
    if db:
        rough = np.array([float(m.descriptor.get("m", m.descriptor.get("alpha", 1.0))) for m in db])
        order = np.argsort(rough)
        pick = order[np.unique(np.linspace(0, len(order) - 1, n_spec).round().astype(int))]
        descs = [(db[i].name, db[i].descriptor) for i in pick]
    while len(descs) < n_spec:
        a = 0.01 * 1.25 ** len(descs)
        descs.append(
            (
                f"ggx-{len(descs)}",
                {
                    "model": "microfacet",
                    "distribution": "ggx",
                    "alpha": a,
                    "fresnel": {"type": "schlick", "f0": [0.05] * 3},
                    "diffuse": [0.1, 0.1, 0.1],
                },
            )
        )
    tiles = []
    k = 0
    for r in range(n_rows):
        for c in range(n_cols):
            x0 = gx + c * (tile_mm + gx)
            y0 = gy + r * (tile_mm + gy)
            rect = [round(x0, 4), round(y0, 4), round(x0 + tile_mm, 4), round(y0 + tile_mm, 4)]
            if k == 0:
                tiles.append(
                    {
                        "name": "spectralon",
                        "role": "lambertian",
                        "rect_mm": rect,
                        "brdf": {"model": "lambert", "albedo": [0.8, 0.8, 0.8]},
                    }
                )
            else:
                name, d = descs[k - 1]
                tiles.append({"name": name, "role": "specular", "rect_mm": rect, "brdf": d})
            k += 1
    return chart_from_dict(
        {
            "format": "pocketrefl-chart/1",
            "name": "simulator-fallback-24",
            "size_mm": list(size),
            "tiles": tiles,
        }
    )


@dataclass
class Scene:
    """The plane Z = 0: target, chart and base, with a material table for the renderer.

    Parameters
    ----------
    target
        The flat target (its ``size_mm`` is W × H): a material-index :class:`Target`, or an
        :class:`SVBRDFTarget`, which takes a single row ``target:svbrdf`` of the material table
        (a black placeholder: the renderer shades those pixels from the SVBRDF's maps).
    chart
        The BRDF chart (analytic tile BRDFs only).
    gap_mm
        Gap between target and chart along X (mm).
    base_albedo
        Albedo of the Lambertian base.
    """

    target: Target | SVBRDFTarget
    chart: Chart
    gap_mm: float = DEFAULT_GAP_MM
    base_albedo: float = BASE_ALBEDO

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gap_mm) and self.gap_mm >= 0):
            raise InputError("gap_mm must be >= 0", field="gap_mm", value=self.gap_mm)
        # printed ArUco markers (simulate/markers.py); None keeps the table and frames as before
        self.markers = MarkerLayer.from_chart(self.chart, self.chart_origin, self.target_origin)
        self._packed, self._names, self._kinds = self._table()

    # geometry ------------------------------------------------------------------------------
    @property
    def target_origin(self) -> NDArray[np.float64]:
        """World XY of the target's (0, 0) corner."""
        w, h = self.target.size_mm
        return np.array([-w / 2, -h / 2])

    @property
    def chart_origin(self) -> NDArray[np.float64]:
        """World XY of the chart's (0, 0) corner."""
        w, _ = self.target.size_mm
        return np.array([w / 2 + self.gap_mm, -float(self.chart.size_mm[1]) / 2])

    @property
    def x_center(self) -> float:
        """X of the centre of the target + chart group (camera and light are centred on it)."""
        return group_x_center(float(self.chart.size_mm[0]), self.gap_mm)

    def target_corners_world(self) -> NDArray[np.float64]:
        """(4, 3) world corners of the target, order (0,0), (W,0), (W,H), (0,H)."""
        w, h = self.target.size_mm
        return _rect_corners(self.target_origin, w, h)

    def chart_corners_world(self) -> NDArray[np.float64]:
        """(4, 3) world corners of the chart, order (0,0), (W,0), (W,H), (0,H)."""
        return _rect_corners(self.chart_origin, *(float(v) for v in self.chart.size_mm))

    def group_corners_world(self) -> NDArray[np.float64]:
        """(8, 3) the target's and the chart's corners together."""
        return np.concatenate([self.target_corners_world(), self.chart_corners_world()])

    # materials -------------------------------------------------------------------------------
    def _table(self) -> tuple[NDArray[np.float64], list[str], NDArray[np.int64]]:
        rows = [Lambert(np.full(3, self.base_albedo)).pack()]
        names = ["base"]
        kinds = [KIND_BASE]
        if self.is_svbrdf:
            rows.append(Lambert(np.zeros(3)).pack())
            names.append("target:svbrdf")
            kinds.append(KIND_TARGET)
        for m in self.target.materials:
            rows.append(m.packed())
            names.append(f"target:{m.name}")
            kinds.append(KIND_TARGET)
        for t in self.chart.tiles:
            try:
                rows.append(np.asarray(t.brdf.pack(), dtype=np.float64))
            except NotImplementedError:
                raise InputError(
                    f"chart tile {t.name!r}: the simulator renders analytic BRDFs only",
                    field=f"tiles[{t.name!r}].brdf",
                    value=t.descriptor.get("model"),
                ) from None
            names.append(f"chart:{t.name}")
            kinds.append(KIND_CHART)
        self.marker_offset = len(rows)  # grey levels of the printed markers, if any
        for k, a in enumerate(self.markers.levels if self.markers is not None else []):
            rows.append(Lambert(np.full(3, a)).pack())
            names.append(f"marker:{k}")
            kinds.append(KIND_BASE)
        return np.ascontiguousarray(np.stack(rows)), names, np.array(kinds)

    @property
    def is_svbrdf(self) -> bool:
        """Whether the target is an :class:`SVBRDFTarget` (per-texel BRDFs)."""
        return isinstance(self.target, SVBRDFTarget)

    @property
    def packed(self) -> NDArray[np.float64]:
        """(M, 24) packed BRDFs: row 0 the base, then the target's materials, then the tiles."""
        return self._packed

    @property
    def material_names(self) -> list[str]:
        """Names of the rows of :attr:`packed` (``base``, ``target:<name>``, ``chart:<name>``)."""
        return self._names

    @property
    def target_offset(self) -> int:
        """Row of target material 0 in :attr:`packed`."""
        return 1

    @property
    def chart_offset(self) -> int:
        """Row of chart tile 0 in :attr:`packed`."""
        return 1 + (1 if self.is_svbrdf else len(self.target.materials))

    def surface_at(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        """Row of :attr:`packed` seen at world points ``xy`` of shape ``(N, 2)`` (mm)."""
        xy = np.asarray(xy, dtype=np.float64)
        out = np.zeros(len(xy), np.int64)
        t = self.target.lookup(xy[:, 0] - self.target_origin[0], xy[:, 1] - self.target_origin[1])
        ok = t >= 0
        out[ok] = (0 if self.is_svbrdf else t[ok]) + self.target_offset
        cx = xy[:, 0] - self.chart_origin[0]
        cy = xy[:, 1] - self.chart_origin[1]
        for i, tile in enumerate(self.chart.tiles):
            x0, y0, x1, y1 = tile.rect_mm
            inside = (cx >= x0) & (cx < x1) & (cy >= y0) & (cy < y1) & ~ok
            out[inside] = self.chart_offset + i
        return out

    def texel_at(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        """Flat texel index of an SVBRDF target at world points ``xy`` (N, 2); -1 outside it."""
        if not self.is_svbrdf:
            raise InputError("texel_at needs an SVBRDF target", field="target")
        xy = np.asarray(xy, dtype=np.float64)
        return self.target.lookup(
            xy[:, 0] - self.target_origin[0], xy[:, 1] - self.target_origin[1]
        )


def _rect_corners(origin: NDArray[np.float64], w: float, h: float) -> NDArray[np.float64]:
    x0, y0 = float(origin[0]), float(origin[1])
    return np.array([[x0, y0, 0.0], [x0 + w, y0, 0.0], [x0 + w, y0 + h, 0.0], [x0, y0 + h, 0.0]])
