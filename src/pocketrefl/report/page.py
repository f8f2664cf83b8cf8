"""One self-contained HTML page about a reconstruction (every image inlined as a base64 PNG).

Sections: the maps; the chart tiles' sequences before and after alignment (from the optional
``diagnostics.npz``, :mod:`.diagnostics`); residual and confidence; the chosen neighbourhoods
(dominant lobe map and how often each chart tile is used); the timings of ``svbrdf.json``; and,
when the capture was simulated, the per-material error sorted increasing (the paper's Fig. 8).
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.io import atomic_path
from ..svbrdf import SVBRDF, load
from ..svbrdf.images import preview
from .diagnostics import read_diagnostics

__all__ = ["build_report", "write_report", "SECTIONS"]

#: Section ids, in page order.
SECTIONS = ("maps", "alignment", "residual", "neighbourhoods", "timings", "ground-truth")

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 24px auto; max-width: 1100px; color: #222; }
h1 { font-size: 22px; } h2 { font-size: 18px; border-bottom: 1px solid #ccc; }
figure { display: inline-block; margin: 6px 10px 6px 0; vertical-align: top; }
figure img { image-rendering: pixelated; border: 1px solid #ddd; }
figcaption { font-size: 12px; color: #555; max-width: 260px; }
table { border-collapse: collapse; } td, th { padding: 2px 10px; border-bottom: 1px solid #eee; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
.note { color: #666; }
"""


def _png(rgb8: NDArray[np.uint8]) -> str:
    import cv2

    a = np.asarray(rgb8)
    if a.ndim == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", a)
    if not ok:
        raise InputError("could not encode a PNG for the report")
    return base64.b64encode(buf.tobytes()).decode("ascii")


