"""The normal-recovery stage of the pipeline (method.md §7): caps → normals → step 6.

:func:`recover_from_samples` samples the caps, recovers the normal map from both sweeps
(:func:`.recover.recover_normals`), then prepares the target for the reconstruction "with the
normal known" (step 6): every texel's partially calibrated sequence is divided by the
Lambertian cap at its normal instead of the flat Lambertian tile (:func:`normalize_by_caps`,
a rescaling of the samples that the unchanged Eq. 5 of the calibration then completes), and
the sweeps along Y are kept (:func:`select_passes`): the chart references and the canonical
reference of the alignment are the single-sweep ones of §§4–6.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.progress import Timings, progress_bar
from .caps import DEFAULT_CAP_STEP_MM, CapSequences, sample_caps
from .recover import CHUNK, LAMBERT_FLOOR, LambertianBank, NormalResult, recover_normals

__all__ = [
    "recover_from_samples",
    "normalize_by_caps",
    "select_passes",
    "caps_by_role",
    "recovery_options",
]

_OPTIONS: ContextVar[dict[str, Any] | None] = ContextVar("pocketrefl_normal_options", default=None)


@contextmanager
def recovery_options(**options: Any) -> Iterator[None]:
    """Within the block, :func:`recover_from_samples` (and so ``reconstruct(normals=True)``)
    passes these keyword arguments to :func:`.recover.recover_normals`.

    ``with recovery_options(subsample=False): reconstruct(...)`` runs the paper's step 3 (the
    normal of the Eq. 18 cap sample, without the sub-sample step).
    """
    token = _OPTIONS.set({**(_OPTIONS.get() or {}), **options})
    try:
        yield
    finally:
        _OPTIONS.reset(token)


def caps_by_role(caps: list[CapSequences]) -> tuple[CapSequences, CapSequences]:
    """The ``cap_lambertian`` and the ``cap_specular`` cap (the first of each role)."""
    found = {}
    for c in caps:
        found.setdefault(c.role, c)
    missing = [r for r in ("cap_lambertian", "cap_specular") if r not in found]
    if missing:
        raise InputError(
            f"normal recovery needs a cap of each role; missing: {', '.join(missing)}",
            field="caps",
            hint="Use a chart with a cap_lambertian and a cap_specular cap "
            "(e.g. pocketrefl/data/default_chart_caps.json)",
        )
    return found["cap_lambertian"], found["cap_specular"]


def select_passes(samples: Any, motion: str = "y") -> Any:
    """A copy of ``samples`` with only the columns of the sweeps whose light moves along
    ``motion``."""
    keep_pass = [k for k, p in enumerate(samples.passes) if p.light_motion == motion]
    if not keep_pass:
        raise InputError(f"the capture has no pass with light_motion {motion!r}", field="passes")
    cols = np.flatnonzero(np.isin(samples.pass_ids, keep_pass))
    remap = {k: i for i, k in enumerate(keep_pass)}
    return dataclasses.replace(
        samples,
        target=np.ascontiguousarray(samples.target[:, cols]),
        target_saturated=np.ascontiguousarray(samples.target_saturated[:, cols]),
        tiles=np.ascontiguousarray(samples.tiles[:, cols]),
        tiles_saturated=np.ascontiguousarray(samples.tiles_saturated[:, cols]),
        frame_indices=samples.frame_indices[cols],
        pass_ids=np.array([remap[int(k)] for k in samples.pass_ids[cols]], np.int32),
        passes=[samples.passes[k] for k in keep_pass],
    )


def normalize_by_caps(
    samples: Any, lambertian: CapSequences, normals: NDArray[np.floating], d_tile: Any
) -> None:
    """Step 6 of method.md §7, in place: rescale each texel's samples so that Eq. 5 divides by
    the Lambertian cap at its normal.

    ``target ← off + (target − off) · r̃_L(t) / L(n, t) · d_cap / d_L`` per channel (r̃_L:
    the Lambertian tile's partially calibrated sequence, L(n, t): the cap's at the texel's
    normal, floored at 10 % of its peak), so the calibration's r̄ · d_L becomes
    ``(target − off) / L(n, t) · d_cap``: the reflectance relative to a Lambertian surface of
    the texel's orientation.
    """
    bank = LambertianBank(lambertian)
    lamb = samples.lambertian_index
    tile = (samples.tiles[lamb] - samples.light_off.tiles[lamb][None, :]).astype(np.float32)
    scale = (np.asarray(lambertian.albedo, np.float32) / np.asarray(d_tile, np.float32))[None]
    nrm = np.asarray(normals, np.float64).reshape(-1, 3)
    off = samples.light_off.target
    for a in range(0, samples.n_pixels, CHUNK):
        L = bank.rgb(nrm[a : a + CHUNK])
        peak = L.max(axis=1, keepdims=True)
        L = np.maximum(L, LAMBERT_FLOOR * np.maximum(peak, 1e-12))
        f = tile[None] / L * scale
        o = off[a : a + CHUNK, None, :]
        samples.target[a : a + CHUNK] = o + (samples.target[a : a + CHUNK] - o) * f


def recover_from_samples(
    capture: Any,
    chart: Any,
    samples: Any,
    *,
    step_mm: float = DEFAULT_CAP_STEP_MM,
    timings: Timings | None = None,
    progress: bool = True,
    **options: Any,
) -> tuple[NormalResult, Any]:
    """Recover the normals of a two-sweep capture and prepare its samples for step 6.

    Parameters
    ----------
    capture, chart, samples
        The loaded capture, its chart (with caps) and the target's samples over every sweep.
    step_mm
        Sample spacing on the caps (mm).
    timings
        Stages ``caps`` and ``normals`` are added to it.
    progress
        Show progress bars.
    options
        Passed to :func:`.recover.recover_normals` (over those of :func:`recovery_options`);
        ``saturated`` defaults to the samples' clipped flags.

    Returns
    -------
    The :class:`NormalResult` and the samples of the Y sweeps, rescaled by
    :func:`normalize_by_caps` (``samples`` itself is left as it was).
    """
    motions = {p.light_motion for p in samples.passes}
    if not {"x", "y"} <= motions:
        raise InputError(
            "normal recovery needs a light pass along y and one along x",
            file=samples.extra.get("capture"),
            field="passes",
            value=sorted(motions),
        )
    timings = timings or Timings()
    with timings.stage("caps"):
        lamb, spec = caps_by_role(
            sample_caps(capture, chart, samples, step_mm=step_mm, progress=progress)
        )
    with timings.stage("normals", samples.n_pixels):
        lum = samples.target.mean(axis=2, dtype=np.float32)
        lum -= samples.light_off.target.mean(axis=1, dtype=np.float32)[:, None]
        with progress_bar(progress) as bar:
            task = bar.add_task("normals", total=samples.n_pixels)
            opts = {"saturated": samples.target_saturated, **(_OPTIONS.get() or {}), **options}
            res = recover_normals(
                lum,
                samples.pass_ids,
                lamb,
                spec,
                samples.resolution,
                progress=lambda k: bar.update(task, advance=k),
                **opts,
            )
        del lum
    with timings.stage("normalize", samples.n_pixels):
        ys = select_passes(samples, "y")
        y_cols = np.flatnonzero(
            np.isin(
                samples.pass_ids, [k for k, p in enumerate(samples.passes) if p.light_motion == "y"]
            )
        )
        lamb_y = dataclasses.replace(
            lamb, values=lamb.values[:, y_cols], saturated=lamb.saturated[:, y_cols]
        )
        normalize_by_caps(ys, lamb_y, res.normal, chart.lambertian.brdf.diffuse)
    return res, ys
