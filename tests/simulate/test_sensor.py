"""The LDR camera: noise statistics, response, clipping, AE lag, AWB wander."""

from __future__ import annotations

import numpy as np
import pytest

from pocketrefl import InputError
from pocketrefl.capture.response import srgb_decode
from pocketrefl.simulate import Sensor, SensorRun


def _run(sensor, n=400, frames=3):
    return SensorRun(sensor, n, 1, frames, seed=1)


def test_shot_noise_variance_proportional_to_signal():
    s = Sensor(response="linear", bits=16, full_well=4000, read_noise=0.0, awb_wander=0.0)
    run = SensorRun(s, 20000, 1, 2, seed=0)
    run.exposure[:] = 1.0
    run.wb[:] = 1.0
    for level in (0.05, 0.2, 0.6):
        rad = np.full((20000, 3), level, np.float32)
        v = run.encode(rad, 0).astype(float) / s.max_code
        assert v.mean() == pytest.approx(level, rel=2e-3)
        assert v.var() == pytest.approx(level / 4000, rel=0.05)


def test_srgb_quantization_and_clipping():
    s = Sensor(full_well=1e12, read_noise=0.0)  # practically noiseless
    run = _run(s)
    run.exposure[:] = 1.0
    run.wb[:] = 1.0
    lin = np.linspace(0, 1.5, 400, dtype=np.float32)
    codes = run.encode(np.repeat(lin[:, None], 3, 1), 0)[0, :, 0].astype(int)
    assert np.all(np.diff(codes) >= 0) and codes[0] == 0 and codes[-1] == 255
    assert np.all(codes[lin >= 1.0] == 255)
    ok = lin < 1
    back = srgb_decode(codes[ok] / 255)
    step = np.gradient(srgb_decode(np.arange(256) / 255))[codes[ok]]
    assert np.all(np.abs(back - lin[ok]) <= 0.51 * step + 1e-7)


def test_auto_exposure_lags():
    s = Sensor(ae_lag=0.2, awb_wander=0.0)
    run = SensorRun(s, 64, 64, 40, seed=0)
    bright = np.full((64 * 64, 3), 1.0, np.float32)
    run.update(bright, 0)
    e0 = run.exposure[0]
    assert e0 == pytest.approx(s.key / 1.0, rel=1e-5)
    for i in range(1, 40):
        run.update(bright * 4, i)  # the scene gets 4x brighter
    e = run.exposure
    assert e[1] == pytest.approx(e0 * (1 / 4) ** 0.2, rel=1e-5)  # a fifth of the log step
    assert np.all(np.diff(e[1:]) < 0) and e[-1] == pytest.approx(e0 / 4, rel=0.01)


@pytest.mark.parametrize("metering", ["center", "percentile", "center-protect"])
@pytest.mark.parametrize("ev", [-2.0, -1.0, 0.5])
def test_exposure_compensation_scales_the_metered_exposure_by_two_to_the_ev(metering, ev):
    """Exposure compensation (a phone's EV slider) multiplies whatever the metering rule asks
    for by exactly 2**ev, in every metering mode, and the lag then follows the new target."""
    rng = np.random.default_rng(3)
    scene = rng.uniform(0.0, 2.0, (32 * 32, 3)).astype(np.float32)
    scene[:10] = 40.0  # a highlight the percentile rule protects
    base, comp = (
        SensorRun(Sensor(metering=metering, exposure_compensation=c), 32, 32, 5, seed=0)
        for c in (0.0, ev)
    )
    for i in range(5):
        base.update(scene * (1 + i), i)
        comp.update(scene * (1 + i), i)
    np.testing.assert_allclose(comp.exposure / base.exposure, 2.0**ev, rtol=1e-12)


def test_awb_wander_bounded_and_seeded():
    s = Sensor(awb_wander=0.05, awb_strength=0.0)
    a = SensorRun(s, 8, 8, 500, seed=2)
    grey = np.full((64, 3), 0.3, np.float32)
    for i in range(500):
        a.update(grey, i)
    assert np.all(np.abs(a.wb - 1) <= 0.05 + 1e-9) and np.abs(a.wb - 1).max() > 0.02
    b = SensorRun(s, 8, 8, 500, seed=2)
    for i in range(500):
        b.update(grey, i)
    np.testing.assert_array_equal(a.wb, b.wb)


def test_sensor_arguments():
    with pytest.raises(InputError, match="camera response"):
        Sensor(response="log")
    with pytest.raises(InputError, match="metering"):
        Sensor(metering="spot")
    with pytest.raises(InputError, match="full_well"):
        Sensor(full_well=0)
    with pytest.raises(InputError, match="exposure_compensation"):
        Sensor(exposure_compensation=float("nan"))
    assert Sensor(response="gamma", gamma=2.2).camera_response() == {"type": "gamma", "gamma": 2.2}
