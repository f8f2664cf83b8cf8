"""From a capture folder to an SVBRDF folder: the whole method of Ren et al. 2011.

One pixel's sequence, in order: frames → linearize and sample (``capture``) → subtract the
light-off frame, divide by the Lambertian tile, normalize (``calibrate``, §4) → DTW to the
canonical reference (``align``, §5) → local linear reconstruction (``reconstruct``, §6) →
maps (``svbrdf``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._shared.errors import InputError
from ._shared.gpu import resolve_device
from ._shared.memory import plain_pages, reuse_freed_memory
from ._shared.progress import Timings, console, progress_bar
from .align.dtw import AlignResult, align_batch
from .align.grid import align_grid
from .brdf.split import split
from .calibrate.calibrate import Calibrated, calibrate, matching_signal
from .capture.autodetect import capture_files, resolve_capture
from .capture.sample import sample_capture
from .chart import Chart, load_chart
from .reconstruct.neighbourhoods import candidate_neighbourhoods
from .reconstruct.solve import SolveResult, check_clipped, solve_pixels
from .scale.run import TileParams, choose_tile_size, solve_tiled
from .svbrdf import SVBRDF, save

__all__ = [
    "ReconstructResult",
    "reconstruct",
    "reconstruct_samples",
    "check_methods",
    "choose_reference",
    "normalized_responses",
]


@dataclass
class ReconstructResult:
    """What :func:`reconstruct` made: the SVBRDF, where it was written, timings, diagnostics."""

    svbrdf: SVBRDF
    path: Path | None
    timings: Timings
    reference: str
    neighbourhoods: NDArray[np.int64]
    diagnostics: dict[str, Any] = field(default_factory=dict)


def choose_reference(cal: Calibrated) -> int:
    """Row of the canonical reference: the specular tile with the highest unsaturated peak (§5).

    A tile counts as unsaturated if none of its samples within its peak's half-maximum region is
    clipped; if every tile clips, the one with the fewest clipped samples is taken.
    """
    lum = np.where(cal.tiles_valid, cal.tiles.mean(axis=2), np.nan)
    best, best_peak = -1, -np.inf
    fallback, fallback_n = -1, np.inf
    for j, role in enumerate(cal.tile_roles):
        if role != "specular":
            continue
        seq = np.nan_to_num(lum[j], nan=0.0)
        sat = cal.tiles_saturated[j]
        n_sat = int(np.count_nonzero(sat))
        if n_sat < fallback_n:
            fallback, fallback_n = j, n_sat
        if n_sat:
            continue
        peak = float(np.max(seq) - np.median(seq))
        if peak > best_peak:
            best, best_peak = j, peak
    return best if best >= 0 else fallback


def _identity_alignment(calibrated: NDArray[np.float32], flags: NDArray[np.bool_]) -> AlignResult:
    P, T = flags.shape
    pos = np.broadcast_to(np.arange(T, dtype=np.float32), (P, T)).copy()
    return AlignResult(
        warped=calibrated, flags=flags, positions=pos, cost=np.zeros(P), relaxed=np.zeros(P, bool)
    )


def normalized_responses(
    chart: Chart, tiles: NDArray[np.float32], tile_flags: NDArray[np.bool_], names: list[str]
):
    """a and the b_j of Eqs. 12–13 from the aligned, absolutely calibrated tile responses.

    Tile responses are calibrated to reflectance units (r̄ · d_L), so a = r_L / d_L = 1 and
    b_j = Σ_c (r_j,c − d_j,c) / Σ_c s_j,c: one shape shared by the channels (conventions.md).
    """
    T = tiles.shape[1]
    a = np.ones(T)
    rows, B, B_sat = [], [], []
    for t in chart.specular:
        i = names.index(t.name)
        sp = split(t.brdf)
        norm = float(np.sum(sp.s))
        if norm <= 0:
            raise InputError(
                "a specular reference has no specular part",
                file=chart.path,
                field=f"tiles ({t.name!r}).brdf",
                hint="Give it role 'lambertian' or remove it",
            )
        B.append((tiles[i].astype(np.float64) - sp.d[None, :]).sum(axis=1) / norm)
        B_sat.append(tile_flags[i])
        rows.append(i)
    return a, np.array(B), np.array(B_sat), rows


#: Ways of searching the target texels' warps (see :func:`reconstruct_samples`).
SEARCH_METHODS = ("grid", "full")

#: Where the references of a texel come from (see :func:`reconstruct_samples`): the chart
#: tiles' measured responses, DTW-aligned (the paper), or the chart's references rendered at
#: the texel with the camera and light path estimated from the capture
#: (:mod:`pocketrefl.reconstruct.locality`).
REFERENCE_METHODS = ("chart", "local")

#: The candidate neighbourhoods (see :func:`reconstruct_samples`): the paper's, drawn from
#: random convex combinations of the references, or those with each reference's own k nearest
#: added so that every reference is in one.
NEIGHBOURHOOD_METHODS = ("drawn", "cover")

#: Tiles whose specular part is below this fraction of their peak reading (model) have their
#: measured gain clamped into the allowed range rather than failing the estimate.
WEAK_SPECULAR = 0.4

#: :func:`unswept_references`: a reference whose response integrates to under this fraction of
#: the median reference's was never reached by the sweep (the 20 cm validation target at -1 EV:
#: chrome 0.0000, chrome-steel 0.0000, silicon-nitrade 0.002; the least of the swept tiles
#: there 0.11).
UNSWEPT = 0.01

#: Texels per block of the locality-aware solve (bounds its per-texel responses in memory:
#: ~170 kB a texel at 900 frames and 23 references).
LOCAL_BLOCK = 512

#: Share of the frames clipped in every channel (``clipped_all`` map) above which a texel's
#: highlight peak counts as unmeasured: the run warns (validation, main capture: silver- and
#: aluminium-polished 0.29-0.30 of the frames, 222-259 % off; nickel-, platinum- and
#: copper-polished 0.15, 9-45 %; the brushed metals 0.07, 2 %).
WHITE_CLIP_WARN = 0.1


def _align_chunked(ref, match, calibrated, flags, band, bar, label, device="cpu"):
    """:func:`align_batch` over all pixels at once, with a progress bar over its chunks (one
    call: on the GPU its scratch is allocated once, not once per chunk)."""
    task = bar.add_task(label, total=match.shape[0])
    return align_batch(
        ref,
        match,
        calibrated,
        flags=flags,
        band=band,
        device=device,
        progress=lambda k: bar.update(task, advance=k),
    )


def _solve_chunked(a, B, R, B_sat, R_sat, nb, bar, clipped="drop", device="cpu") -> SolveResult:
    """:func:`solve_pixels` over all pixels at once, with a progress bar over its chunks (one
    call: its chunk buffer and chart-side Gram matrices are made once, and no result is
    concatenated; bit for bit the same as calls over slices)."""
    task = bar.add_task("reconstruct", total=R.shape[0])
    return solve_pixels(
        a,
        B,
        R,
        B_sat=B_sat,
        R_sat=R_sat,
        neighbourhoods=nb,
        clipped=clipped,
        progress=lambda k: bar.update(task, advance=k),
        device=device,
    )


def _search_ran(search: str, align: bool, references: str | None, device: str) -> str | None:
    """The DTW search the target's texels got: none (unaligned or locality-aware references),
    the full one on the GPU, else ``search``."""
    if not align or references == "local":
        return None
    return "full" if device == "gpu" else search


def _chart_key(cal: Calibrated, ref: int, *options: Any) -> tuple[Any, ...]:
    """What the chart side of :func:`reconstruct_samples` depends on, as a hashable key."""
    h = hashlib.sha256()
    for x in (cal.tiles, cal.tiles_match, cal.tiles_valid, cal.frame_valid):
        h.update(np.ascontiguousarray(x).tobytes())
    return (h.hexdigest(), ref, tuple(cal.tile_names), options)


def unswept_references(B: NDArray[np.float64], B_sat: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The references whose highlight the sweep never reached: ``∫ max(b_j, 0) dt`` over the
    unclipped frames under :data:`UNSWEPT` of the median reference's.

    Over a sweep that crosses its lobe, a reference's b_j (Eq. 13: per unit specular albedo)
    integrates to about the part of the lobe swept, much the same for every tile; a tile the
    light never reaches integrates to its noise.
    """
    ok = ~np.asarray(B_sat, bool) & np.isfinite(B)
    integral = np.sum(np.where(ok, np.clip(B, 0.0, None), 0.0), axis=1)
    return integral < UNSWEPT * float(np.median(integral))


