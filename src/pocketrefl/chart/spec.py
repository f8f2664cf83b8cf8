"""The BRDF chart file (``pocketrefl-chart/1``, formats.md): reading, validation, writing.

A chart holds one Lambertian diffuse standard and the specular reference tiles, each with its
rectangle in the chart's millimetre frame and its known BRDF; optionally spherical caps
(normal-recovery extension) and ArUco markers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import write_json_atomic
from .._shared.validation import check_format, read_json
from ..brdf import BRDF, from_descriptor
from .markers import convex_overlap, disk_overlaps, marker_corners

__all__ = ["Chart", "Tile", "Cap", "load_chart", "save_chart", "chart_from_dict", "FORMAT"]

FORMAT = "pocketrefl-chart/1"
ROLES = ("lambertian", "specular")
CAP_ROLES = ("cap_lambertian", "cap_specular")


@dataclass
class Tile:
    """One flat tile of the chart: a name, a role, a rectangle (mm) and a known BRDF."""

    name: str
    role: str
    rect_mm: NDArray[np.float64]
    descriptor: dict[str, Any]
    brdf: BRDF
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "role": self.role,
            "rect_mm": [float(v) for v in self.rect_mm],
            "brdf": self.descriptor,
        }
        if self.source is not None:
            d["source"] = self.source
        return d


@dataclass
class Cap:
    """A spherical cap reference (method.md §7): centre, base radius and sphere radius in mm."""

    name: str
    role: str
    center_mm: NDArray[np.float64]
    base_radius_mm: float
    sphere_radius_mm: float
    descriptor: dict[str, Any]
    brdf: BRDF

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "role": self.role,
            "center_mm": [float(v) for v in self.center_mm],
            "base_radius_mm": float(self.base_radius_mm),
            "sphere_radius_mm": float(self.sphere_radius_mm),
            "brdf": self.descriptor,
        }


@dataclass
class Chart:
    """A BRDF chart: size, tiles, caps, markers and any extra fields (kept on save)."""

    name: str
    size_mm: NDArray[np.float64]
    tiles: list[Tile]
    caps: list[Cap] = field(default_factory=list)
    markers: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def target_card(self) -> dict[str, Any] | None:
        """The printed frame around the target (``target_card``, formats.md), if any."""
        return self.extra.get("target_card")

    @property
    def lambertian(self) -> Tile:
        """The diffuse standard."""
        return next(t for t in self.tiles if t.role == "lambertian")

    @property
    def specular(self) -> list[Tile]:
        """The specular reference tiles, in file order."""
        return [t for t in self.tiles if t.role == "specular"]

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tiles]

    def index(self, name: str) -> int:
        """Index of the tile called ``name`` in :attr:`tiles`."""
        for i, t in enumerate(self.tiles):
            if t.name == name:
                return i
        raise InputError(
            f"no tile named {name!r}", file=self.path, hint=f"Tiles: {', '.join(self.names)}"
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "format": FORMAT,
            "name": self.name,
            "size_mm": [float(v) for v in self.size_mm],
            "tiles": [t.to_dict() for t in self.tiles],
        }
        if self.caps:
            d["caps"] = [c.to_dict() for c in self.caps]
        if self.markers:
            d["markers"] = self.markers
        d.update(self.extra)
        return d


def _numbers(v: Any, n: int, file: Any, field: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(f"expected {n} finite numbers", file=file, field=field, value=v)
    return a


def _inside(c: NDArray[np.float64], rect: Any) -> bool:
    x0, y0, x1, y1 = (float(v) for v in rect)
    return bool(np.all((c[:, 0] >= x0) & (c[:, 0] <= x1) & (c[:, 1] >= y0) & (c[:, 1] <= y1)))


def _clear_of(c, field: str, placed: list[tuple[str, Any]], file: Any) -> None:
    for other, poly in placed:
        if convex_overlap(c, poly):
            raise InputError(
                f"marker overlaps {other}",
                file=file,
                field=f"{field}.corners_mm",
                value=np.round(c, 6).tolist(),
                hint="Give each marker its own area of the card, with a white margin",
            )


def _chart_markers(markers: Any, size, tiles: list[Tile], caps: list[Cap], file, ids) -> None:
    """Chart markers: known dictionary, 4 corners on the card, clear of tiles, caps, markers."""
    if not isinstance(markers, list):
        raise InputError("markers must be a list", file=file, field="markers", value=markers)
    placed: list[tuple[str, Any]] = [(f"tile {t.name!r}", t.rect_mm) for t in tiles]
    for i, m in enumerate(markers):
        f = f"markers[{i}]"
        c = marker_corners(m, file=file, field=f, ids=ids)
        if not _inside(c, [0.0, 0.0, size[0], size[1]]):
            raise InputError(
                f"marker lies outside the chart ({size[0]:g} x {size[1]:g} mm)",
                file=file,
                field=f"{f}.corners_mm",
                value=m["corners_mm"],
            )
        _clear_of(c, f, placed, file)
        for cap in caps:
            if disk_overlaps(cap.center_mm, cap.base_radius_mm, c):
                raise InputError(
                    f"marker overlaps cap {cap.name!r}",
                    file=file,
                    field=f"{f}.corners_mm",
                    value=m["corners_mm"],
                )
        placed.append((f"markers[{i}]", c))


def _target_card(card: Any, file: Any, ids: dict[Any, str]) -> None:
    """``target_card``: a positive window, markers outside it (and inside ``card_rect_mm``)."""
    f = "target_card"
    if not isinstance(card, dict):
        raise InputError("target_card must be a JSON object", file=file, field=f, value=card)
    win = _numbers(card.get("window_mm"), 2, file, f"{f}.window_mm")
    if np.any(win <= 0):
        raise InputError(
            "the window must have a positive size", file=file, field=f"{f}.window_mm", value=win
        )
    outline = None
    if card.get("card_rect_mm") is not None:
        outline = _numbers(card["card_rect_mm"], 4, file, f"{f}.card_rect_mm")
        if not (
            outline[0] <= 0 and outline[1] <= 0 and outline[2] >= win[0] and outline[3] >= win[1]
        ):
            raise InputError(
                "card_rect_mm must hold the window [0, 0, W, H]",
                file=file,
                field=f"{f}.card_rect_mm",
                value=card["card_rect_mm"],
                hint="Give the card's outline [x0, y0, x1, y1] in the target's frame",
            )
    markers = card.get("markers", [])
    if not isinstance(markers, list):
        raise InputError("markers must be a list", file=file, field=f"{f}.markers", value=markers)
    placed: list[tuple[str, Any]] = [("the window", [0.0, 0.0, win[0], win[1]])]
    for i, m in enumerate(markers):
        fm = f"{f}.markers[{i}]"
        c = marker_corners(m, file=file, field=fm, ids=ids)
        if outline is not None and not _inside(c, outline):
            raise InputError(
                "marker lies outside the card (card_rect_mm)",
                file=file,
                field=f"{fm}.corners_mm",
                value=m["corners_mm"],
            )
        _clear_of(c, fm, placed, file)
        placed.append((fm, c))


def chart_from_dict(d: Any, *, file: Any = None, base: Path | None = None) -> Chart:
    """Validate a parsed chart JSON and build a :class:`Chart`; every problem names its field."""
    if not isinstance(d, dict):
        raise InputError("a chart file must hold a JSON object", file=file)
    check_format(d, FORMAT, file=file)
    size = _numbers(d.get("size_mm"), 2, file, "size_mm")
    if np.any(size <= 0):
        raise InputError(
            "chart size must be positive", file=file, field="size_mm", value=d["size_mm"]
        )
    raw_tiles = d.get("tiles")
    if not isinstance(raw_tiles, list) or not raw_tiles:
        raise InputError(
            "the chart has no tiles",
            file=file,
            field="tiles",
            hint="List the Lambertian tile and the specular references",
        )
    tiles: list[Tile] = []
    seen: dict[str, int] = {}
    for i, t in enumerate(raw_tiles):
        f = f"tiles[{i}]"
        if not isinstance(t, dict):
            raise InputError("a tile must be a JSON object", file=file, field=f, value=t)
        name = t.get("name")
        if not isinstance(name, str) or not name:
            raise InputError("missing tile name", file=file, field=f"{f}.name", value=name)
        f = f"tiles[{i}] ({name!r})"
        if name in seen:
            raise InputError(
                f"duplicate tile name (also tiles[{seen[name]}])",
                file=file,
                field=f"{f}.name",
                value=name,
            )
        seen[name] = i
        role = t.get("role")
        if role not in ROLES:
            raise InputError(
                f"unknown role {role!r}",
                file=file,
                field=f"{f}.role",
                hint=f"Valid roles: {', '.join(ROLES)} (caps go under 'caps')",
            )
        rect = _numbers(t.get("rect_mm"), 4, file, f"{f}.rect_mm")
        if rect[2] <= rect[0] or rect[3] <= rect[1]:
            raise InputError(
                "rect_mm must be [x0, y0, x1, y1] with x1 > x0 and y1 > y0",
                file=file,
                field=f"{f}.rect_mm",
                value=t["rect_mm"],
            )
        if rect[0] < 0 or rect[1] < 0 or rect[2] > size[0] or rect[3] > size[1]:
            raise InputError(
                f"tile has rect_mm outside the chart ({size[0]:g} x {size[1]:g} mm)",
                file=file,
                field=f"{f}.rect_mm",
                value=t["rect_mm"],
            )
        if "brdf" not in t:
            raise InputError(
                "missing field 'brdf'",
                file=file,
                field=f,
                hint="Give the tile's known BRDF (formats.md descriptors)",
            )
        brdf = from_descriptor(t["brdf"], file=file, field=f"{f}.brdf", base=base)
        source = t.get("source")
        tiles.append(
            Tile(name, role, rect, t["brdf"], brdf, None if source is None else str(source))
        )
    n_lamb = sum(t.role == "lambertian" for t in tiles)
    if n_lamb != 1:
        raise InputError(
            f"the chart needs exactly one lambertian tile, it has {n_lamb}",
            file=file,
            field="tiles",
            hint='Mark the diffuse standard with "role": "lambertian"',
        )
    if not any(t.role == "specular" for t in tiles):
        raise InputError("the chart has no specular reference tile", file=file, field="tiles")
    for i, a in enumerate(tiles):
        for b in tiles[i + 1 :]:
            if (
                a.rect_mm[0] < b.rect_mm[2]
                and b.rect_mm[0] < a.rect_mm[2]
                and a.rect_mm[1] < b.rect_mm[3]
                and b.rect_mm[1] < a.rect_mm[3]
            ):
                raise InputError(
                    f"tiles {a.name!r} and {b.name!r} overlap",
                    file=file,
                    field="tiles",
                    value=[list(a.rect_mm), list(b.rect_mm)],
                )
    caps: list[Cap] = []
    for i, c in enumerate(d.get("caps", []) or []):
        f = f"caps[{i}]"
        if not isinstance(c, dict):
            raise InputError("a cap must be a JSON object", file=file, field=f, value=c)
        role = c.get("role")
        if role not in CAP_ROLES:
            raise InputError(
                f"unknown cap role {role!r}",
                file=file,
                field=f"{f}.role",
                hint=f"Valid roles: {', '.join(CAP_ROLES)}",
            )
        centre = _numbers(c.get("center_mm"), 2, file, f"{f}.center_mm")
        rb = float(_numbers([c.get("base_radius_mm")], 1, file, f"{f}.base_radius_mm")[0])
        rs = float(_numbers([c.get("sphere_radius_mm")], 1, file, f"{f}.sphere_radius_mm")[0])
        if not (0 < rb <= rs):
            raise InputError(
                "a cap needs 0 < base_radius_mm <= sphere_radius_mm",
                file=file,
                field=f,
                value=[rb, rs],
            )
        if "brdf" not in c:
            raise InputError("missing field 'brdf'", file=file, field=f)
        brdf = from_descriptor(c["brdf"], file=file, field=f"{f}.brdf", base=base)
        caps.append(Cap(str(c.get("name", f"cap{i}")), role, centre, rb, rs, c["brdf"], brdf))
    markers = d.get("markers", []) or []
    ids: dict[Any, str] = {}
    _chart_markers(markers, size, tiles, caps, file, ids)
    if d.get("target_card") is not None:
        _target_card(d["target_card"], file, ids)
    known = {"format", "name", "size_mm", "tiles", "caps", "markers"}
    extra = {k: v for k, v in d.items() if k not in known}
    return Chart(
        str(d.get("name", "chart")),
        size,
        tiles,
        caps,
        markers,
        extra,
        None if file is None else Path(file),
    )


def load_chart(path: str | os.PathLike[str] | None = None) -> Chart:
    """Read and validate a ``chart.json``; ``None`` loads the shipped default chart."""
    if path is None:
        from .default import default_chart_path

        path = default_chart_path()
    path = Path(path)
    if path.is_dir():
        path = path / "chart.json"
    d = read_json(
        path,
        what="chart file",
        hint="Pass the path of a chart.json (formats.md) or omit it for the default chart",
    )
    return chart_from_dict(d, file=path, base=path.parent)


def save_chart(chart: Chart, path: str | os.PathLike[str]) -> Path:
    """Write ``chart`` as JSON, atomically (temporary name, then rename)."""
    path = Path(path)
    write_json_atomic(path, chart.to_dict())
    return path
