"""The locality-aware path of the pipeline (``references="local"``) end to end.

A small grid capture (320 x 180, 120 lit frames, 16 x 16 texels, seed 3) of four database
materials that are not on the chart. Measured on it (observed-direction errors, %, 4 texels
per material; chart → local): blue-acrylic 24.5 → 10.9, brass 49.5 → 9.1, white-paint
1.8 → 0.5, silver-metallic-paint 9.8 → 2.5; mean 21.4 → 5.8. The tests ask for less than
half the paper path's mean error and no material worse by more than 1 point.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pocketrefl.brdf import get_material
from pocketrefl.pipeline import reconstruct
from pocketrefl.validate import load_ground_truth
from pocketrefl.validate.errors import observed_errors

MATERIALS = ("blue-acrylic", "brass", "white-paint", "silver-metallic-paint")
SIM = {"width": 320, "height": 180, "frames": 120, "seed": 3, "target": "grid"}
RES = 16

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pocketrefl.simulate import simulate_capture

    out = tmp_path_factory.mktemp("locality") / "capture"
    return simulate_capture(
        out, materials=[get_material(n) for n in MATERIALS], progress=False, **SIM
    )


@pytest.fixture(scope="module")
def runs(capture: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("locality-out")
    chart = reconstruct(capture, None, resolution=RES, progress=False)
    local = reconstruct(capture, out / "local", resolution=RES, references="local", progress=False)
    return chart, local


def _observed(capture, result):
    return observed_errors(result.svbrdf, load_ground_truth(capture), capture, per_material=4)


def test_local_references_beat_the_papers_path(capture, runs):
    chart, local = runs
    assert chart.diagnostics["references"] == "chart"
    assert local.diagnostics["references"] == "local"
    e_chart, e_local = _observed(capture, chart), _observed(capture, local)
    print({m: (round(100 * e_chart[m], 2), round(100 * e_local[m], 2)) for m in e_chart})
    assert np.mean(list(e_local.values())) < 0.5 * np.mean(list(e_chart.values()))
    for m in MATERIALS:
        assert e_local[m] <= e_chart[m] + 0.01, m


def test_local_run_records_its_method(runs):
    _, local = runs
    doc = json.loads((local.path / "svbrdf.json").read_text())
    method = doc["method"]
    assert method["references"] == "local"
    assert method["search"] is None  # the target is not aligned on this path
    loc = method["locality"]
    assert loc["light"]["converged"] is True
    assert set(loc["gains"]) == {t for t in loc["light"]["gains"]}
    assert all(0.7 <= g <= 1.4 for g in loc["gains"].values())
    assert "geometry" in doc["timings"]["stages_s"]


def test_tiled_local_run_equals_the_in_memory_one(capture, runs, tmp_path):
    """Tiles of 8 texels (windows with a halo) get their own texels' references."""
    _, local = runs
    tiled = reconstruct(
        capture, tmp_path / "t", resolution=RES, references="local", tile_size=8, progress=False
    )
    assert tiled.diagnostics["references"] == "local"
    for name in ("diffuse", "specular", "lobe_index", "lobe_weight", "residual"):
        np.testing.assert_array_equal(
            getattr(tiled.svbrdf, name), getattr(local.svbrdf, name), err_msg=name
        )


@pytest.mark.parametrize("how", ["not converged", "error"])
def test_unreliable_estimate_falls_back_to_the_papers_path(capture, runs, monkeypatch, capsys, how):
    """A light fit that did not converge, or could not run: a warning, and exactly the paper's
    result."""
    from types import SimpleNamespace

    import pocketrefl.geometry as geometry
    from pocketrefl._shared.errors import InputError

    chart, _ = runs

    def failing(*args, **kwargs):
        if how == "error":
            raise InputError("no specular tile lights up", field="tiles")
        return SimpleNamespace(converged=False, reason="a test says so", to_dict=lambda: {})

    monkeypatch.setattr(geometry, "estimate_light_path", failing)
    r = reconstruct(capture, None, resolution=RES, references="local", progress=False)
    assert r.diagnostics["references"] == "chart"
    reason = r.diagnostics["locality"]["fallback"]
    assert ("a test says so" if how != "error" else "no specular tile lights up") in reason
    assert "warning" in capsys.readouterr().err
    for name in ("diffuse", "specular", "lobe_index", "lobe_weight"):
        np.testing.assert_array_equal(getattr(r.svbrdf, name), getattr(chart.svbrdf, name))


def test_a_tile_the_light_never_reaches_keeps_the_local_path(capture, runs, monkeypatch, capsys):
    """A tile whose highlight the sweep never reaches (its model 0 in every frame, as chrome's
    on the 20 cm validation target) has no measured gain: the run stays local, with that tile
    scaled by the lit tiles' median gain, and says so, instead of falling back."""
    import dataclasses

    import pocketrefl.geometry as geometry

    real = geometry.estimate_light_path
    seen = {}

    def unlit(samples, chart, *args, **kwargs):
        est = real(samples, chart, *args, **kwargs)
        j = [t.name for t in chart.specular].index("chrome")
        spec = est.tile_specular.copy()
        spec[j] = 0.0
        seen["j"] = j
        return dataclasses.replace(est, tile_specular=spec)

    monkeypatch.setattr(geometry, "estimate_light_path", unlit)
    r = reconstruct(capture, None, resolution=RES, references="local", progress=False)
    assert r.diagnostics["references"] == "local"
    loc = r.diagnostics["locality"]
    assert "fallback" not in loc
    assert loc["gains_unmeasured"] == ["chrome"]
    _, local = runs
    lit = {n: g for n, g in local.diagnostics["locality"]["gains"].items() if n != "chrome"}
    assert set(loc["gains"]) == set(lit) | {"chrome"}
    for n, g in lit.items():  # the lit tiles' gains are untouched
        assert loc["gains"][n] == g, n
    assert min(lit.values()) <= loc["gains"]["chrome"] <= max(lit.values())
    assert "never reaches the highlight of chrome" in capsys.readouterr().err.replace("\n", " ")