def _flagged(chart: Chart, flags: NDArray[np.bool_] | None) -> list[str]:
    """Names of the chart's specular tiles where ``flags`` (``chart.specular`` order) holds."""
    if flags is None:
        return []
    return [t.name for t, f in zip(chart.specular, flags, strict=True) if f]


def _chart_side(
    chart, cal, ref, align, band, k, n_candidates, seed, neighbourhoods="drawn", drop_unswept=False
):
    """The chart tiles aligned to the reference, a, B, B_sat (Eqs. 12-13), the neighbourhoods,
    and which references are left out as unswept (``drop_unswept``: their b_j set to 0)."""
    if align:
        tiles_al = align_batch(
            cal.tiles_match[ref], cal.tiles_match, cal.tiles, flags=~cal.tiles_valid, band=band
        )
    else:
        tiles_al = _identity_alignment(cal.tiles, ~cal.tiles_valid)
    a, B, B_sat, _ = normalized_responses(chart, tiles_al.warped, tiles_al.flags, cal.tile_names)
    unswept = unswept_references(B, B_sat) if drop_unswept else np.zeros(len(B), bool)
    B[unswept] = 0.0
    B0 = np.where(B_sat, 0.0, B)
    nb = candidate_neighbourhoods(
        B0, k=min(k, len(B)), samples=n_candidates, seed=seed, cover=neighbourhoods == "cover"
    )
    return tiles_al, a, B, B_sat, nb, unswept


