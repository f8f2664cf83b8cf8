"""The camera response estimated from the tiles' known albedos (capture/response_estimate.py).

Synthetic scans: every tile's linear value is exposure(t) x albedo (x a highlight bump in
some frames), encoded with a known curve; off the highlights the ratio to the Lambertian tile
is the albedo ratio exactly, so the fit must return the curve used.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.brdf import Lambert
from pocketrefl.capture.autodetect import Scan
from pocketrefl.capture.response import gamma_encode, srgb_encode
from pocketrefl.capture.response_estimate import estimate_response

ALBEDO = np.array(
    [[0.8, 0.8, 0.8], [0.3, 0.1, 0.05], [0.05, 0.2, 0.4], [0.6, 0.5, 0.4], [0.1, 0.1, 0.1]]
)


def _scan(encode, n=80, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    exposure = 0.4 + 0.3 * np.sin(t / 9.0) + 0.05 * rng.random(n)  # auto-exposure wander
    lin = exposure[None, :, None] * ALBEDO[:, None, :]
    for j in range(1, len(ALBEDO)):  # each glossy tile's highlight in its own frames
        bump = np.exp(-0.5 * ((t - 10 - 14 * j) / 2.0) ** 2)
        lin[j] *= 1 + 3 * bump[:, None]
    codes = np.rint(encode(np.clip(lin, 0, 1)) * 4095) / 4095  # 12-bit quantization
    return Scan(
        tiles=lin.astype(np.float32),
        tiles_code=codes.astype(np.float32),
        tiles_clipped=np.zeros((len(ALBEDO), n), np.float32),
        target=np.zeros((1, n), np.float32),
        lambertian=0,
        centres_mm=np.zeros((len(ALBEDO), 2)),
        roles=["lambertian"] + ["specular"] * (len(ALBEDO) - 1),
        names=[f"t{j}" for j in range(len(ALBEDO))],
    )


CHART = SimpleNamespace(tiles=[SimpleNamespace(brdf=Lambert(a)) for a in ALBEDO])


@pytest.mark.parametrize("gamma", [1.8, 2.2, 2.6])
def test_a_pure_gamma_is_recovered(gamma):
    est = estimate_response(_scan(lambda x: gamma_encode(x, gamma)), CHART)
    assert est.gamma == pytest.approx(gamma, rel=2e-3)
    assert est.best == {"type": "gamma", "gamma": pytest.approx(gamma, rel=2e-3)}
    assert est.rms_gamma < 0.01 < est.rms_srgb


def test_srgb_is_told_from_a_power_law():
    est = estimate_response(_scan(srgb_encode), CHART)
    assert est.best == {"type": "srgb"}
    assert est.rms_srgb < 0.01 < est.rms_gamma


def test_too_few_usable_tiles_is_an_input_error():
    dark = SimpleNamespace(
        tiles=[SimpleNamespace(brdf=Lambert(np.full(3, 0.8)))]
        + [SimpleNamespace(brdf=Lambert(np.full(3, 0.01)))] * 4
    )
    with pytest.raises(InputError, match="cannot estimate the camera response"):
        estimate_response(_scan(srgb_encode), dark)
