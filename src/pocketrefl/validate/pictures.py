"""Pictures of a validation run: the Fig. 8-style error plot, the sweeps' errors against each
swept setting, and a contact sheet of the worst materials rendered true vs reconstructed."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.io import atomic_path

__all__ = ["fig8", "sweep_settings", "sweeps_plot", "contact_sheet", "sphere_render"]

#: Direction of the contact sheet's light (towards the light, camera frame: x right, y up).
SHEET_LIGHT = np.array([-0.45, 0.55, 0.70])


def _pyplot():
    """matplotlib.pyplot on the Agg backend (no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | os.PathLike[str]) -> Path:
    """Write ``fig`` to ``path`` as a PNG, under a temporary name until complete, and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def _sorted(variant: dict[str, Any], key: str) -> NDArray[np.float64]:
    v = [m[key] for m in variant["materials"].values() if m.get(key) is not None]
    return np.sort(np.asarray(v, float))


def fig8(result: dict[str, Any], path: str | os.PathLike[str]) -> Path:
    """Per-material error sorted increasing (the paper's Fig. 8), whole hemisphere and observed.

    Left, the first (main) case: its headline variant (``result["headline"]``; the paper's
    method) as bars, every other variant as a line of its own sorted errors (the ablations),
    and the chart's span floor. Right, every other case (locality, robustness, hold-out,
    designed chart): its headline variant dashed and its last variant (the project's most
    complete method, e.g. ``local+bound``) solid, in one colour per case, stretched to the
    main case's material count. The paper's 8 % / 16 % as horizontal lines in every panel.
    """
    plt = _pyplot()

    cases = result["cases"]
    main_name = next(iter(cases))
    head = result.get("headline", {}).get("variant", "paper")
    others = [c for c in cases if c != main_name]
    ncol = 2 if others else 1
    fig, axes = plt.subplots(
        2, ncol, figsize=(11 * ncol / 1.4, 8.5), constrained_layout=True, squeeze=False
    )
    colours = plt.get_cmap("tab20")
    for row, (key, title) in enumerate(
        (
            ("whole", "whole hemisphere (the paper's Fig. 8 metric)"),
            ("observed", "over the (light, view) pairs the capture observed"),
        )
    ):
        variants = cases[main_name]["variants"]
        base_name = head if head in variants else next(iter(variants))
        base = variants[base_name]
        e = 100 * _sorted(base, key)
        ax = axes[row, 0]
        ax.bar(np.arange(len(e)), e, color="#4c72b0", width=0.9, label=f"{main_name}: {base_name}")
        for vname, var in variants.items():
            if vname != base_name:
                ax.plot(np.arange(len(e)), 100 * _sorted(var, key), lw=1.2, label=vname)
        floor = 100 * _sorted(base, {"whole": "span_floor", "observed": "span_floor_observed"}[key])
        if floor.size:
            ax.plot(np.arange(len(floor)), floor, "k-", lw=1.5, label="chart span floor")
        ax.set_title(f"{main_name}: {title}", loc="left", fontsize=10)
        panels = [ax]
        if others:
            ax = axes[row, 1]
            for n, cname in enumerate(others):
                case_vars = cases[cname]["variants"]
                label = cases[cname].get("label") or cname
                colour = colours((2 * n) % 20 + (2 * n // 20) % 2)  # the dark shades first
                names = list(case_vars)
                first = head if head in case_vars else names[0]
                for vname, ls in ((first, "--"), (names[-1], "-")):
                    ev = 100 * _sorted(case_vars[vname], key)
                    x = np.linspace(0, len(e) - 1, len(ev)) if len(ev) > 1 else np.zeros(len(ev))
                    ax.plot(x, ev, ls, color=colour, lw=1.0, label=f"{label}: {vname}")
                    if names[-1] == first:
                        break
            ax.set_title(
                f"other cases ({head} dashed, last variant solid): {key}", loc="left", fontsize=10
            )
            panels.append(ax)
        for ax in panels:
            for name, val, ls in (("paper average", 8, "--"), ("paper worst", 16, ":")):
                ax.axhline(val, color="k", ls=ls, lw=0.8, label=name)
            ax.set_yscale("log")
            ax.set_ylim(bottom=0.1)  # on-chart materials' floors reach 1e-6 %: not worth the axis
            ax.set_xlabel("materials, sorted by increasing error (other cases stretched to fit)")
            ax.set_ylabel("RMS error (%)")
            ax.legend(fontsize=6, ncol=2, loc="upper left")
    return _save(fig, path)


#: The settings the locality and robustness sweeps vary (:class:`~.protocol.Setup` fields) and
#: their axis labels.
SWEPT = {
    "target_mm": "target size (mm)",
    "distance": "camera distance (x the default)",
    "full_well": "full well (e-, shot noise)",
    "exposure_jitter": "exposure jitter (sd of log exposure)",
    "speed_variation": "hand speed wander",
    "frames": "frames",
}


def sweep_settings(result: dict[str, Any], baseline: str = "sweep") -> dict[str, list[str]]:
    """The sweep cases of ``result`` by the setting they vary against the ``baseline`` case:
    ``{field: [case names, the baseline's included, in increasing value]}``, for the
    :data:`SWEPT` fields at least one case varies (alone). Empty without the baseline."""
    cases = result["cases"]
    if baseline not in cases:
        return {}
    base = cases[baseline]["setup"]
    out: dict[str, list[str]] = {}
    for name, case in cases.items():
        if case.get("part") not in ("locality", "robustness") or name == baseline:
            continue
        diff = [k for k, v in case["setup"].items() if base.get(k) != v]
        if len(diff) == 1 and diff[0] in SWEPT and case.get("chart", "default") == "default":
            out.setdefault(diff[0], [baseline]).append(name)
    return {k: sorted(v, key=lambda n: cases[n]["setup"][k]) for k, v in out.items()}


def sweeps_plot(
    result: dict[str, Any], path: str | os.PathLike[str], baseline: str = "sweep"
) -> Path | None:
    """The sweeps' observed mean (solid) and worst (dashed) error against each swept setting,
    one panel per setting (:func:`sweep_settings`), one colour per variant, the ``baseline``
    case's setting as a grey line; the paper's 8 % and 16 % as horizontal lines. ``None``
    (nothing written) when the run has no sweep."""
    groups = sweep_settings(result, baseline)
    if not groups:
        return None
    plt = _pyplot()

    cases = result["cases"]
    ncol = min(3, len(groups))
    nrow = -(-len(groups) // ncol)
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), constrained_layout=True, squeeze=False
    )
    colours = plt.get_cmap("tab10")
    for ax, (key, names) in zip(axes.flat, groups.items(), strict=False):
        x = np.array([cases[n]["setup"][key] for n in names], float)
        variants = list(cases[names[0]]["variants"])
        for i, v in enumerate(variants):
            runs = [cases[n]["variants"].get(v) for n in names]
            obs = [r["summary"]["observed"] if r else {} for r in runs]
            for stat, ls in (("average", "-o"), ("worst", "--^")):
                y = np.array([np.nan if o.get(stat) is None else 100 * o[stat] for o in obs])
                ax.plot(x, y, ls, color=colours(i), lw=1.2, ms=4, label=f"{v}: {stat}")
        for val, ls in ((8, "--"), (16, ":")):
            ax.axhline(val, color="k", ls=ls, lw=0.8)
        ax.axvline(cases[baseline]["setup"][key], color="0.7", lw=0.8)
        ax.set_xscale("log" if key == "full_well" else "linear")
        ax.set_yscale("log")
        ax.set_xlabel(SWEPT[key])
        ax.set_ylabel("observed RMS error (%)")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(groups) :]:
        ax.axis("off")
    fig.suptitle(
        "validation sweeps: mean (solid) and worst (dashed) error over the observed pairs\n"
        "grey: the baseline; black: the paper's 8 % and 16 %",
        fontsize=9,
    )
    return _save(fig, path)


def sphere_render(brdf_eval, size: int = 96, light: NDArray[np.float64] = SHEET_LIGHT):
    """Linear radiance (size, size, 3) of a sphere under a distant light, orthographic view.

    ``brdf_eval(wi, wo) -> (N, 3)`` takes directions in each point's local frame (z the
    normal, x the projection of the image's x axis).
    """
    c = ((np.arange(size) + 0.5) / size * 2 - 1) * 1.08  # a margin round the silhouette
    x, y = np.meshgrid(c, -c)
    r2 = x**2 + y**2
    inside = r2 < 1
    n = np.stack([x[inside], y[inside], np.sqrt(1 - r2[inside])], axis=1)
    t = np.array([1.0, 0.0, 0.0])[None] - n[:, :1] * n
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    b = np.cross(n, t)
    light = np.asarray(light, float) / np.linalg.norm(light)
    view = np.array([0.0, 0.0, 1.0])

    def local(v):
        return np.stack([t @ v, b @ v, n @ v], axis=1)

    wi, wo = local(light), local(view)
    rad = brdf_eval(wi, wo) * np.maximum(wi[:, 2], 0)[:, None]
    img = np.zeros((size, size, 3))
    img[inside] = np.where(wi[:, 2:] > 0, rad, 0)
    return img


def contact_sheet(sv, gt, materials: dict[str, dict[str, Any]], path, *, n: int = 8) -> Path:
    """The ``n`` worst materials (whole-hemisphere error): true | reconstructed spheres."""
    plt = _pyplot()

    from ..svbrdf.images import srgb_encode_8bit
    from ..svbrdf.svbrdf import lobe_norms
    from .errors import basis, coefficients

    worst = sorted(materials, key=lambda k: -materials[k]["whole"])[:n]
    idx = gt.at_texels(sv.resolution, erode=1).ravel()
    x = coefficients(sv)
    ok = np.isfinite(sv.residual.ravel())
    norms = lobe_norms(sv.chart)
    cols = 4
    rows = max(1, -(-len(worst) // (cols // 2)))
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.4 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, name in enumerate(worst):
        m = gt.names.index(name)
        xm = x[(idx == m) & ok].mean(axis=0)  # (3, J+1): the material's mean reconstruction
        truth = sphere_render(gt.brdfs[m].eval)
        est = sphere_render(lambda wi, wo, xm=xm: basis(sv.chart, wi, wo, norms) @ xm.T)
        top = float(np.percentile(truth, 99.5)) or 1.0
        for j, (img, tag) in enumerate(((truth, "true"), (est, "reconstructed"))):
            ax = axes[i // 2, (i % 2) * 2 + j]
            ax.imshow(srgb_encode_8bit(img / top))
            err = 100 * materials[name]["whole"]
            ax.set_title(f"{name}\n{tag}" + (f" ({err:.0f} %)" if j else ""), fontsize=7)
    fig.suptitle("worst materials: true vs reconstructed (one exposure per pair)", fontsize=9)
    return _save(fig, path)