def _json_ready(x: Any) -> Any:
    """``x`` with numpy scalars and arrays as plain Python values (for the metadata)."""
    if isinstance(x, dict):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def locality_key(samples) -> tuple[Any, ...]:
    """What the locality estimate of ``samples`` depends on (the chart side), as a key."""
    h = hashlib.sha256()
    for x in (samples.tiles, samples.tiles_saturated, samples.light_off.tiles):
        h.update(np.ascontiguousarray(x).tobytes())
    return ("locality", h.hexdigest(), tuple(samples.tile_names))


def locality_setup(samples, chart: Chart, progress: bool):
    """The :class:`~pocketrefl.reconstruct.locality.LocalReferences` of ``samples``' map and a
    report, or ``(None, report)`` where the estimate is unreliable (the paper's path then runs).
    """
    from .geometry import estimate_camera, estimate_light_path
    from .geometry.light import RETRY_INIT_SHARE
    from .reconstruct.locality import (
        GAIN_RANGE,
        MAX_GAIN_ERROR,
        LocalReferences,
        gain_errors,
        measured_tile_responses,
        reference_gains,
        specular_fractions,
        unlit_tiles,
    )

    info: dict[str, Any] = {}

    def fallback(reason: str):
        info["fallback"] = reason
        console.print(
            f"[bold]warning[/]: {reason}; the chart's own (DTW-aligned) references are used"
        )
        return None, info

    try:
        camera = estimate_camera(samples, chart)
        light = estimate_light_path(samples, chart, camera, progress=progress)
    except InputError as e:
        return fallback(f"the camera and light could not be estimated ({e})")
    if not light.converged:  # once more, from the strongest highlights only
        try:
            retry = estimate_light_path(
                samples, chart, camera, init_share=RETRY_INIT_SHARE, progress=progress
            )
        except InputError:
            retry = None
        if retry is not None and retry.converged:
            info["light_retry"] = {"init_share": RETRY_INIT_SHARE, "first": light.to_dict()}
            light = retry
    info["camera"] = camera.to_dict()
    info["light"] = light.to_dict()
    if not light.converged:
        return fallback(f"the light path fit is unreliable ({light.reason})")
    B, B_sat = measured_tile_responses(samples, chart, light.exposure_ratio)
    gains = reference_gains(light.tile_specular, B, B_sat)
    names = [t.name for t in chart.specular]
    # a weak tile's b_j is a small difference of its reading and its diffuse part: its gain is
    # only clamped (a video's colour conversion put green-fabric's at 0.67)
    weak = specular_fractions(chart, light.tile_specular) < WEAK_SPECULAR
    # a tile whose highlight the sweep never reaches has no measured gain: its known BRDF is
    # scaled like the lit tiles' (the 20 cm validation target fell back for chrome's alone).
    # So is one whose model highlight stays within the noise (unlit): its gain is noise however
    # small its relative error (chrome-steel's -441.6 on the 20 cm target at -1 EV)
    unlit = unlit_tiles(light.tile_specular, B, B_sat, gains)
    if unlit.any():
        info["tiles_unlit"] = _flagged(chart, unlit)
    unmeasured = ~(gain_errors(light.tile_specular, B, B_sat, gains) <= MAX_GAIN_ERROR) | unlit
    if unmeasured.all():
        return fallback("the capture measures no tile's highlight")
    if unmeasured.any():
        lit = ~unmeasured & ~weak
        gains = np.where(unmeasured, np.median(gains[lit if lit.any() else ~unmeasured]), gains)
        info["gains_unmeasured"] = _flagged(chart, unmeasured)
        console.print(
            f"[bold]warning[/]: the light never reaches the highlight of "
            f"{', '.join(info['gains_unmeasured'])} (their gains' errors exceed "
            f"{MAX_GAIN_ERROR:.0%}): their known BRDFs are scaled by the lit tiles' median gain, "
            f"{gains[unmeasured][0]:.3f}. Sweep the light over the whole chart to measure them."
        )
    info["gains"] = {n: round(float(g), 5) for n, g in zip(names, gains, strict=True)}
    off = ~np.isfinite(gains) | (gains < GAIN_RANGE[0]) | (gains > GAIN_RANGE[1])
    clamp = off & weak & np.isfinite(gains)
    if clamp.any():
        gains = np.clip(gains, *GAIN_RANGE)
        info["gains_clamped"] = _flagged(chart, clamp)
        off &= ~clamp
    if off.any():
        bad = ", ".join(f"{n} {g:.3g}" for n, g, o in zip(names, gains, off, strict=True) if o)
        return fallback(
            f"the model of some tiles is off from their readings by more than the gains "
            f"{GAIN_RANGE[0]}..{GAIN_RANGE[1]} allow ({bad})"
        )
    # a tile of a tiled run is a window of the whole map (pocketrefl.scale)
    full = tuple(samples.extra.get("map_resolution", samples.resolution))
    return LocalReferences(camera, light, gains, full, chart, unlit=unlit), info


