"""Per-texel and per-material BRDF errors with the metric of Ngan et al. 2005.

The reconstructed BRDF of a texel is linear in its coefficients (Eq. 3)::

    ρ'_c = d_c φ_0 + s_c Σ_j w_j φ_j,      φ_0 = 1/π,  φ_j = b_j (chart lobes)

so the squared metric of :func:`pocketrefl.brdf.metrics.ngan_error` is a quadratic form in
x_c = [d_c, s_c w_1, …, s_c w_J]: E² = mean_c (x_cᵀ Q x_c − 2 x_cᵀ q_c + t_c) / D, with Q, q, t
integrated once on the metric's quadrature. Every texel then costs O(J²) instead of a full
hemisphere integral, and the result equals the direct integral to rounding.

``max_angle_deg`` leaves out the pairs whose light or view is further than that from the
normal (grazing directions, which a fixed-view capture never observes and where the fitted
Fresnel terms of the MERL fits dominate the integral); ``None`` integrates the whole hemisphere.
The normalization A_max is always the reference's largest directional albedo over the whole
hemisphere.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from ..brdf.metrics import max_albedo, quadrature
from ..brdf.split import split
from ..svbrdf import SVBRDF
from ..svbrdf.svbrdf import lobe_norms
from .groundtruth import GroundTruth

__all__ = [
    "MaterialError",
    "Metric",
    "ObservedErrors",
    "basis",
    "span_errors",
    "material_errors",
    "observed_errors",
    "svbrdf_errors",
    "texel_errors",
]


@dataclass
class MaterialError:
    """Error of one target material: mean/median/95th percentile over its interior texels, and
    the error of the material's mean reconstructed BRDF (``of_mean``)."""

    name: str
    texels: int
    mean: float
    median: float
    p95: float
    of_mean: float
    diffuse_true: NDArray[np.float64]
    diffuse_est: NDArray[np.float64]
    specular_true: NDArray[np.float64]
    specular_est: NDArray[np.float64]
    extra: dict[str, float] = field(default_factory=dict)


def basis(
    chart, wi: NDArray[np.float64], wo: NDArray[np.float64], norms=None
) -> NDArray[np.float64]:
    """[1/π, b_1, …, b_J] at the pairs (wi, wo): (N, J+1), zero below the horizon.

    A reconstruction's BRDF is ``x_c · basis`` with x from :func:`coefficients` (Eq. 3).
    ``norms``: the chart's :func:`~pocketrefl.svbrdf.svbrdf.lobe_norms` when already known.
    """
    norms = lobe_norms(chart) if norms is None else norms
    up = ((wi[:, 2] > 0) & (wo[:, 2] > 0)).astype(float)
    cols = [up / np.pi]
    for t, nrm in zip(chart.specular, norms, strict=True):
        cols.append(t.brdf.eval_specular(wi, wo).sum(axis=1) / nrm)
    return np.stack(cols, axis=1)


