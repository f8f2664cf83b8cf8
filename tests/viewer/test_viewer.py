"""The WebGL viewer end to end in headless Chromium (software GL), and its data."""

from __future__ import annotations

import json
import urllib.request

import cv2
import numpy as np
import pytest
from tiny_svbrdf import random_svbrdf

from pocketrefl.viewer.data import LOBE_SIZE, env_lights, lobe_directions, lobe_tables, pack

SIZE = 192


@pytest.fixture
def page(chromium_context, viewer_url):
    """A fresh page with the viewer loaded; ``page.messages`` collects console errors."""
    pg = chromium_context.new_page()
    pg.messages = []
    pg.on("console", lambda m: pg.messages.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.messages.append(f"pageerror: {e}"))
    pg.goto(f"{viewer_url}?size={SIZE}")
    pg.evaluate("window.viewer.ready")
    yield pg
    pg.close()


def _shot(page) -> np.ndarray:
    png = page.locator("#view").screenshot()
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return img.astype(np.float64).mean(axis=2)


def _brightest(img: np.ndarray) -> np.ndarray:
    """(x, y) of the brightest region: the peak of the image blurred over ~1/20 of its size."""
    blur = cv2.GaussianBlur(img, (0, 0), img.shape[0] / 20)
    y, x = np.unravel_index(np.argmax(blur), blur.shape)
    return np.array([x, y], float)


def _drag_to(page, u, v):
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + u * box["width"], box["y"] + v * box["height"])
    page.mouse.down()
    page.mouse.move(box["x"] + u * box["width"] + 1, box["y"] + v * box["height"])
    page.mouse.up()


def test_page_loads_without_console_errors(page):
    assert "32 x 32 texels" in page.locator("#status").text_content()
    shaded = _shot(page)
    assert shaded.max() > 50  # something is lit
    for sel in (
        "input[name=show][value='1']",
        "input[name=show][value='3']",
        "input[name=show][value='4']",
        "input[name=show][value='0']",
        "input[name=light][value='1']",
    ):
        page.check(sel)
    env = _shot(page)
    assert np.abs(env - shaded).mean() > 1  # the environment lights it differently
    page.wait_for_function("!document.getElementById('pbr-box').disabled")
    page.check("#pbr")
    page.check("#split")
    assert page.messages == []


def test_moving_the_light_moves_the_highlight(page):
    """The overhead camera sees the point light's highlight between it and the centre, so it
    follows the light: right when the light goes right, down when it goes down."""
    _drag_to(page, 0.3, 0.5)
    left = _brightest(_shot(page))
    _drag_to(page, 0.7, 0.5)
    right = _brightest(_shot(page))
    _drag_to(page, 0.7, 0.8)
    low = _brightest(_shot(page))
    assert right[0] - left[0] > 0.1 * SIZE
    assert abs(right[1] - left[1]) < 0.05 * SIZE
    assert low[1] - right[1] > 0.05 * SIZE
    assert page.messages == []


def test_server_routes(viewer_url):
    header = json.loads(urllib.request.urlopen(viewer_url + "data.json").read())
    assert header["resolution"] == [32, 32] and header["layers"] == 1
    blob = urllib.request.urlopen(viewer_url + "data.bin").read()
    last = max(header["arrays"].values(), key=lambda a: a["offset"])
    assert len(blob) == last["offset"] + 4 * int(np.prod(last["shape"]))
    for name in ("", "static/viewer.js", "static/viewer.css"):
        assert urllib.request.urlopen(viewer_url + name).status == 200
    with pytest.raises(urllib.error.HTTPError):
        urllib.request.urlopen(viewer_url + "static/../server.py")


def test_lobe_table_angles():
    """The table's directions have θ_h = ((i + ½)/n)² 90°, θ_d = (j + ½)/n 90°."""
    wi, wo = lobe_directions(8)
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    th = np.degrees(np.arccos(h[:, 2])).reshape(8, 8)
    td = np.degrees(np.arccos(np.sum(wi * h, 1))).reshape(8, 8)
    np.testing.assert_allclose(th[:, 0], ((np.arange(8) + 0.5) / 8) ** 2 * 90, atol=1e-9)
    np.testing.assert_allclose(td[0], (np.arange(8) + 0.5) / 8 * 90, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1)


def test_lobe_tables_are_the_chart_lobes():
    from pocketrefl.brdf.split import split

    sv = random_svbrdf(ry=2, rx=2, k=2)
    tab = lobe_tables(sv)
    assert tab.shape == (len(sv.chart.specular), LOBE_SIZE, LOBE_SIZE)
    wi, wo = lobe_directions()
    j = 13
    want = split(sv.chart.specular[j].brdf).lobe(wi, wo).reshape(LOBE_SIZE, LOBE_SIZE)
    np.testing.assert_allclose(tab[j], np.clip(want, 0, 65000), rtol=1e-5, atol=1e-6)


def test_env_lights_carry_the_sky_power():
    from pocketrefl.render.lights import _directions, sky

    lights = env_lights(16, 64)
    assert np.all(lights[:, 2] > 0)
    rad = sky(64)
    d = _directions(*rad.shape[:2])
    edges = np.cos(np.arange(65) / 64 * np.pi)
    omega = (2 * np.pi / 128) * (edges[:-1] - edges[1:])
    power = np.sum(np.where(d[..., 2:] > 0, rad, 0).mean(2) * omega[:, None])
    np.testing.assert_allclose(lights[:, 3:].mean(1).sum(), power, rtol=1e-5)


def test_pack_pads_lobes_to_layers():
    sv = random_svbrdf(ry=3, rx=2, k=5)
    header, blob = pack(sv)
    a = header["arrays"]["lobe_index"]
    assert a["shape"] == [2, 3, 2, 4]
    idx = np.frombuffer(blob, np.float32, int(np.prod(a["shape"])), a["offset"]).reshape(a["shape"])
    np.testing.assert_array_equal(idx[1, :, :, 0], sv.lobe_index[..., 4])
    np.testing.assert_array_equal(idx[1, :, :, 1:], 0)
