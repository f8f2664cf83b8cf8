"""Bumpy targets and two-sweep captures for normal recovery (method.md §7).

:func:`bumpy_target` makes an SVBRDF of one material over a height field (:mod:`.heightfield`)
with its normal map, referring to the chart with caps (:func:`.caps.caps_chart`);
:func:`two_pass_path` a hand-carried sweep along Y (tube along X) followed by one along X (tube
along Y); :func:`simulate_bumpy_capture` renders both into a capture folder with two ``passes``.
The ground-truth normal map is the target SVBRDF's ``normal.exr`` in
``ground_truth/target_svbrdf/`` (tangent space, linear EXR, with a PNG preview).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .._shared.errors import InputError
from ..brdf.split import split
from ..chart import Chart
from .caps import caps_chart
from .heightfield import HEIGHTFIELD_METHODS, normal_map
from .light import LightPath, LinearLight, hand_path

__all__ = [
    "BUMPY_MATERIALS",
    "BUMPY_TUBE_MM",
    "bumpy_target",
    "two_pass_path",
    "simulate_bumpy_capture",
]

BUMPY_MATERIALS = {
    "diffuse": ("green-fabric", [0.55, 0.5, 0.45]),
    "metallic": ("nickel", None),
}
"""Material name → (the chart reference giving its lobe, diffuse albedo or None: the
reference's own). ``diffuse``: a matte paint (albedo 0.5) with the broad, faint lobe of
green-fabric (Beckmann m = 0.56; pink-fabric2's, m = 0.55, before the default chart gave that
tile to green-plastic);
``metallic``: the nickel reference itself."""

BUMPY_TUBE_MM = 1000.0
"""Tube length of the bumpy captures: the mirror image of the tube must cover the highlights of
tilted normals in both sweeps (a normal tilted by θ across the tube moves the highlight along
the tube by about 1.3 m · tan 2θ)."""


def bumpy_target(
    kind: str = "embossing",
    material: str = "diffuse",
    *,
    seed: int = 0,
    size_mm: tuple[float, float] = (100.0, 100.0),
    resolution: int = 512,
    chart: Chart | None = None,
    heightfield_options: dict[str, float] | None = None,
) -> Any:
    """An SVBRDF of one material over a height field, with its tangent-space normal map.

    Parameters
    ----------
    kind
        Height field: ``embossing``, ``weave`` or ``hammered`` (:data:`HEIGHTFIELD_METHODS`).
    material
        ``diffuse`` or ``metallic`` (:data:`BUMPY_MATERIALS`).
    seed, size_mm, resolution
        Seed of the height field, target size (mm) and texels per side.
    chart
        The chart its lobes refer to (default :func:`~.caps.caps_chart`).
    heightfield_options
        Keyword arguments of the height-field builder (e.g. ``{"pitch_mm": 30}`` for a coarse
        weave).

    Returns
    -------
    :class:`pocketrefl.svbrdf.SVBRDF` with ``normal`` set and ``metadata["bumpy"]``.
    """
    from ..svbrdf import SVBRDF

    if kind not in HEIGHTFIELD_METHODS:
        raise InputError(
            f"unknown height field {kind!r}",
            field="kind",
            hint=f"Valid: {', '.join(HEIGHTFIELD_METHODS)}",
        )
    if material not in BUMPY_MATERIALS:
        raise InputError(
            f"unknown bumpy material {material!r}",
            field="material",
            hint=f"Valid: {', '.join(BUMPY_MATERIALS)}",
        )
    chart = caps_chart() if chart is None else chart
    ref, albedo = BUMPY_MATERIALS[material]
    names = [t.name for t in chart.specular]
    if ref not in names:
        raise InputError(f"the chart has no reference {ref!r}", field="chart", value=names)
    sp = split(chart.specular[names.index(ref)].brdf)
    r = int(resolution)
    res = (r, r)
    hgt = HEIGHTFIELD_METHODS[kind](size_mm, res, seed, **(heightfield_options or {}))
    n = normal_map(hgt, size_mm).astype(np.float32)
    d = np.asarray(sp.d if albedo is None else albedo, np.float32)
    s = np.asarray(sp.s, np.float32)
    ones = np.ones((r, r, 1), np.float32)
    return SVBRDF(
        size_mm=np.asarray(size_mm, float),
        diffuse=ones * d,
        specular=ones * s,
        lobe_index=np.full((r, r, 1), names.index(ref), np.int16),
        lobe_weight=np.ones((r, r, 1), np.float32),
        residual=np.zeros((r, r), np.float32),
        chart=chart,
        normal=n,
        metadata={
            "bumpy": {
                "height_field": kind,
                "material": material,
                "reference": ref,
                "seed": int(seed),
                "height_range_mm": [float(hgt.min()), float(hgt.max())],
            }
        },
    )


def two_pass_path(
    frames_y: int,
    frames_x: int,
    *,
    x_center: float,
    seed: int = 0,
    length_mm: float = BUMPY_TUBE_MM,
    y_range_mm: tuple[float, float] = (-1500.0, 300.0),
    x_half_range_mm: float = 800.0,
    x_pass_y_mm: float = -800.0,
) -> tuple[LightPath, list[dict[str, Any]]]:
    """A sweep along Y (tube along X) then one along X (tube along Y), light-off frame 0.

    Both sweeps are :func:`~.light.hand_path` s (uneven speed, height and yaw wobble); the X
    sweep runs from ``x_center - x_half_range_mm`` to ``x_center + x_half_range_mm`` with the
    tube centred at ``Y = x_pass_y_mm`` (the mirror image of the camera, which is 400 mm along
    +Y, for points near Y = 0). Returns the path (``1 + frames_y + frames_x`` entries) and the
    ``passes`` entries of capture.json.
    """
    if frames_y < 1 or frames_x < 1:
        raise InputError("each pass needs at least one frame", value=(frames_y, frames_x))
    py = hand_path(
        frames_y,
        x_center=x_center,
        seed=seed,
        length_mm=length_mm,
        y_start_mm=y_range_mm[0],
        y_end_mm=y_range_mm[1],
    )
    px = hand_path(
        frames_x,
        x_center=0.0,
        seed=seed + 1,
        length_mm=length_mm,
        y_start_mm=-x_half_range_mm,
        y_end_mm=x_half_range_mm,
    )
    cx = px.centers[1:]
    ax = px.axes[1:]
    centers = np.stack([x_center + cx[:, 1], np.full(len(cx), x_pass_y_mm), cx[:, 2]], axis=1)
    axes = np.stack([ax[:, 1], ax[:, 0], ax[:, 2]], axis=1)
    path = LightPath(
        np.concatenate([py.centers, centers]),
        np.concatenate([py.axes, axes]),
        float(length_mm),
        np.concatenate([py.on, np.ones(frames_x, bool)]),
    )
    passes = [
        {"first_frame": 1, "last_frame": frames_y, "light_motion": "y"},
        {"first_frame": frames_y + 1, "last_frame": frames_y + frames_x, "light_motion": "x"},
    ]
    return path, passes


def simulate_bumpy_capture(
    out_dir: str | os.PathLike[str],
    *,
    kind: str = "embossing",
    material: str = "diffuse",
    width: int = 960,
    height: int = 540,
    frames_per_pass: int = 450,
    seed: int = 0,
    target_resolution: int = 512,
    tube_mm: float = BUMPY_TUBE_MM,
    heightfield_options: dict[str, float] | None = None,
    progress: bool = True,
) -> Path:
    """Simulate a two-sweep capture of a bumpy target beside the chart with caps.

    ``frames_per_pass`` lit frames along Y, then as many along X (capture.json ``passes``);
    other parameters as :func:`~.simulate.simulate_capture` and :func:`bumpy_target`.
    Returns the capture folder.
    """
    from .scene import DEFAULT_GAP_MM
    from .simulate import simulate_capture

    sv = bumpy_target(
        kind,
        material,
        seed=seed,
        resolution=target_resolution,
        heightfield_options=heightfield_options,
    )
    x_center = 0.5 * (DEFAULT_GAP_MM + float(sv.chart.size_mm[0]))  # Scene.x_center
    path, passes = two_pass_path(
        frames_per_pass, frames_per_pass, x_center=x_center, seed=seed, length_mm=tube_mm
    )
    return simulate_capture(
        out_dir,
        width=width,
        height=height,
        frames=2 * frames_per_pass,
        seed=seed,
        target=sv,
        light=LinearLight(length_mm=tube_mm),
        light_path=path,
        passes=passes,
        progress=progress,
    )