class Metric:
    """The quadratic form of the Ngan error over a chart's basis [1/π, b_1, …, b_J]."""

    def __init__(
        self,
        chart,
        *,
        resolution: str = "default",
        max_angle_deg: float | None = None,
        directions=None,
        norms=None,
    ) -> None:
        if directions is not None:  # explicit (wi, wo[, weights]), e.g. the observed pairs
            wi, wo = directions[0], directions[1]
            w = directions[2] if len(directions) > 2 else np.ones(len(wi))
        else:
            q = quadrature(resolution)
            wi, wo, w = q.wi, q.wo, q.weights
        if max_angle_deg is not None and max_angle_deg < 90:
            c = np.cos(np.radians(max_angle_deg))
            keep = (wi[:, 2] >= c) & (wo[:, 2] >= c)
            wi, wo, w = wi[keep], wo[keep], w[keep]
        self.wi, self.wo = wi, wo
        self.W = w * wi[:, 2] ** 2
        self.D = float(np.sum(self.W))
        self.Phi = basis(chart, wi, wo, norms)  # (N, J+1)
        self.Q = self.Phi.T @ (self.Phi * self.W[:, None])
        self._terms: dict[int, tuple] = {}

    def terms(self, brdf) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """q_c = Φᵀ W ρ_c (J+1, 3), t_c = Σ W ρ_c² (3,) and A_max of a reference BRDF.

        Kept per reference (the BRDF object itself is held, so its id stays unique).
        """
        key = id(brdf)
        if key not in self._terms:
            rho = brdf.eval(self.wi, self.wo)  # (N, 3)
            qc = self.Phi.T @ (rho * self.W[:, None])  # (J+1, 3)
            tc = np.sum(rho**2 * self.W[:, None], axis=0)  # (3,)
            self._terms[key] = (brdf, qc, tc, max_albedo(brdf))
        _, qc, tc, a_max = self._terms[key]
        return qc, tc, a_max

    def floor(self, brdf) -> float:
        """Error of the best non-negative combination of the basis, per channel, for ``brdf``:
        min_x ≥ 0 of xᵀQx − 2xᵀq_c + t_c, in Gram form (no estimate can do better)."""
        from ..reconstruct.nnls import nnls_gram

        qc, tc, a_max = self.terms(brdf)
        res2 = [nnls_gram(self.Q, qc[:, c], float(tc[c]))[1] for c in range(3)]
        return float(np.sqrt(max(np.mean(res2), 0.0) / self.D) / a_max)

    def errors(self, brdf, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Errors of coefficient vectors x (S, 3, J+1) against ``brdf``: (S,)."""
        qc, tc, a_max = self.terms(brdf)
        quad = np.einsum("sck,kl,scl->sc", x, self.Q, x)
        lin = np.einsum("sck,kc->sc", x, qc)
        e2 = np.maximum((quad - 2 * lin + tc[None, :]).mean(axis=1) / self.D, 0.0)
        return np.sqrt(e2) / a_max


def span_errors(chart, brdfs: dict[str, object], *, max_angle_deg: float | None = None):
    """The chart's span floor: each BRDF's error at its best non-negative combination.

    The best d/π + Σ_j u_j b_j over all the chart's references, per channel, fitted with the
    metric's own weights (whole hemisphere, or θ ≤ ``max_angle_deg``): a lower bound on the
    error of any reconstruction from that chart, whatever the capture observed. ``brdfs`` maps
    names to BRDFs; returns name → error.
    """
    m = Metric(chart, max_angle_deg=max_angle_deg)
    return {name: m.floor(brdf) for name, brdf in brdfs.items()}


def coefficients(sv: SVBRDF) -> NDArray[np.float64]:
    """x = [d_c, s_c w_1, …, s_c w_J] of every texel: (P, 3, J+1)."""
    ry, rx = sv.resolution
    J = len(sv.chart.specular)
    P = ry * rx
    w = np.zeros((P, J))
    idx = sv.lobe_index.reshape(P, -1).astype(np.int64)
    lw = sv.lobe_weight.reshape(P, -1).astype(np.float64)
    np.add.at(w, (np.repeat(np.arange(P), idx.shape[1]), idx.ravel()), lw.ravel())
    x = np.empty((P, 3, J + 1))
    x[:, :, 0] = sv.diffuse.reshape(P, 3)
    x[:, :, 1:] = sv.specular.reshape(P, 3)[:, :, None] * w[:, None, :]
    return x


def texel_errors(
    sv: SVBRDF,
    gt: GroundTruth,
    *,
    resolution: str = "default",
    erode: int = 1,
    max_angle_deg: float | None = None,
    metric: Metric | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Ngan et al. 2005 error of every texel against its true material.

    Returns
    -------
    errors : (Ry, Rx)
        Dimensionless error (NaN where the texel straddles a material boundary or was not
        reconstructed).
    index : (Ry, Rx)
        True material index of each texel (−1 at boundaries).
    """
    metric = metric or Metric(sv.chart, resolution=resolution, max_angle_deg=max_angle_deg)
    idx = gt.at_texels(sv.resolution, erode=erode)
    x = coefficients(sv)
    err = np.full(idx.size, np.nan)
    flat = idx.ravel()
    for m, brdf in enumerate(gt.brdfs):
        sel = np.nonzero(flat == m)[0]
        if sel.size:
            err[sel] = metric.errors(brdf, x[sel])
    err[~np.isfinite(sv.residual.ravel())] = np.nan
    return err.reshape(sv.resolution), idx


class ObservedErrors:
    """Errors over the (light, view) pairs a simulated capture observed, per material.

    Up to ``per_material`` interior texels per material are picked once (seeded, among the
    texels ``sv`` reconstructed), each with the metric over its own observed pairs
    (:func:`~pocketrefl.validate.groundtruth.observed_directions`, every ``frame_step``-th lit
    frame); :meth:`errors` then
    evaluates any reconstruction on the same grid (e.g. every ablation of one capture) at those
    texels and returns the mean per material name.
    """

    def __init__(
        self,
        sv: SVBRDF,
        gt: GroundTruth,
        capture,
        *,
        per_material: int = 8,
        erode: int = 1,
        seed: int = 0,
        frame_step: int = 1,
    ) -> None:
        from .groundtruth import ObservedGeometry

        geometry = ObservedGeometry.load(capture)
        norms = lobe_norms(sv.chart)
        self.gt = gt
        self.resolution = sv.resolution
        idx = gt.at_texels(sv.resolution, erode=erode)
        ry, rx = sv.resolution
        rng = np.random.default_rng(seed)
        self.picks: dict[int, list[tuple[int, Metric]]] = {}
        for m in range(len(gt.names)):
            cand = np.nonzero(idx.ravel() == m)[0]
            cand = cand[np.isfinite(sv.residual.ravel()[cand])]
            if not cand.size:
                continue
            pick = rng.choice(cand, min(per_material, cand.size), replace=False)
            self.picks[m] = []
            for p in pick:
                r, c = divmod(int(p), rx)
                pt = ((c + 0.5) / rx * gt.size_mm[0], (r + 0.5) / ry * gt.size_mm[1])
                metric = Metric(
                    sv.chart, directions=geometry.at(pt, frame_step=frame_step), norms=norms
                )
                self.picks[m].append((int(p), metric))

    def floors(self) -> dict[str, float]:
        """The chart's span floor over each material's observed pairs (mean over its texels).

        The error of the best non-negative combination of all the chart's references, per
        channel, fitted over the texel's own observed pairs: a floor that no reconstruction
        from this chart can beat on what the capture saw. A material far above it is limited
        by the capture (clipping, locality, alignment), not by the chart.
        """
        return {
            self.gt.names[m]: float(
                np.mean([metric.floor(self.gt.brdfs[m]) for _, metric in picks])
            )
            for m, picks in self.picks.items()
        }

    def errors(self, sv: SVBRDF) -> dict[str, float]:
        """Mean observed-direction error of each material of ``sv`` (same grid and chart)."""
        if sv.resolution != self.resolution:
            raise InputError(
                "the SVBRDF's grid differs from the one the texels were picked on",
                value=[sv.resolution, self.resolution],
            )
        x = coefficients(sv)
        res = sv.residual.ravel()
        out = {}
        for m, picks in self.picks.items():
            brdf = self.gt.brdfs[m]
            errs = [
                metric.errors(brdf, x[p][None])[0] for p, metric in picks if np.isfinite(res[p])
            ]
            if errs:
                out[self.gt.names[m]] = float(np.mean(errs))
        return out


def observed_errors(
    sv: SVBRDF, gt: GroundTruth, capture, *, per_material: int = 8, erode: int = 1, seed: int = 0
) -> dict[str, float]:
    """Error of each material over the (light, view) pairs its texels were observed under.

    Up to ``per_material`` interior texels per material are evaluated, each over its own
    observed pairs (:func:`~pocketrefl.validate.groundtruth.observed_directions`); the mean is
    returned per material name (:class:`ObservedErrors` for several reconstructions).
    """
    return ObservedErrors(
        sv, gt, capture, per_material=per_material, erode=erode, seed=seed
    ).errors(sv)


def material_errors(
    sv: SVBRDF,
    gt: GroundTruth,
    *,
    resolution: str = "default",
    erode: int = 1,
    max_angle_deg: float | None = None,
) -> list[MaterialError]:
    """Per-material summary of :func:`texel_errors` (the paper's Fig. 8 bars)."""
    metric = Metric(sv.chart, resolution=resolution, max_angle_deg=max_angle_deg)
    err, idx = texel_errors(sv, gt, erode=erode, metric=metric)
    x = coefficients(sv)
    out = []
    for m, (name, brdf) in enumerate(zip(gt.names, gt.brdfs, strict=True)):
        sel = (idx.ravel() == m) & np.isfinite(err.ravel())
        if not np.any(sel):
            continue
        e = err.ravel()[sel]
        of_mean = float(metric.errors(brdf, x[sel].mean(axis=0)[None])[0])
        sp = split(brdf)
        out.append(
            MaterialError(
                name=name,
                texels=int(sel.sum()),
                mean=float(np.mean(e)),
                median=float(np.median(e)),
                p95=float(np.percentile(e, 95)),
                of_mean=of_mean,
                diffuse_true=np.asarray(sp.d),
                diffuse_est=sv.diffuse.reshape(-1, 3)[sel].mean(0),
                specular_true=np.asarray(sp.s),
                specular_est=sv.specular.reshape(-1, 3)[sel].mean(0),
            )
        )
    return out


def svbrdf_errors(
    estimate: SVBRDF,
    truth: SVBRDF,
    *,
    resolution: str = "default",
    max_angle_deg: float | None = None,
) -> NDArray[np.float64]:
    """Per-texel error of an SVBRDF against a true SVBRDF over the same chart and grid.

    Both are mixtures over the same basis, so E² is the quadratic form of the difference of the
    coefficient vectors; A_max is each true texel's largest directional albedo (over the
    quadrature's views and the channels). Returns (Ry, Rx).
    """
    from .._shared.errors import InputError

    if [t.name for t in estimate.chart.specular] != [t.name for t in truth.chart.specular]:
        raise InputError(
            "the two SVBRDFs use different chart references",
            hint="Compare SVBRDFs reconstructed with the same chart",
        )
    if estimate.resolution != truth.resolution:
        raise InputError(
            "the two SVBRDFs differ in resolution", value=[estimate.resolution, truth.resolution]
        )
    metric = Metric(truth.chart, resolution=resolution, max_angle_deg=max_angle_deg)
    xe, xt = coefficients(estimate), coefficients(truth)
    dx = xe - xt
    e2 = np.einsum("sck,kl,scl->sc", dx, metric.Q, dx).mean(axis=1) / metric.D
    q = quadrature(resolution)
    full = Metric(truth.chart, resolution=resolution)
    cos_i = np.maximum(q.wi[:, 2], 0.0)
    alb = q.per_view(full.Phi * cos_i[:, None])  # (views, J+1)
    a_max = np.einsum("vk,sck->svc", alb, xt).max(axis=(1, 2))
    err = np.sqrt(np.maximum(e2, 0.0)) / np.maximum(a_max, 1e-12)
    return err.reshape(truth.resolution)