def _upscale(a: NDArray, size: int = 256) -> NDArray:
    """Nearest-neighbour enlargement so that tiny maps stay visible."""
    f = max(1, size // max(a.shape[:2]))
    return np.repeat(np.repeat(a, f, axis=0), f, axis=1)


def _figure(img8: NDArray[np.uint8], caption: str) -> str:
    return (
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,'
        f'{_png(_upscale(img8))}"><figcaption>{html.escape(caption)}</figcaption></figure>'
    )


def _plot(fig) -> str:
    """A matplotlib figure as an inline <img>, then closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="plot" src="data:image/png;base64,{data}">'


def _colormap(a: NDArray, name: str = "magma", top: float | None = None) -> NDArray[np.uint8]:
    import matplotlib

    v = np.nan_to_num(np.asarray(a, float), nan=0.0)
    top = top if top is not None else (float(np.percentile(v, 99)) or 1.0)
    return (matplotlib.colormaps[name](np.clip(v / top, 0, 1))[..., :3] * 255).astype(np.uint8)


def _dominant(sv: SVBRDF) -> NDArray[np.int64]:
    best = np.argmax(sv.lobe_weight, axis=2)[..., None]
    return np.take_along_axis(sv.lobe_index, best, 2)[..., 0].astype(np.int64)


def _dominant_image(sv: SVBRDF) -> NDArray[np.uint8]:
    import matplotlib

    tab = matplotlib.colormaps["tab20"]
    col = (tab((_dominant(sv) % 20) / 19.0)[..., :3] * 255).astype(np.uint8)
    col[np.max(sv.specular, axis=2) <= 0] = 0
    return col


def _maps(sv: SVBRDF) -> str:
    parts = [
        _figure(preview(sv.diffuse), "diffuse d (sRGB preview of the linear map)"),
        _figure(preview(sv.specular), "specular s"),
    ]
    if sv.normal is not None:
        parts.append(_figure(np.round((sv.normal * 0.5 + 0.5) * 255).astype(np.uint8), "normal"))
    parts.append(_figure(_dominant_image(sv), "dominant lobe (colour = chart tile)"))
    return "".join(parts)


def _alignment(diag: dict[str, NDArray] | None) -> str:
    if diag is None or "before" not in diag:
        return (
            '<p class="note">No aligned sequences were saved with this SVBRDF. Reconstruct with '
            "<code>pocketrefl.pipeline.reconstruct(..., diagnostics=True)</code> (an in-memory "
            "run) to keep them in <code>diagnostics.npz</code>.</p>"
        )
    import matplotlib.pyplot as plt

    names = [str(n) for n in diag["tile_names"]]
    ref = str(diag["reference"])
    before = diag["before"].mean(axis=2)
    after = diag["after"].mean(axis=2)
    n = len(names)
    cols = 6
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.0 * cols, 1.3 * rows), squeeze=False)
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.axis("off")
            continue
        top = np.nanmax(np.abs(np.concatenate([before[i], after[i]]))) or 1.0
        ax.plot(before[i] / top, color="0.6", lw=0.8, label="before")
        ax.plot(after[i] / top, color="C3" if names[i] == ref else "C0", lw=0.9, label="after")
        ax.set_title(names[i] + (" (reference)" if names[i] == ref else ""), fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    axes.ravel()[0].legend(fontsize=6, loc="upper left")
    return (
        f"<p>Each chart tile's calibrated sequence (mean of RGB, scaled to its peak) before "
        f"(grey) and after (colour) DTW alignment to the canonical reference "
        f"<b>{html.escape(ref)}</b> (method.md §5, Eq. 10).</p>" + _plot(fig)
    )


def _residual(sv: SVBRDF) -> str:
    import matplotlib.pyplot as plt

    res = sv.residual
    finite = res[np.isfinite(res)]
    parts = [_figure(_colormap(res), "relative residual of Eq. 16 (magma, 99th pct = white)")]
    for name, a in sv.extra_maps.items():
        if a.ndim == 2:
            parts.append(_figure(_colormap(a, "viridis"), f"{name} (viridis)"))
    text = (
        f"<p>Residual over {finite.size} reconstructed texels: median {np.median(finite):.4f}, "
        f"95th percentile {np.percentile(finite, 95):.4f}; "
        f"{int(np.count_nonzero(~np.isfinite(res)))} texels not reconstructed.</p>"
        if finite.size
        else '<p class="note">No texel was reconstructed.</p>'
    )
    if "confidence" not in sv.extra_maps:
        text += '<p class="note">This SVBRDF has no confidence map.</p>'
    clip = sv.metadata.get("clipping") or {}
    if clip.get("texels_over", 0) > 0:
        text += (
            f'<p class="note">{100 * clip["texels_over"]:.1f} % of the texels clip in every '
            f"channel in at least {100 * clip['threshold']:g} % of the frames (up to "
            f"{100 * clip['max_fraction']:.0f} %, map clipped_all): their highlight's peak is "
            "not measured, so their specular scale is uncertain.</p>"
        )
    if finite.size:
        fig, ax = plt.subplots(figsize=(4, 2.2))
        ax.hist(finite, bins=40, color="C1")
        ax.set_xlabel("relative residual")
        ax.set_ylabel("texels")
        parts.append(_plot(fig))
    return text + "".join(parts)


def _neighbourhoods(sv: SVBRDF, diag: dict[str, NDArray] | None) -> str:
    import matplotlib.pyplot as plt

    names = [t.name for t in sv.chart.specular]
    J = len(names)
    used = sv.lobe_weight > 0
    member = np.bincount(sv.lobe_index[used].ravel(), minlength=J)
    weight = np.bincount(sv.lobe_index[used].ravel(), sv.lobe_weight[used].ravel(), minlength=J)
    dom = np.bincount(_dominant(sv)[np.max(sv.specular, axis=2) > 0].ravel(), minlength=J)
    fig, ax = plt.subplots(figsize=(9, 2.8))
    x = np.arange(J)
    ax.bar(x - 0.2, member / max(member.sum(), 1), 0.4, label="member of the neighbourhood")
    ax.bar(x + 0.2, weight / max(weight.sum(), 1), 0.4, label="share of the lobe weight")
    ax.set_xticks(x, names, rotation=70, fontsize=7)
    ax.set_ylabel("fraction")
    ax.legend(fontsize=7)
    n_nb = "" if diag is None else f" from {len(diag['neighbourhoods'])} candidate sets"
    rows = "".join(
        f"<tr><td>{html.escape(names[j])}</td><td class='n'>{member[j]}</td>"
        f"<td class='n'>{dom[j]}</td></tr>"
        for j in np.argsort(-member)
        if member[j]
    )
    return (
        f"<p>Texels pick k = {sv.lobe_index.shape[2]} chart references{n_nb} (method.md §6, "
        f"Eq. 14); how often each chart tile is used:</p>"
        + _figure(_dominant_image(sv), "dominant lobe")
        + _plot(fig)
        + f"<table><tr><th>tile</th><th>texels using it</th><th>dominant in</th></tr>{rows}"
        "</table>"
    )


def _timings(meta: dict[str, Any]) -> str:
    t = meta.get("timings")
    if not t:
        return '<p class="note">svbrdf.json holds no timings.</p>'
    stages = t.get("stages_s", {})
    rates = t.get("rates", {})
    rows = "".join(
        f"<tr><td>{html.escape(k)}</td><td class='n'>{v:.3f}</td>"
        f"<td class='n'>{rates.get(k, '')}</td></tr>"
        for k, v in stages.items()
    )
    total = t.get("total_s", sum(stages.values()))
    method = html.escape(json.dumps(meta.get("method", {})))
    return (
        "<table><tr><th>stage</th><th>seconds</th><th>items / s</th></tr>"
        f"{rows}<tr><th>total</th><th class='n'>{total:.3f}</th><th></th></tr></table>"
        f"<p>Method settings: <code>{method}</code></p>"
    )


def _capture_folder(meta: dict[str, Any], capture) -> Path | None:
    c = capture if capture is not None else meta.get("capture")
    if not c:
        return None
    p = Path(c)
    return p.parent if p.suffix == ".json" else p


def _ground_truth(sv: SVBRDF, meta: dict[str, Any], capture) -> str:
    folder = _capture_folder(meta, capture)
    mats = None if folder is None else folder / "ground_truth" / "target_materials.json"
    if mats is None or not mats.exists():
        return '<p class="note">No ground truth: the capture was not simulated.</p>'
    from ..validate import load_ground_truth, material_errors

    try:
        gt = load_ground_truth(folder)
    except InputError as e:
        return f'<p class="note">Ground truth not compared: {html.escape(str(e))}</p>'
    errs = sorted(material_errors(sv, gt), key=lambda m: m.mean)
    e80 = {m.name: m.mean for m in material_errors(sv, gt, max_angle_deg=80.0)}
    if not errs:
        return '<p class="note">No target material has interior texels at this resolution.</p>'
    import matplotlib.pyplot as plt

    e = np.array([m.mean for m in errs]) * 100
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.bar(np.arange(len(e)), e, color="C0")
    ax.axhline(e.mean(), color="C3", lw=1, label=f"average {e.mean():.1f} %")
    ax.set_xticks(np.arange(len(e)), [m.name for m in errs], rotation=70, fontsize=7)
    ax.set_ylabel("relative RMS error (%)")
    ax.legend(fontsize=8)
    rows = "".join(
        f"<tr><td>{html.escape(m.name)}</td><td class='n'>{m.texels}</td>"
        f"<td class='n'>{100 * m.mean:.2f}</td><td class='n'>{100 * m.p95:.2f}</td>"
        f"<td class='n'>{100 * e80.get(m.name, float('nan')):.2f}</td></tr>"
        for m in errs
    )
    return (
        f"<p>Per-material error against the simulated ground truth (Ngan et al. 2005 metric, "
        f"over the whole hemisphere, pocketrefl.validate), sorted increasing as in the paper's "
        f"Fig. 8 (the last column leaves out light and view beyond 80° from the normal): average "
        f"{e.mean():.1f} %, worst {e.max():.1f} % (the paper: 8 % and 16 %).</p>"
        + _plot(fig)
        + "<table><tr><th>material</th><th>texels</th><th>mean %</th><th>p95 %</th>"
        "<th>mean %, θ ≤ 80°</th></tr>" + rows + "</table>"
    )


def build_report(
    svbrdf: str | os.PathLike[str], *, capture: str | os.PathLike[str] | None = None
) -> str:
    """The report page of an SVBRDF folder as an HTML string.

    ``capture`` is the capture folder for the ground-truth comparison (default: the one
    ``svbrdf.json`` names, if it still exists).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    folder = Path(svbrdf)
    folder = folder.parent if folder.suffix == ".json" else folder
    sv = load(folder)
    meta = sv.metadata
    diag = read_diagnostics(folder)
    title = f"pocketrefl report: {folder.name}"
    ry, rx = sv.resolution
    body = {
        "maps": ("Maps", _maps(sv)),
        "alignment": ("Chart sequences before and after alignment", _alignment(diag)),
        "residual": ("Residual and confidence", _residual(sv)),
        "neighbourhoods": ("Chosen neighbourhoods", _neighbourhoods(sv, diag)),
        "timings": ("Timings", _timings(meta)),
        "ground-truth": (
            "Error against the ground truth (Fig. 8)",
            _ground_truth(sv, meta, capture),
        ),
    }
    sections = "".join(
        f'<section id="{key}"><h2>{html.escape(head)}</h2>{content}</section>'
        for key, (head, content) in body.items()
    )
    head = (
        f"<p>{sv.size_mm[0]:g} × {sv.size_mm[1]:g} mm, {rx} × {ry} texels, chart "
        f"<b>{html.escape(sv.chart.name)}</b> ({len(sv.chart.specular)} specular references).</p>"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>"
        f"<body><h1>{html.escape(title)}</h1>{head}{sections}</body></html>\n"
    )


def write_report(
    svbrdf: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    capture: str | os.PathLike[str] | None = None,
) -> Path:
    """Write :func:`build_report` to ``out`` atomically."""
    page = build_report(svbrdf, capture=capture)
    out = Path(out)
    with atomic_path(out) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return out
