"""The LDR phone camera: auto-exposure and auto-white-balance that lag, noise, response, 8 bits.

Per frame, scene-linear radiance ``L`` (RGB) becomes a relative sensor value
``v_c = exposure(t) × wb_c(t) × L_c`` (1 = full scale), then

* shot noise (Gaussian of variance ∝ signal: ``full_well`` electrons at full scale) and read
  noise (``read_noise`` electrons, sd);
* the response curve (sRGB by default, or a pure gamma, or linear), quantization to
  ``2**bits - 1`` codes, clipping at the maximum code.

Auto-exposure meters the scene (centre-weighted mean luminance, or a high percentile) and moves
the log exposure towards ``key / meter`` by a fraction ``ae_lag`` per frame, offset by the
exposure compensation (stops, as a phone's exposure slider sets it); auto-white-balance
moves towards grey-world gains by ``awb_lag`` per frame and wanders slowly (seeded, ±5 %).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._shared.errors import InputError
from .._shared.validation import check_method
from . import _kernels as K
from .light import smooth_noise

__all__ = ["Sensor", "SensorRun", "METERING_METHODS", "RESPONSES", "response_decode"]

METERING_METHODS = ("center-protect", "center", "percentile")
RESPONSES = ("srgb", "gamma", "linear")
_LUM = np.array([0.2126, 0.7152, 0.0722])


def _srgb_decode(v: NDArray[np.float64]) -> NDArray[np.float64]:  # pragma: no cover
    return np.where(v <= 0.04045, v / 12.92, ((np.maximum(v, 0.04045) + 0.055) / 1.055) ** 2.4)


def response_decode(v: NDArray[np.float64], response: str, gamma: float) -> NDArray[np.float64]:
    """Encoded value in [0, 1] → linear value, for the sensor's response curve."""
    try:
        from ..capture.response import gamma_decode, srgb_decode
    except ImportError:  # pragma: no cover - private fallback
        srgb_decode = _srgb_decode

        def gamma_decode(x: Any, g: float = 2.2) -> Any:
            return np.clip(x, 0, None) ** g

    if response == "srgb":
        return srgb_decode(v)
    if response == "gamma":
        return gamma_decode(v, gamma)
    return np.asarray(v, float)