def test_a_failed_light_fit_is_tried_once_more_from_the_strongest_highlights(
    capture, runs, monkeypatch
):
    """A first fit that fails its checks (the 20 cm target at -1 EV: a path 163 mm too high,
    led there by weak highlights) is re-run with ``init_share=RETRY_INIT_SHARE``; if that one
    converges the run stays local and ``method.locality.light_retry`` keeps the first's report.
    Here the first is made to fail; the second is the real fit."""
    import dataclasses

    import pocketrefl.geometry as geometry
    from pocketrefl.geometry.light import RETRY_INIT_SHARE

    real = geometry.estimate_light_path
    shares = []

    def first_fails(samples, chart, camera, **kwargs):
        shares.append(kwargs.get("init_share", 0.0))
        est = real(samples, chart, camera, **kwargs)
        if len(shares) == 1:
            return dataclasses.replace(est, converged=False, reason="a test says so")
        return est

    monkeypatch.setattr(geometry, "estimate_light_path", first_fails)
    r = reconstruct(capture, None, resolution=RES, references="local", progress=False)
    assert shares == [0.0, RETRY_INIT_SHARE]
    loc = r.diagnostics["locality"]
    assert r.diagnostics["references"] == "local" and "fallback" not in loc
    assert loc["light_retry"]["init_share"] == RETRY_INIT_SHARE
    assert loc["light_retry"]["first"]["reason"] == "a test says so"
    assert loc["light"]["converged"] is True


def test_a_fallback_leaves_out_the_references_the_sweep_never_reached(
    capture, runs, monkeypatch, capsys
):
    """Where the project's path falls back to the chart's, a reference whose response
    integrates to noise (pipeline.unswept_references) is left out of the fit: the 20 cm target
    at -1 EV, where the bounded fit weighed chrome's noise up to 2811.7 / 41905.0 % observed.
    No tile of this capture is unswept, so the share is raised here until the weakest go."""
    from types import SimpleNamespace

    import pocketrefl.geometry as geometry
    import pocketrefl.pipeline as pipeline
    from pocketrefl.chart import load_chart

    chart, _ = runs

    def failing(*args, **kwargs):
        return SimpleNamespace(converged=False, reason="a test says so", to_dict=lambda: {})

    monkeypatch.setattr(geometry, "estimate_light_path", failing)
    monkeypatch.setattr(pipeline, "UNSWEPT", 0.3)
    r = reconstruct(capture, None, resolution=RES, references="local", progress=False)
    gone = r.diagnostics["locality"]["references_unswept"]
    names = [t.name for t in load_chart(capture / "chart.json").specular]
    assert 0 < len(gone) < len(names)
    assert "left out of the fit" in capsys.readouterr().err.replace("\n", " ")
    used = np.unique(r.svbrdf.lobe_index[r.svbrdf.lobe_weight > 0])
    assert not {names[j] for j in used} & set(gone)  # none of them carries weight
    assert "references_unswept" not in chart.diagnostics["locality"]  # the paper's: untouched


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("references", "loca", "unknown references 'loca'"),
        ("search", "grids", "unknown search 'grids'"),
        ("clipped", "bounds", "clipped must be one of drop, bound"),
        ("neighbourhoods", "all", "unknown neighbourhoods 'all'"),
    ],
)
def test_unknown_mode_is_refused_before_the_capture_is_read(
    capture, monkeypatch, option, value, message
):
    """A misspelt mode fails at once, naming the option and the value, not after sampling."""
    import pocketrefl.pipeline as pipeline
    from pocketrefl._shared.errors import InputError

    def never(*args, **kwargs):
        raise AssertionError("the capture was read before the options were checked")

    monkeypatch.setattr(pipeline, "resolve_capture", never)
    monkeypatch.setattr(pipeline, "sample_capture", never)
    with pytest.raises(InputError, match=message) as e:
        reconstruct(capture, None, resolution=RES, progress=False, **{option: value})
    assert e.value.field == option and e.value.value == value
    # the chain below reconstruct refuses it too (callers of reconstruct_samples)
    with pytest.raises(InputError, match=message):
        pipeline.check_methods(
            **{"search": "grid", "references": "chart", "clipped": "drop", option: value}
        )


def test_a_bounded_run_reads_its_clipped_frames(capture, monkeypatch):
    """With ``clipped="bound"`` the references are left out only where the fit reads nothing of
    their highlight: the frames passed as read are the valid ones plus the clipped ones that
    carry a bound (more than ``drop`` passes: brass clips here), never fewer."""
    import pocketrefl.reconstruct.locality as L

    seen = {}
    orig = L.leave_out_unobserved

    def record(B, valid, support):
        seen.setdefault(mode, []).append(valid.copy())
        return orig(B, valid, support)

    monkeypatch.setattr(L, "leave_out_unobserved", record)
    for mode in ("drop", "bound"):
        reconstruct(capture, None, resolution=RES, references="local", clipped=mode, progress=False)
    drop, bound = (np.concatenate(seen[m]) for m in ("drop", "bound"))
    assert np.all(bound >= drop)
    assert bound.sum() > drop.sum()