def _solve_local(refs, cal: Calibrated, samples, nb, bar, clipped="drop") -> SolveResult:
    """:func:`solve_pixels_local` over blocks of rows, each against its texels' own a and B
    (``samples`` may be a window of the map: ``extra["window"]``, pocketrefl.scale)."""
    from .reconstruct.locality import leave_out_unobserved
    from .reconstruct.solve import bounded_components, check_clipped, solve_pixels_local

    bounded = check_clipped(clipped)

    wr0, wc0 = samples.extra.get("window", (0, 0))
    ry, rx = samples.resolution
    task = bar.add_task("reconstruct", total=ry * rx)
    rows_per_block = max(1, LOCAL_BLOCK // rx)
    parts = []
    for r0 in range(0, ry, rows_per_block):
        r1 = min(ry, r0 + rows_per_block)
        a, B = refs.rows(wr0 + r0, wr0 + r1, wc0, wc0 + rx)
        sl = slice(r0 * rx, r1 * rx)
        # a reference is left out where the fit reads nothing of its highlight: with bounds,
        # its clipped frames are read (a white metal's sharp lobes peak only there)
        read = cal.target_valid[sl]
        if bounded:
            read = read | bounded_components(cal.target[sl], ~read)
        leave_out_unobserved(B, read, refs.support)
        parts.append(
            solve_pixels_local(
                a,
                B,
                cal.target[sl],
                R_sat=~cal.target_valid[sl],
                neighbourhoods=nb,
                clipped=clipped,
            )
        )
        del a, B
        bar.update(task, advance=(r1 - r0) * rx)
    return SolveResult(
        **{
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in dataclasses.fields(SolveResult)
        }
    )


def _clipping_report(clipped_all: NDArray[np.float32], valid: NDArray[np.bool_]) -> dict:
    """How much of the map clips white (every channel), with a warning where it matters."""
    frac = np.where(valid, clipped_all, 0.0)
    n_valid = max(int(valid.sum()), 1)
    over = frac >= WHITE_CLIP_WARN
    rep = {
        "threshold": WHITE_CLIP_WARN,
        "texels_over": float(over.sum() / n_valid),
        "max_fraction": float(frac.max()) if frac.size else 0.0,
    }
    if over.any():
        console.print(
            f"[bold]warning[/]: at {int(over.sum())} texels ({100 * rep['texels_over']:.1f} %) "
            f"every channel clips in at least {100 * WHITE_CLIP_WARN:g} % of the frames (up "
            f"to {100 * rep['max_fraction']:.0f} %): their highlight's peak is not measured, "
            "so their specular scale is uncertain (only bounded below with --clipped bound). "
            "Capture again with the camera's exposure compensation at -1 EV, or a dimmer "
            "light; the map is clipped_all.exr."
        )
    return rep


def check_methods(
    search: object, references: object, clipped: object, neighbourhoods: object = "drawn"
) -> None:
    """An InputError naming the option and its value unless each is one of its valid modes
    (:data:`SEARCH_METHODS`, :data:`REFERENCE_METHODS`, ``solve.CLIPPED_MODES``,
    :data:`NEIGHBOURHOOD_METHODS`).

    :func:`reconstruct` calls it before loading the capture, so a misspelt mode fails at once
    rather than after the sampling pass over every frame."""
    for name, value, valid in (
        ("search", search, SEARCH_METHODS),
        ("references", references, REFERENCE_METHODS),
        ("neighbourhoods", neighbourhoods, NEIGHBOURHOOD_METHODS),
    ):
        if value not in valid:
            raise InputError(
                f"unknown {name} {value!r}",
                field=name,
                value=value,
                hint=f"Valid: {', '.join(valid)}",
            )
    check_clipped(clipped)


def reconstruct_samples(
    samples,
    chart: Chart,
    *,
    k: int = 8,
    n_candidates: int = 10_000,
    align: bool = True,
    repair: bool = True,
    seed: int = 0,
    band: int | None = None,
    search: str = "grid",
    references: str = "chart",
    clipped: str = "drop",
    device: str = "cpu",
    neighbourhoods: str = "drawn",
    timings: Timings | None = None,
    progress: bool = True,
    overwrite_samples: bool = False,
    chart_cache: dict[Any, Any] | None = None,
) -> tuple[SolveResult, dict[str, Any]]:
    """Calibrate, align and reconstruct sampled sequences (method.md §4–6).

    ``search`` picks how target texels are aligned: ``"full"`` is the paper's full DTW search of
    every texel (``band`` then optionally limits it to a band about the diagonal); ``"grid"``
    searches the full grid on every 8th texel and, elsewhere, a band of ±``band`` frames (48 by
    default) about the neighbours' warps, falling back to the full search where that band binds
    (:func:`pocketrefl.align.grid.align_grid`).

    ``device`` (:data:`pocketrefl._shared.gpu.DEVICES`): on the GPU the target texels are
    aligned by the full search (``band`` bounding it about the diagonal only with
    ``search="full"``) and solved there (:func:`~pocketrefl.align.dtw.align_batch`,
    :func:`~pocketrefl.reconstruct.solve.solve_pixels` with ``device="gpu"``); the chart's 24
    tiles and the locality-aware solve stay on the CPU. ``diag["device"]`` says which ran.

    ``overwrite_samples=True`` lets the calibration write r̄ over ``samples.target``
    (:func:`~pocketrefl.calibrate.calibrate.calibrate` with ``overwrite``): no second
    ``(P, T, 3)`` array, but ``samples.target`` no longer holds the linear samples afterwards.
    :func:`reconstruct` does it (it keeps no samples); the results are the same either way.

    ``references`` picks the texels' references (:data:`REFERENCE_METHODS`): ``"chart"`` is
    the paper's (the chart tiles' measured b_j, aligned to the canonical reference, every texel
    aligned to it by DTW); ``"local"`` estimates the camera and the light's path from the
    capture (:mod:`pocketrefl.geometry`, stage ``geometry``), subtracts the ambient with the
    fitted per-frame exposure, and solves every texel against the references rendered at its
    own position (:mod:`pocketrefl.reconstruct.locality`), unaligned. Where the estimate is
    unreliable (the fit did not converge, or a tile's measured gain lies outside
    :data:`~pocketrefl.reconstruct.locality.GAIN_RANGE`) it falls back to ``"chart"`` with a
    warning; ``diag["references"]`` says which ran and ``diag["locality"]`` why.

    ``chart_cache``: a dict that keeps the chart side (the aligned tiles, a, B, the candidate
    neighbourhoods) between calls on samples of the same capture, e.g. the tiles of one map
    (:mod:`pocketrefl.scale`); it is keyed by the calibrated tile sequences and the options, so
    a hit returns what the call would compute.

    ``neighbourhoods`` (:data:`NEIGHBOURHOOD_METHODS`): ``"drawn"`` is the paper's candidate
    neighbourhoods (the k nearest references of ``n_candidates`` random convex combinations);
    ``"cover"`` adds each reference's own k nearest, so every reference of the chart is in some
    candidate (:func:`~pocketrefl.reconstruct.neighbourhoods.candidate_neighbourhoods`).
    """
    check_methods(search, references, clipped, neighbourhoods)
    target_device = resolve_device(device)
    timings = timings or Timings()
    P = samples.target.shape[0]
    local, locality = None, {}
    if references == "local":
        with timings.stage("geometry"):
            if chart_cache is None:
                local, locality = locality_setup(samples, chart, progress)
            else:  # the same estimate for every tile of a map
                key = locality_key(samples)
                if key not in chart_cache:
                    chart_cache[key] = locality_setup(samples, chart, progress)
                local, locality = chart_cache[key]
    off_scale = None if local is None else local.light.exposure_ratio
    unlit = [] if local is None else _flagged(chart, local.unlit)
    with timings.stage("calibrate", P):
        d_lamb = np.asarray(chart.lambertian.brdf.diffuse, np.float32)
        if repair:  # r̄ · d_L straight from the fused kernel (bit for bit the product after)
            cal = calibrate(
                samples,
                chart,
                keep_partial=False,
                scale=d_lamb,
                overwrite=overwrite_samples,
                off_scale=off_scale,
                unlit=unlit,
            )
        else:  # the matching signals come from the unscaled r̄
            cal = calibrate(
                samples,
                chart,
                keep_partial=False,
                overwrite=overwrite_samples,
                off_scale=off_scale,
                unlit=unlit,
            )
            z_t = np.zeros(cal.target_valid.shape, bool)
            cal.target_match = matching_signal(cal.target, z_t, cal.frame_valid)
            cal.tiles_match = matching_signal(
                cal.tiles, np.zeros(cal.tiles_valid.shape, bool), cal.frame_valid
            )
            cal.target *= d_lamb
            cal.tiles *= d_lamb
    ref = choose_reference(cal)
    if progress:
        console.print(f"canonical reference: [bold]{cal.tile_names[ref]}[/]")
    with progress_bar(progress) as bar:
        with timings.stage("align", P + len(cal.tile_names)):
            # the project's path fell back to the chart's: a reference the sweep never
            # reached is left out (its b_j is noise, which a bounded fit weighs up without end)
            drop = references == "local" and local is None
            options = (align, band, k, n_candidates, seed, neighbourhoods, drop)
            key = None if chart_cache is None else _chart_key(cal, ref, *options)
            if key is not None and key in chart_cache:
                tiles_al, a, B, B_sat, nb, unswept = chart_cache[key]
            else:
                tiles_al, a, B, B_sat, nb, unswept = _chart_side(chart, cal, ref, *options)
                if key is not None:
                    chart_cache[key] = (tiles_al, a, B, B_sat, nb, unswept)
                if unswept.any():  # once per capture (a tiled run's tiles share the cache)
                    console.print(
                        f"[bold]warning[/]: the light never reaches the highlight of "
                        f"{', '.join(_flagged(chart, unswept))}: left out of the fit. "
                        f"Sweep the light over the whole chart to use them."
                    )
            if unswept.any():
                locality["references_unswept"] = _flagged(chart, unswept)
            if local is not None:  # the references are rendered in the capture's own frames
                target_al = _identity_alignment(cal.target, ~cal.target_valid)
            elif align:
                ref_signal = cal.tiles_match[ref]
                if search == "grid" and target_device == "cpu":
                    task = bar.add_task("align", total=P)
                    target_al = align_grid(
                        ref_signal,
                        cal.target_match,
                        cal.target,
                        grid_shape=samples.resolution,
                        flags=~cal.target_valid,
                        band=48 if band is None else band,
                        step=8,
                        progress=lambda k: bar.update(task, advance=k),
                    )
                else:
                    target_al = _align_chunked(
                        ref_signal,
                        cal.target_match,
                        cal.target,
                        ~cal.target_valid,
                        band if search == "full" else None,
                        bar,
                        "align",
                        target_device,
                    )
            else:
                target_al = _identity_alignment(cal.target, ~cal.target_valid)
        with timings.stage("reconstruct", P):
            if local is None:
                B0 = np.where(B_sat, 0.0, B)
                sol = _solve_chunked(
                    a, B0, target_al.warped, B_sat, target_al.flags, nb, bar, clipped,
                    target_device,
                )  # fmt: skip
            else:
                sol = _solve_local(local, cal, samples, nb, bar, clipped)
    diag = {
        "device": target_device if local is None else "cpu",
        "references": "chart" if local is None else "local",
        "locality": locality,
        "reference": cal.tile_names[ref],
        "neighbourhoods": nb,
        "n_neighbourhoods": int(len(nb)),
        "frames": int(samples.target.shape[1]),
        "tiles_aligned": tiles_al,
        "a": a,
        "B": B,
        "B_sat": B_sat,
        "calibrated": cal,
        "target_positions": target_al.positions,
    }
    return sol, diag


@plain_pages()
@reuse_freed_memory()
def reconstruct(
    capture: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    resolution: int | tuple[int, int] | None = None,
    k: int = 8,
    n_candidates: int = 10_000,
    align: bool = True,
    repair: bool = True,
    seed: int = 0,
    band: int | None = None,
    search: str = "grid",
    references: str = "chart",
    clipped: str = "drop",
    device: str = "cpu",
    neighbourhoods: str = "drawn",
    progress: bool = True,
    extra_files=None,
    tile_size: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = True,
    normals: bool = False,
    diagnostics: bool = False,
) -> ReconstructResult:
    """Reconstruct the SVBRDF of a capture folder (formats.md) and write it to ``out``.

    Parameters
    ----------
    capture
        Capture folder (or its ``capture.json``).
    out
        Output folder; written atomically (it appears only when complete). ``None``: not saved.
    resolution
        Rectified map size (longer side, or (rows, cols)); default: the native sampling.
    k
        References per neighbourhood (k of Eq. 3; the paper's 8).
    n_candidates
        Random convex combinations drawn to find the candidate neighbourhoods (§6; 10,000).
    align, repair
        Switch off DTW alignment (Fig. 10 ablation) or the Gaussian repair of clipped samples.
    seed
        Seed of the neighbourhood sampling.
    band
        DTW band half-width in frames: about the neighbours' warps with ``search="grid"``
        (None: 48), about the diagonal with ``search="full"`` (None: no band, the paper's search).
    search
        ``"grid"`` (default; banded about the neighbours' warps, full search where the band
        binds) or ``"full"`` (every texel searched in full, as the paper).
    references
        ``"chart"`` (default; the paper: the chart tiles' DTW-aligned responses) or
        ``"local"`` (the chart's references rendered at every texel with the camera and light
        path estimated from the capture; falls back to ``"chart"`` where the estimate is
        unreliable): see :func:`reconstruct_samples`. The SVBRDF's ``method.references``
        says which ran, and ``method.locality`` holds the estimate's report.
    clipped
        What the fit does with a texel's clipped samples: ``"drop"`` (default; the paper:
        left out) or ``"bound"`` (their recorded values are lower bounds on the model, which
        holds a clipped highlight at least at the clip level):
        :func:`~pocketrefl.reconstruct.solve.solve_pixels`. Saved as ``method.clipped``.
    device
        ``"cpu"`` (default), ``"gpu"`` or ``"auto"`` (:data:`pocketrefl._shared.gpu.DEVICES`):
        where the target's DTW and NNLS run. On the GPU every texel gets the full DTW search
        (``search`` then only says whether ``band`` bounds it about the diagonal) and one thread
        per texel runs the CPU kernels' own source; the results are the CPU full search's up to
        the rounding of the GPU's fused multiply-adds. The locality-aware references' solve
        stays on the CPU. ``"gpu"`` without a usable GPU is an InputError before any reading.
        Saved as ``method.device`` (the device that ran).
    neighbourhoods
        ``"drawn"`` (default; the paper's candidate neighbourhoods, from random convex
        combinations of the references) or ``"cover"`` (also each reference's own k nearest,
        so every reference is some candidate's: random combinations never come near a lobe
        far from the others, e.g. the sharpest one): see :func:`reconstruct_samples`. Saved
        as ``method.neighbourhoods``.
    tile_size, workers, scheduler, resume
        Tiled run (:mod:`pocketrefl.scale`, docs/scale.md; the maps are bit for bit those of
        the in-memory run): tiles of ``tile_size`` texels (a multiple of 8); default: tiles of
        128 only when the samples would not fit in 800 MiB (or with ``workers``/``scheduler``).
        ``workers``: a local Dask cluster of that many worker processes; ``scheduler``: the
        address of a ``dask.distributed`` scheduler. A tiled run with ``out`` keeps its work
        beside it and, with ``resume``, a rerun with the same arguments finishes what is left.
        Tiled diagnostics hold the chart side only (no ``calibrated``, ``target_positions``).
    normals
        Bumpy surfaces (method.md §7, :mod:`pocketrefl.normals`; a chart with caps and sweeps
        along y and x): recover the normal map first, then reconstruct the y sweeps with each
        texel divided by the Lambertian cap at its normal; the SVBRDF gets the ``normal`` map.
        Runs in memory (never tiled).
    diagnostics
        Also write ``diagnostics.npz`` into ``out``: the chart tiles' sequences before and
        after alignment, the canonical reference and the candidate neighbourhoods
        (:mod:`pocketrefl.report.diagnostics`; a tiled run has no per-tile sequences), which
        ``pocketrefl report`` shows. Off by default (the output is then unchanged).
    """
    check_methods(search, references, clipped, neighbourhoods)
    ran_on = resolve_device(device)  # an unknown name, or "gpu" without one: before any reading
    if normals and references == "local":
        raise InputError(
            "the locality-aware references assume a flat target (every normal +Z)",
            field="references",
            value=references,
            hint="Use references='chart' (the default) with normals=True",
        )
    timings = Timings()
    with timings.stage("load"):
        cap = resolve_capture(capture, out, progress=progress)  # a video; corners from markers
        chart = load_chart(cap.chart_spec)
    tile = None if normals else choose_tile_size(cap, resolution, tile_size, workers, scheduler)
    params = TileParams(
        k, n_candidates, align, repair, seed, band, search, references, clipped, device,
        neighbourhoods,
    )  # fmt: skip
    work = None
    if tile is None:
        with timings.stage("sample"):
            samples = sample_capture(cap, chart=chart, resolution=resolution, progress=progress)
        timings.items["sample"] = (samples.target.shape[1], "frames")
        if normals:
            from .normals.stage import recover_from_samples

            normal_result, samples = recover_from_samples(
                cap, chart, samples, timings=timings, progress=progress
            )
        sol, diag = reconstruct_samples(
            samples,
            chart,
            **asdict(params),
            timings=timings,
            progress=progress,
            overwrite_samples=True,
        )
    else:
        sol, diag, samples, work = solve_tiled(
            cap,
            chart,
            out=out,
            resolution=resolution,
            tile_size=tile,
            params=params,
            workers=workers,
            scheduler=scheduler,
            resume=resume,
            timings=timings,
            progress=progress,
        )
    n_frames = samples.target.shape[1]
    ry, rx = samples.resolution
    valid = sol.neighbourhood.reshape(ry, rx) >= 0
    residual = np.where(valid, sol.residual_relative.reshape(ry, rx), np.nan).astype(np.float32)
    members = np.maximum(sol.members, 0).reshape(ry, rx, -1).astype(np.int16)
    clipped_all = (sol.n_clipped_all.reshape(ry, rx) / n_frames).astype(np.float32)
    sv = SVBRDF(
        size_mm=np.asarray(samples.size_mm, float),
        diffuse=sol.diffuse.reshape(ry, rx, 3).astype(np.float32),
        specular=sol.specular.reshape(ry, rx, 3).astype(np.float32),
        lobe_index=members,
        lobe_weight=np.where(sol.members >= 0, sol.lobe_weights, 0)
        .reshape(ry, rx, -1)
        .astype(np.float32),
        residual=residual,
        chart=chart,
        extra_maps={
            "dropped": (sol.n_dropped.reshape(ry, rx) / n_frames).astype(np.float32),
            "clipped_all": clipped_all,
        },
        normal=normal_result.normal if normals else None,
        metadata={
            "method": {
                "k": k,
                "n_candidates": n_candidates,
                "align": align,
                "repair": repair,
                "search": _search_ran(search, align, diag.get("references"), ran_on),
                "references": diag.get("references", "chart"),
                "clipped": clipped,
                "neighbourhoods": neighbourhoods,
                "device": "cpu" if diag.get("references") == "local" else ran_on,
                **({"locality": _json_ready(diag["locality"])} if diag.get("locality") else {}),
                "reference": diag["reference"],
                "n_neighbourhoods": diag["n_neighbourhoods"],
                "frames": n_frames,
                **({"normals": normal_result.diagnostics} if normals else {}),
            },
            "capture": str(Path(capture).resolve()),
            "clipping": _clipping_report(clipped_all, valid),
        },
    )
    path = None
    if out is not None:
        with timings.stage("write"):
            sv.metadata["timings"] = timings.as_dict()
            files = capture_files(cap, extra_files)
            if diagnostics:
                from .report.diagnostics import with_diagnostics

                files = with_diagnostics(files, diag)
            path = save(sv, out, extra_files=files)
    if work is not None:
        shutil.rmtree(work, ignore_errors=True)
    return ReconstructResult(sv, path, timings, diag["reference"], diag["neighbourhoods"], diag)