@dataclass
class Sensor:
    """Settings of the LDR phone camera.

    Parameters
    ----------
    response
        ``"srgb"`` (default), ``"gamma"`` or ``"linear"``: the encoding written to the frames
        (capture.json ``camera_response``).
    gamma
        Exponent of the ``"gamma"`` response.
    bits
        Bits per channel (8 → PNG uint8, up to 16).
    metering
        ``"center"``: drive the centre-weighted (Gaussian, sd 0.3 of the image size) mean
        luminance to ``key``; ``"percentile"``: drive the ``percentile`` of the luminance to
        ``highlight_key``; ``"center-protect"`` (default): the centre-weighted rule, but never
        brighter than the percentile rule allows (highlight protection, as phones do).
    key
        Linear sensor value the centre-weighted mean is driven to.
    percentile, highlight_key
        The luminance percentile metered for highlight protection and the sensor value it may
        reach (1 = full scale; the default 1.5 lets the top 0.2 % clip, but not wildly).
    max_protect
        Highlight protection darkens by at most this factor below the centre-weighted rule.
    ae_lag
        Fraction of the log-exposure error corrected per frame (first-order lag; 1 = instant).
    exposure_compensation
        Exposure compensation in stops (EV): the auto-exposure aims ``2**exposure_compensation``
        times brighter than its metering rule (both ``key`` and ``highlight_key``), as a phone's
        exposure slider does. The capture guide's -1 keeps white metals' highlights measured
        (docs/capture.md; *The capture guide's exposure* in docs/validation-history.md).
    exposure_jitter
        Standard deviation of an independent per-frame log-exposure error (0 = none, the
        default): an auto-exposure that hunts from frame to frame.
    awb_lag, awb_strength
        Per-frame fraction and strength (exponent of the grey-world gains) of auto-white-balance.
    awb_wander
        Peak relative per-channel gain wander (slow, seeded).
    full_well
        Electrons at full scale (shot noise: variance = signal in electrons).
    read_noise
        Read noise, electrons (sd).
    """

    response: str = "srgb"
    gamma: float = 2.2
    bits: int = 8
    metering: str = "center-protect"
    key: float = 0.035
    percentile: float = 99.8
    highlight_key: float = 1.5
    max_protect: float = 4.0
    ae_lag: float = 0.15
    exposure_compensation: float = 0.0
    exposure_jitter: float = 0.0
    awb_lag: float = 0.05
    awb_strength: float = 0.5
    awb_wander: float = 0.05
    full_well: float = 4000.0
    read_noise: float = 2.0

    def __post_init__(self) -> None:
        check_method(self.response, RESPONSES, "camera response")
        check_method(self.metering, METERING_METHODS, "metering method")
        if not (1 <= int(self.bits) <= 16):
            raise InputError("bits must lie in [1, 16]", field="bits", value=self.bits)
        for name, lo, hi in (
            ("key", 1e-4, 1.0),
            ("max_protect", 1.0, 1e6),
            ("highlight_key", 1e-4, 100.0),
            ("ae_lag", 0.0, 1.0),
            ("exposure_compensation", -8.0, 8.0),
            ("exposure_jitter", 0.0, 1.0),
            ("awb_lag", 0.0, 1.0),
            ("awb_strength", 0.0, 1.0),
            ("awb_wander", 0.0, 0.5),
            ("percentile", 0.0, 100.0),
            ("gamma", 0.1, 10.0),
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and lo <= v <= hi):
                raise InputError(f"{name} must lie in [{lo}, {hi}]", field=name, value=v)
        if not (self.full_well > 0):
            raise InputError("full_well must be positive", field="full_well", value=self.full_well)
        if not (self.read_noise >= 0):
            raise InputError("read_noise must be >= 0", field="read_noise", value=self.read_noise)

    @property
    def max_code(self) -> int:
        return (1 << int(self.bits)) - 1

    def camera_response(self) -> dict[str, Any]:
        """capture.json ``camera_response`` (formats.md)."""
        if self.response == "gamma":
            return {"type": "gamma", "gamma": float(self.gamma)}
        return {"type": self.response}

    def thresholds(self) -> NDArray[np.float64]:
        """Linear values where the code steps from c to c + 1, shape ``(max_code,)``."""
        c = np.arange(self.max_code, dtype=np.float64)
        return np.ascontiguousarray(
            response_decode((c + 0.5) / self.max_code, self.response, self.gamma)
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class SensorRun:
    """The camera's state over one capture: call :meth:`expose` frame by frame, in order.

    Parameters
    ----------
    sensor
        The settings.
    width, height
        Image size (px).
    n_frames
        Number of frames (for the wander curves).
    seed
        Seeds the wander and the noise.
    """

    sensor: Sensor
    width: int
    height: int
    n_frames: int
    seed: int = 0
    exposure: NDArray[np.float64] = field(init=False)
    wb: NDArray[np.float64] = field(init=False)
    meter: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        n = int(self.n_frames)
        rng = np.random.default_rng([int(self.seed), 0x5E50])
        self._wander = 1.0 + self.sensor.awb_wander * np.stack(
            [smooth_noise(rng, n, modes=4, cycles=2.0) for _ in range(3)], axis=1
        )
        c, r = np.meshgrid(
            (np.arange(self.width) + 0.5) / self.width - 0.5,
            (np.arange(self.height) + 0.5) / self.height - 0.5,
        )
        w = np.exp(-0.5 * (c**2 + r**2) / 0.3**2).ravel()
        self._weights = (w / w.sum()).astype(np.float32)
        self._thr = self.sensor.thresholds()
        edges = np.arange(65537, dtype=np.float64) / 65536
        self._lut = np.ascontiguousarray(
            np.searchsorted(self._thr, edges, side="right"), dtype=np.int64
        )
        self._stride = max(1, (self.width * self.height) // 250_000)  # percentile subsample
        self.exposure = np.full(n, np.nan)
        self.wb = np.full((n, 3), np.nan)
        self.meter = np.full(n, np.nan)
        self._log_e: float | None = None
        self._jitter = self.sensor.exposure_jitter * np.random.default_rng(
            [int(self.seed), 0x717E]
        ).standard_normal(n)
        self._log_wb: NDArray[np.float64] | None = None

    def _targets(self, rad: NDArray[np.float32]) -> tuple[float, float, NDArray[np.float64]]:
        s = self.sensor
        rgb = self._weights @ rad  # centre-weighted mean RGB
        grey = max(float(rgb @ _LUM), 1e-12)
        le = np.log(s.key / grey)
        m = grey
        if s.metering != "center":
            lum = rad[:: self._stride] @ _LUM.astype(np.float32)
            k = min(int(s.percentile / 100 * (len(lum) - 1)), len(lum) - 1)
            p = max(float(np.partition(lum, k)[k]), 1e-12)
            lp = np.log(s.highlight_key / p)
            if s.metering == "percentile":
                le, m = lp, p
            elif lp < le:
                le, m = max(lp, le - np.log(s.max_protect)), p
        le += s.exposure_compensation * np.log(2.0)
        wb = (grey / np.maximum(rgb, 1e-12)) ** s.awb_strength
        wb = np.clip(wb / wb[1], 0.5, 2.0)
        return m, float(le), np.log(wb)

    def update(self, rad: NDArray[np.float32], frame: int) -> None:
        """Meter frame ``frame`` (scene-linear ``(H*W, 3)``) and advance the AE/AWB state."""
        s = self.sensor
        m, le, lwb = self._targets(rad)
        if self._log_e is None or self._log_wb is None:
            self._log_e, self._log_wb = le, lwb  # converged at the start
        else:
            self._log_e += s.ae_lag * (le - self._log_e)
            self._log_wb = self._log_wb + s.awb_lag * (lwb - self._log_wb)
        self.meter[frame] = m
        self.exposure[frame] = float(np.exp(self._log_e + self._jitter[frame]))
        self.wb[frame] = np.exp(self._log_wb) * self._wander[frame]

    def copy_state(self, src: int, dst: int) -> None:
        """Give frame ``dst`` the exposure and white balance of frame ``src`` (light-off frame)."""
        self.exposure[dst] = self.exposure[src]
        self.wb[dst] = self.wb[src]
        self.meter[dst] = np.nan

    def encode(self, rad: NDArray[np.float32], frame: int) -> NDArray[Any]:
        """Codes of frame ``frame`` with its recorded state: ``(H, W, 3)`` uint8 / uint16."""
        s = self.sensor
        gain = np.ascontiguousarray(self.exposure[frame] * self.wb[frame], dtype=np.float64)
        rng = np.random.default_rng([int(self.seed), 0xC0DE, int(frame)])
        noise = rng.standard_normal((rad.shape[0], 3), dtype=np.float32)
        dtype = np.uint8 if s.max_code <= 255 else np.uint16
        out = np.empty((rad.shape[0], 3), dtype)
        K.sensor_encode(
            rad, gain, float(s.full_well), float(s.read_noise), self._thr, self._lut, noise, out
        )
        return out.reshape(self.height, self.width, 3)

    def expose(self, rad: NDArray[np.float32], frame: int) -> NDArray[Any]:
        """:meth:`update` then :meth:`encode`."""
        self.update(rad, frame)
        return self.encode(rad, frame)

    def to_dict(self) -> dict[str, Any]:
        return {
            "settings": self.sensor.to_dict(),
            "model": "v = exposure * wb_c * radiance; shot + read noise; response; quantize",
            "frames": [
                {
                    "frame": i,
                    "exposure": float(self.exposure[i]),
                    "wb": [float(v) for v in self.wb[i]],
                    "meter": None if not np.isfinite(self.meter[i]) else float(self.meter[i]),
                }
                for i in range(len(self.exposure))
            ],
        }
