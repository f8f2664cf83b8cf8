"""The camera response, estimated from the capture itself (method.md §4, step 1).

The chart's tiles have *known* diffuse albedos d_j (per channel; formats.md). In a frame where
a tile is far from its highlight, its linear value is, like the Lambertian tile's, the
irradiance times the exposure and white balance of that frame times its albedo, so the ratio
of the two *linear* values is the ratio of the albedos, whatever the frame:

    f⁻¹(c_j(t)) / f⁻¹(c_L(t)) = d_j / d_L

(f⁻¹: the response, c: code values). Under a pure power law f⁻¹(c) = (c / c_max)^γ this reads
``log(c_j / c_L) = log(d_j / d_L) / γ``: a line through the origin whose slope is 1/γ. Under
sRGB the prediction is ``c_j = srgb_encode(srgb_decode(c_L) · d_j / d_L)``.

:func:`estimate_response` collects, for every tile channel with a clear diffuse albedo
(d_j ≥ ``MIN_ALBEDO``), the median code ratio over its off-highlight frames (the fifth of its
frames with the lowest ratio, the Lambertian tile between 15 % and 90 % of full scale), fits γ
by least squares on the log ratios and compares the residual with sRGB's. It reports both and
picks the better (:class:`ResponseEstimate`).

Accuracy (``docs/capture.md``): on simulated 320 × 180 × 120 captures whose sensor used a known
pure gamma (1.8, 2.2, 2.6; two seeds each) the estimate is 2.7–2.9 % high (1.85, 2.26, 2.67).
What biases it upwards: the tiles' specular tails and the ambient light add to their diffuse
reflection. An sRGB capture is fitted about as well by a gamma of 2.0 (the residuals differ
by under 10 %): the estimate tells gammas apart, not sRGB from a 2.0 power law.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .response import srgb_decode, srgb_encode

__all__ = ["ResponseEstimate", "estimate_response", "tile_ratios", "MIN_ALBEDO"]

MIN_ALBEDO = 0.03
"""Tile channels with a smaller diffuse albedo are left out (ambient and tails dominate)."""
_LAMB_RANGE = (0.15, 0.90)  # the Lambertian tile's code range (fraction of full scale) used
_OFF_PEAK = (0.0, 20.0)  # percentiles of a tile's own ratios: its off-highlight frames


@dataclass
class ResponseEstimate:
    """The response estimated from the chart tiles.

    Attributes
    ----------
    gamma
        Best pure power-law exponent (linear = code ** gamma).
    rms_gamma, rms_srgb
        RMS of the log code-ratio residuals under that gamma and under sRGB.
    best
        The ``camera_response`` object (formats.md) of the better fit.
    points
        Tile channels used.
    ratios
        ``(points, 2)``: the albedo ratio d_j / d_L and the median code ratio c_j / c_L.
    """

    gamma: float
    rms_gamma: float
    rms_srgb: float
    best: dict[str, Any]
    points: int
    ratios: NDArray[np.float64] = field(repr=False)
    lambertian_code: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {
            "gamma": round(self.gamma, 4),
            "rms_gamma": round(self.rms_gamma, 5),
            "rms_srgb": round(self.rms_srgb, 5),
            "best": self.best,
            "points": self.points,
        }


def tile_ratios(
    codes: NDArray[Any],
    albedo: NDArray[Any],
    lambertian: int,
    *,
    frames: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Albedo ratios and median off-highlight code ratios of every usable tile channel.

    Parameters
    ----------
    codes
        ``(n_tiles, N, 3)`` mean code values over the maximum code (0 … 1) per tile and frame.
    albedo
        ``(n_tiles, 3)`` diffuse albedos d_j.
    lambertian
        Row of the Lambertian tile.
    frames
        Frames to use (default: all).

    Returns
    -------
    a, q, cL : (M,) float64
        Albedo ratio d_j / d_L, median code ratio c_j / c_L, and the median Lambertian code of
        the frames used, per tile channel kept.
    """
    c = np.asarray(codes, np.float64)
    if frames is not None:
        c = c[:, np.asarray(frames)]
    alb = np.asarray(albedo, np.float64)
    cl = c[lambertian]  # (N, 3)
    ok = (cl > _LAMB_RANGE[0]) & (cl < _LAMB_RANGE[1])
    a_out, q_out, cl_out = [], [], []
    for j in range(c.shape[0]):
        if j == lambertian:
            continue
        for ch in range(3):
            if alb[j, ch] < MIN_ALBEDO or not ok[:, ch].any():
                continue
            with np.errstate(invalid="ignore", divide="ignore"):
                q = c[j, ok[:, ch], ch] / cl[ok[:, ch], ch]
            good = np.isfinite(q) & (q > 0)
            if good.sum() < 5:
                continue
            q, lv = q[good], cl[ok[:, ch], ch][good]
            lo, hi = np.percentile(q, _OFF_PEAK)
            sel = (q >= lo) & (q <= hi)
            a_out.append(alb[j, ch] / alb[lambertian, ch])
            q_out.append(float(np.median(q[sel])))
            cl_out.append(float(np.median(lv[sel])))
    return np.array(a_out), np.array(q_out), np.array(cl_out)


def estimate_response(scan: Any, chart: Any, *, frames: Any = None) -> ResponseEstimate:
    """Estimate the camera response from a :class:`~pocketrefl.capture.autodetect.Scan`.

    Parameters
    ----------
    scan
        Per-frame tile code means (``scan.tiles_code``).
    chart
        The chart (its tiles' diffuse albedos, from their BRDFs: ``brdf.split``).
    frames
        Frames to use (default: every frame; give the lit ones).

    Raises
    ------
    InputError
        Fewer than 3 tile channels have a usable diffuse albedo and exposure.
    """
    from ..brdf.split import split

    alb = np.array([split(t.brdf).d for t in chart.tiles], np.float64)
    a, q, cl = tile_ratios(scan.tiles_code, alb, scan.lambertian, frames=frames)
    if a.size < 3:
        raise InputError(
            f"cannot estimate the camera response: only {a.size} tile channels have a diffuse "
            f"albedo of at least {MIN_ALBEDO} and a usable exposure",
            field="camera_response",
            hint="Give camera_response in capture.json (sRGB is the default)",
        )
    x, y = np.log(a), np.log(q)
    inv_g = float(np.sum(x * y) / np.sum(x * x))  # least squares slope through the origin
    gamma = 1.0 / inv_g if inv_g > 0 else float("inf")
    rms_g = float(np.sqrt(np.mean((y - inv_g * x) ** 2)))
    pred = srgb_encode(srgb_decode(cl) * a) / cl
    rms_s = float(np.sqrt(np.mean((y - np.log(np.maximum(pred, 1e-9))) ** 2)))
    best: dict[str, Any] = (
        {"type": "srgb"} if rms_s <= rms_g else {"type": "gamma", "gamma": round(gamma, 3)}
    )
    return ResponseEstimate(
        gamma, rms_g, rms_s, best, int(a.size), np.c_[a, q], float(np.median(cl))
    )
