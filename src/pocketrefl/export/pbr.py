"""Fit the standard glTF 2.0 PBR material to a reconstructed SVBRDF, texel by texel.

The reconstruction (method.md Eq. 3) is ρ(x) = d(x)/π + s(x) ⊙ Σ_j u_j(x) b_j with the chart's
normalized lobes b_j. :func:`fit_pbr` finds, per texel, the glTF 2.0 metallic-roughness
parameters (with KHR_materials_specular and KHR_materials_ior; the BRDF is written out in
``_kernels.py``) that minimize the squared Ngan et al. 2005 error of
:mod:`pocketrefl.validate.errors` over the light × view hemisphere (the pair quadrature of
:func:`pocketrefl.brdf.metrics.quadrature`), not only over the captured directions:

    E² = ∫∫ (n·i)² mean_c (ρ_glTF,c − ρ_c)² dω_i dω_o / ∫∫ (n·i)² dω_i dω_o,
    fit_error = √E² / A_max(ρ)

with both integrals over θ_i, θ_o ≤ ``max_angle_deg`` (80° by default, the project's "θ ≤ 80°"
variant; ``None``: all of it) and A_max the largest directional albedo over the whole
hemisphere (views of the quadrature and the normal).

How it stays fast (docs/export.md):

* for a fixed roughness the glTF BRDF is a combination of four basis functions
  (``_kernels.py``), so E² is a quadratic form over Gram tables ⟨φ_a, φ_b⟩, ⟨φ_a, b_j⟩ and
  ⟨b_i, b_j⟩, integrated once on the quadrature for 256 roughness values (log-spaced α = r²,
  r ∈ [0.06, 1]) and interpolated between them with four-point Lagrange polynomials;
* texels share the chart's few lobes: texels with the same (indices, weights rounded to 1/1024)
  form one cluster, whose lobe tables (Σ_j u_j ⟨φ_a, b_j⟩, …) and best-fitting roughness
  ("shape position") are computed once;
* every texel then costs a few box-constrained Levenberg–Marquardt solves over eight
  parameters of cheap quadratic forms (two starts, dielectric and metal, and a parabolic
  refinement of the roughness about the cluster's).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._shared.errors import InputError
from .._shared.progress import progress_bar
from .._shared.validation import as_vectors, check_method
from ..brdf.metrics import RESOLUTIONS
from ..brdf.metrics import quadrature as pair_quadrature
from ..svbrdf import SVBRDF
from ..validate.errors import Metric
from . import _kernels as K

__all__ = ["PBRFit", "fit_pbr", "gltf_brdf", "ior_to_f0", "f0_to_ior", "ROUGHNESS_RANGE"]

ROUGHNESS_RANGE = (0.06, 1.0)
N_NODES = 256
WEIGHT_STEP = 1024  # lobe weights are rounded to 1/WEIGHT_STEP to form clusters
# the largest dielectric f0 fitted, 0.18 (IOR 2.47, above diamond's 2.42): glTF dielectrics
# reflect 2-8 % at normal incidence; a texel that reflects more is fitted as (partly) metal
DIELECTRIC_F0_MAX = 0.18
_ITERATIONS = 20
_CHUNK = 4096  # clusters per kernel call (bounds the lobe tables' memory)


def ior_to_f0(ior: float) -> float:
    """Normal-incidence reflectance ((ior − 1)/(ior + 1))² of KHR_materials_ior (outside 1)."""
    return ((ior - 1.0) / (ior + 1.0)) ** 2


def f0_to_ior(f0: float) -> float:
    """The IOR ≥ 1 whose normal-incidence reflectance is ``f0`` ∈ [0, 1)."""
    r = math.sqrt(f0)
    return (1.0 + r) / (1.0 - r)


def gltf_brdf(
    wi: ArrayLike,
    wo: ArrayLike,
    *,
    base_color: ArrayLike = (1.0, 1.0, 1.0),
    metallic: float = 1.0,
    roughness: float = 1.0,
    specular: float = 1.0,
    specular_color: ArrayLike = (1.0, 1.0, 1.0),
    ior: float = 1.5,
) -> NDArray[np.float64]:
    """The glTF 2.0 BRDF of one material (defaults: the core spec's) -> (N, 3), 1/sr.

    Parameters are the glTF factors: ``base_color`` linear RGB, ``metallic``, ``roughness``
    (α = roughness²), KHR_materials_specular ``specular`` and ``specular_color`` (linear RGB,
    may exceed 1), KHR_materials_ior ``ior``. Directions as everywhere (local frame, wi towards
    the light, wo towards the viewer); no cosine factor.
    """
    wi = as_vectors(wi, "wi")
    wo = as_vectors(wo, "wo")
    if wi.shape != wo.shape:
        raise InputError(f"wi and wo differ in shape: {wi.shape} vs {wo.shape}")
    if not 0 < roughness <= 1:
        raise InputError("roughness must lie in (0, 1]", field="roughness", value=roughness)
    f0 = np.minimum(1.0, ior_to_f0(ior) * np.asarray(specular_color, float))
    p = np.concatenate([np.asarray(base_color, float), [metallic, roughness, specular], f0])
    return K.gltf_brdf_many(np.ascontiguousarray(p), wi, wo)


@dataclass
class PBRFit:
    """glTF 2.0 metallic-roughness maps fitted to an SVBRDF (:func:`fit_pbr`).

    Maps are over the same texel grid as the SVBRDF (row 0 at the target's y = 0 edge).

    Attributes
    ----------
    base_color : (Ry, Rx, 3) float32
        Linear RGB base colour (glTF ``baseColorFactor`` × texture), in [0, 1].
    metallic, roughness : (Ry, Rx) float32
        glTF metallic and perceptual roughness (α = roughness²), roughness in [0.06, 1].
    specular : (Ry, Rx) float32
        KHR_materials_specular ``specular`` (the dielectric specular weight), in [0, 1].
    specular_color : (Ry, Rx, 3) float32
        KHR_materials_specular ``specularColor`` (linear RGB, in [0, 1]; the factor is 1).
    ior : float
        KHR_materials_ior ``ior``: one scalar per material (glTF has no IOR texture), in
        [1.5, 2.47]: the smallest whose f0 = ((ior − 1)/(ior + 1))² holds the largest fitted
        dielectric f0 (≤ ``DIELECTRIC_F0_MAX``), so that specularColor = f0 / f0(ior) ≤ 1.
    fit_error : (Ry, Rx) float32
        Relative Ngan-style error of the glTF BRDF against the SVBRDF over the hemisphere
        (module docstring); NaN where the SVBRDF was not reconstructed.
    normal : (Ry, Rx, 3) float32 or None
        The SVBRDF's tangent-space normal map, carried over unchanged.
    """

    size_mm: NDArray[np.float64]
    base_color: NDArray[np.float32]
    metallic: NDArray[np.float32]
    roughness: NDArray[np.float32]
    specular: NDArray[np.float32]
    specular_color: NDArray[np.float32]
    ior: float
    fit_error: NDArray[np.float32]
    normal: NDArray[np.float32] | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def resolution(self) -> tuple[int, int]:
        """(Ry, Rx): rows and columns of the maps."""
        return self.base_color.shape[0], self.base_color.shape[1]

    @property
    def f0(self) -> NDArray[np.float32]:
        """Dielectric normal-incidence reflectance min(1, f0(ior) · specularColor), (Ry, Rx, 3)."""
        return np.minimum(1.0, ior_to_f0(self.ior) * self.specular_color).astype(np.float32)

    def packed(self) -> NDArray[np.float64]:
        """Per-texel packed parameters (Ry, Rx, 9) of ``_kernels.gltf_brdf``."""
        return np.ascontiguousarray(
            np.concatenate(
                [
                    self.base_color,
                    self.metallic[..., None],
                    self.roughness[..., None],
                    self.specular[..., None],
                    self.f0,
                ],
                axis=2,
            ),
            np.float64,
        )

    def eval(self, uv: ArrayLike, wi: ArrayLike, wo: ArrayLike) -> NDArray[np.float64]:
        """ρ of the fitted glTF material, with the conventions of :meth:`SVBRDF.eval`.

        ``uv`` (N, 2) in [0, 1] (values blended bilinearly between texels, as SVBRDF.eval
        does), ``wi``, ``wo`` (N, 3) unit vectors in the local frame; the normal map, if any,
        is applied. Returns (N, 3) linear RGB in 1/sr, no cosine factor.
        """
        uv = as_vectors(uv, "uv", dim=2)
        wi = as_vectors(wi, "wi")
        wo = as_vectors(wo, "wo")
        if not (len(uv) == len(wi) == len(wo)):
            raise InputError(f"uv, wi and wo differ in length: {len(uv)}, {len(wi)}, {len(wo)}")
        if not (np.all(np.isfinite(uv)) and np.all(np.isfinite(wi)) and np.all(np.isfinite(wo))):
            raise InputError("uv, wi and wo must be finite (no NaN or inf)")
        normal = self.normal if self.normal is not None else np.zeros((1, 1, 3), np.float32)
        return K.eval_pbr(
            self.packed(),
            np.ascontiguousarray(normal, np.float64),
            self.normal is not None,
            uv,
            wi,
            wo,
        )

    def summary(self) -> dict[str, Any]:
        """Fit error over the fitted texels (mean, median, p95, max) and the fit's settings."""
        e = self.fit_error[np.isfinite(self.fit_error)].astype(np.float64)
        stats = (
            {"mean": e.mean(), "median": np.median(e), "p95": np.percentile(e, 95), "max": e.max()}
            if e.size
            else dict.fromkeys(("mean", "median", "p95", "max"), float("nan"))
        )
        out = {f"fit_error_{k}": float(v) for k, v in stats.items()}
        out["texels"] = int(e.size)
        out["ior"] = float(self.ior)
        out["metallic_fraction"] = float(np.mean(self.metallic > 0.5)) if e.size else 0.0
        out.update(self.info)
        return out


def _roughness_alphas() -> NDArray[np.float64]:
    lo, hi = ROUGHNESS_RANGE
    return np.exp(np.linspace(math.log(lo * lo), math.log(hi * hi), N_NODES))


@dataclass
class _Tables:
    """Gram tables of the glTF basis against itself and the chart's basis [1/π, b_1 … b_J]."""

    alphas: NDArray[np.float64]  # (n,)
    gram: NDArray[np.float64]  # (n, 4, 4)
    cross: NDArray[np.float64]  # (n, 4, J + 1)
    q: NDArray[np.float64]  # (J + 1, J + 1)
    norm: float  # ∫∫ (n·i)² dω_i dω_o on the quadrature
    albedo: NDArray[np.float64]  # (views, J + 1): directional albedo of each chart basis function
    pairs: int  # direction pairs the fit integrates over


def _tables(chart, resolution: str, max_angle_deg: float | None) -> _Tables:
    full = Metric(chart, resolution=resolution)
    q = pair_quadrature(resolution)
    albedo = q.per_view(full.Phi * np.maximum(q.wi[:, 2], 0.0)[:, None])  # whole hemisphere
    keep = np.ones(len(q), bool)
    if max_angle_deg is not None and max_angle_deg < 90:  # as Metric(max_angle_deg=...) does
        c = math.cos(math.radians(max_angle_deg))
        keep = (q.wi[:, 2] >= c) & (q.wo[:, 2] >= c)
    wi = np.ascontiguousarray(q.wi[keep])
    wo = np.ascontiguousarray(q.wo[keep])
    weight = np.ascontiguousarray(full.W[keep])
    phi = np.ascontiguousarray(full.Phi[keep])
    alphas = _roughness_alphas()
    gram, cross = K.gram_tables(alphas, wi, wo, weight, phi)
    qform = phi.T @ (phi * weight[:, None])
    return _Tables(alphas, gram, cross, qform, float(weight.sum()), albedo, int(keep.sum()))


def _lobe_clusters(sv: SVBRDF) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Distinct rounded lobe-weight vectors (C, J) over the chart's lobes, and each texel's."""
    ry, rx = sv.resolution
    p, j = ry * rx, len(sv.chart.specular)
    idx = sv.lobe_index.reshape(p, -1).astype(np.int64)
    lw = np.nan_to_num(sv.lobe_weight.reshape(p, -1).astype(np.float64))
    dense = np.zeros((p, j))
    np.add.at(dense, (np.repeat(np.arange(p), idx.shape[1]), idx.ravel()), lw.ravel())
    key = np.round(dense * WEIGHT_STEP).astype(np.int32)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    u = uniq.astype(np.float64)
    tot = u.sum(axis=1, keepdims=True)
    u = np.divide(u, tot, out=np.zeros_like(u), where=tot > 0)
    return u, inverse.reshape(-1).astype(np.int64)


def _check_svbrdf(sv: Any) -> None:
    if not isinstance(sv, SVBRDF):
        raise InputError(
            "fit_pbr needs an SVBRDF",
            field="svbrdf",
            value=type(sv).__name__,
            hint="Load one with pocketrefl.load(folder)",
        )


def fit_pbr(
    svbrdf: SVBRDF,
    *,
    quadrature: str = "coarse",
    max_angle_deg: float | None = 80.0,
    progress: bool = False,
) -> PBRFit:
    """Fit glTF 2.0 PBR parameters to every texel of a reconstructed SVBRDF.

    Parameters
    ----------
    svbrdf
        The reconstruction (:func:`pocketrefl.load`), Eq. 3 of Ren et al. 2011.
    quadrature
        Pair quadrature of the error integral (:func:`pocketrefl.brdf.metrics.quadrature`):
        ``"coarse"`` (10,752 direction pairs), ``"default"`` or ``"fine"``.
    max_angle_deg
        Fit (and measure the error) over the light and view directions within this angle of
        the normal, as :class:`pocketrefl.validate.errors.Metric` does (the project's
        "θ ≤ 80°" variant); ``None`` takes the whole hemisphere, where the grazing Fresnel and
        V-groove terms of the chart's Cook–Torrance references dominate the L2 error.
    progress
        Show a progress bar.

    Returns
    -------
    PBRFit
        The maps, the material's IOR, the per-texel fit error and ``info`` (clusters, time).
    """
    _check_svbrdf(svbrdf)
    check_method(quadrature, RESOLUTIONS, "quadrature")
    t_start = time.perf_counter()
    if max_angle_deg is not None and not (
        isinstance(max_angle_deg, int | float) and 0 < max_angle_deg <= 90
    ):
        raise InputError(
            "max_angle_deg must be None or a number in (0, 90]",
            field="max_angle_deg",
            value=max_angle_deg,
        )
    tab = _tables(svbrdf.chart, quadrature, max_angle_deg)
    t_tables = time.perf_counter() - t_start
    ry, rx = svbrdf.resolution
    p = ry * rx
    d = np.ascontiguousarray(svbrdf.diffuse.reshape(p, 3), np.float64)
    s = np.ascontiguousarray(svbrdf.specular.reshape(p, 3), np.float64)
    ok = (
        np.isfinite(svbrdf.residual.reshape(p))
        & np.all(np.isfinite(d), axis=1)
        & np.all(np.isfinite(s), axis=1)
    )
    d[~ok] = 0.0
    s[~ok] = 0.0
    d, s = np.maximum(d, 0.0), np.maximum(s, 0.0)
    u, cluster = _lobe_clusters(svbrdf)
    theta = np.zeros((p, 8))
    tpos = np.zeros(p)
    a_max = np.max(d + s, axis=1)  # the albedo at normal view, d + s (b_j normalized there)
    order = np.argsort(cluster, kind="stable")
    bounds = np.searchsorted(cluster[order], np.arange(0, len(u) + _CHUNK, _CHUNK))
    with progress_bar(progress) as bar:
        task = bar.add_task("PBR fit", total=p)
        for c0, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
            if hi > lo:
                sel = order[lo:hi]
                first = c0 * _CHUNK
                th, tp, am = _fit_chunk(d[sel], s[sel], u[first : first + _CHUNK],
                                        cluster[sel] - first, tab)  # fmt: skip
                theta[sel], tpos[sel] = th, tp
                a_max[sel] = np.maximum(a_max[sel], am)
                bar.advance(task, len(sel))
    fit = _assemble(svbrdf, theta, tpos, tab, ok)
    # the exported IOR may clip a few f0 values: the error is that of the exported material
    theta[:, 5:8] = fit.f0.reshape(p, 3)
    err2 = _errors(d, s, u, cluster, theta, tpos, tab)
    e = np.sqrt(np.maximum(err2 / 3.0, 0.0) / tab.norm) / np.maximum(a_max, 1e-300)
    e[~ok | (a_max <= 0)] = np.nan
    fit.fit_error = e.reshape(ry, rx).astype(np.float32)
    fit.info = {
        "quadrature": quadrature,
        "max_angle_deg": max_angle_deg,
        "pairs": int(tab.pairs),
        "clusters": int(len(u)),
        "tables_s": round(t_tables, 3),
        "time_s": round(time.perf_counter() - t_start, 3),
    }
    return fit


def _fit_chunk(d, s, uc, local, tab: _Tables):
    """Fit the texels of a chunk of clusters: θ (P, 8), table positions (P,) and A_max over
    the quadrature's views (P,)."""
    n, j = tab.cross.shape[0], tab.cross.shape[2] - 1
    lobes = tab.cross[:, :, 1:].reshape(n * 4, j)
    hl_t = np.ascontiguousarray((uc @ lobes.T).reshape(len(uc), n, 4))  # Σ_j u_j ⟨φ_a, b_j⟩
    q0l = uc @ tab.q[0, 1:]
    qll = np.sum((uc @ tab.q[1:, 1:]) * uc, axis=1)
    t0 = K.shape_positions(tab.gram, hl_t, qll)
    h0_t = np.ascontiguousarray(tab.cross[:, :, 0])
    theta, tpos = K.fit_texels(d, s, local, t0, tab.gram, h0_t, hl_t, tab.q[0, 0], q0l, qll,
                                  _ITERATIONS, DIELECTRIC_F0_MAX)  # fmt: skip
    alb_l = uc @ tab.albedo[:, 1:].T  # (C, views): the lobe mixture's directional albedo
    per_view = (
        d[:, None, :] * tab.albedo[None, :, 0, None] + s[:, None, :] * alb_l[local][..., None]
    )
    return theta, tpos, per_view.max(axis=(1, 2))


def _errors(d, s, u, cluster, theta, tpos, tab) -> NDArray[np.float64]:
    """Squared error (summed over RGB) of given θ at given table positions, texel by texel."""
    tt = np.empty((len(d), 3))
    q0l = u @ tab.q[0, 1:]
    qll = np.sum((u @ tab.q[1:, 1:]) * u, axis=1)
    tt[:] = d**2 * tab.q[0, 0] + 2 * d * s * q0l[cluster, None] + s**2 * qll[cluster, None]
    return K.texel_errors(
        np.ascontiguousarray(theta), tpos, d, s, cluster, tab.gram,
        np.ascontiguousarray(tab.cross[:, :, 0]), np.ascontiguousarray(tab.cross[:, :, 1:]),
        np.ascontiguousarray(u), tt,
    )  # fmt: skip


def _assemble(sv: SVBRDF, theta, tpos, tab: _Tables, ok) -> PBRFit:
    """Maps from the fitted θ; the material's IOR from the largest dielectric f0 that matters."""
    ry, rx = sv.resolution
    log_a = np.interp(tpos, np.arange(len(tab.alphas)), np.log(tab.alphas))
    rough = np.sqrt(np.exp(log_a))
    base, metallic, spec, f0 = theta[:, 0:3], theta[:, 3], theta[:, 4], theta[:, 5:8]
    matters = ok & ((1.0 - metallic) * spec > 1e-2)
    f_ior = float(np.clip(f0[matters].max(), 0.04, DIELECTRIC_F0_MAX)) if np.any(matters) else 0.04
    ior = 1.5 if f_ior <= 0.04 else f0_to_ior(f_ior)
    f_ior = ior_to_f0(ior)
    color = np.clip(f0 / f_ior, 0.0, 1.0)
    rough[~ok] = 1.0

    def img(a, c=None):
        return a.reshape(ry, rx, *(() if c is None else (c,))).astype(np.float32)

    return PBRFit(
        size_mm=np.asarray(sv.size_mm, float),
        base_color=img(base, 3),
        metallic=img(metallic),
        roughness=img(rough),
        specular=img(spec),
        specular_color=img(color, 3),
        ior=float(ior),
        fit_error=np.zeros((ry, rx), np.float32),
        normal=None if sv.normal is None else sv.normal.copy(),
    )
