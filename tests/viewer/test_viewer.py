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


def _srgb8(x):
    x = np.clip(x, 0, 1)
    return np.round(255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055))


def _to_frame(n, v):
    """Rows of v in the frame whose z is the unit normal n (pocketrefl.svbrdf._kernels)."""
    out = np.empty_like(v)
    for i in range(len(v)):
        from pocketrefl.svbrdf._kernels import _to_frame as tf

        tf(n[i, 0], n[i, 1], n[i, 2], v[i, 0], v[i, 1], v[i, 2], out[i])
    return out


def _viewer_model(sv, size, light, intensity, camera=(0.0, 0.0, 400.0)):
    """The page's documented model in numpy: nearest texel, the half-float lobe tables read
    with bilinear filtering at (θ_d, √(θ_h / 90°)), Eq. 3, ρ (n·wi) I / r², sRGB, 8 bits."""
    ry, rx = sv.resolution
    W, H = sv.size_mm
    u = (np.arange(size) + 0.5) / size
    U, V = np.meshgrid(u, u)
    U, V = U.ravel(), V.ravel()
    tx = np.minimum((U * rx).astype(int), rx - 1)
    ty = np.minimum((V * ry).astype(int), ry - 1)
    p = np.stack([(U - 0.5) * W, (V - 0.5) * H, np.zeros_like(U)], 1)
    n = sv.normal[ty, tx].astype(float)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    wo = np.asarray(camera) - p
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    d = np.asarray(light) - p
    r2 = np.sum(d * d, 1)
    wi = d / np.sqrt(r2)[:, None]
    li, lo = _to_frame(n, wi), _to_frame(n, wo)
    h = li + lo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    th = np.arccos(np.clip(h[:, 2], -1, 1))
    td = np.arccos(np.clip(np.sum(li * h, 1), -1, 1))
    tab = lobe_tables(sv).astype(np.float16).astype(float)
    m = tab.shape[1]
    fx = td / (np.pi / 2) * m - 0.5  # θ_d along the texture's width
    fy = np.sqrt(th / (np.pi / 2)) * m - 0.5
    x0, y0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
    ax, ay = fx - x0, fy - y0
    lobe = np.zeros(len(U))
    for q in range(sv.lobe_index.shape[2]):
        j = sv.lobe_index[ty, tx, q]
        w = sv.lobe_weight[ty, tx, q]
        val = 0.0
        for dy in (0, 1):
            for dx in (0, 1):
                xx = np.clip(x0 + dx, 0, m - 1)
                yy = np.clip(y0 + dy, 0, m - 1)
                b = (ax if dx else 1 - ax) * (ay if dy else 1 - ay)
                val = val + b * tab[j, yy, xx]
        lobe += w * val
    rho = sv.diffuse[ty, tx] / np.pi + sv.specular[ty, tx] * lobe[:, None]
    ok = (wi[:, 2] > 0) & (li[:, 2] > 0) & (lo[:, 2] > 0)
    rad = np.where(ok[:, None], rho * (li[:, 2] * intensity / r2)[:, None], 0.0)
    return _srgb8(rad).reshape(size, size, 3)


def test_shader_matches_the_numpy_model(chromium_context):
    """The fragment shader's Eq. 3 = the same model in numpy, to 8-bit rounding (a random
    SVBRDF with a normal map, lobes from all over the chart)."""
    import threading

    from pocketrefl.viewer import serve

    sv = random_svbrdf(ry=8, rx=8, k=3, normal=True, seed=4)
    sv.specular *= 0.3
    server = serve(sv, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    pg = chromium_context.new_page()
    try:
        size = 64
        pg.goto(f"{server.url}?size={size}")
        pg.evaluate("window.viewer.ready")
        pg.evaluate("window.viewer.setLight(30, -20, 250)")
        png = pg.locator("#view").screenshot()
    finally:
        pg.close()
        server.shutdown()
        server.server_close()
    got = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(float)
    want = _viewer_model(sv, size, (30.0, -20.0, 250.0), 9e4)
    diff = np.abs(got - want)
    assert want.max() > 100 and want.std() > 10
    assert np.mean(diff <= 1) > 0.99 and diff.max() <= 3
