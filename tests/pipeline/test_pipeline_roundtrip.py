"""Round trips through the whole pipeline: simulate a tiny grid capture of known database
materials, reconstruct it, and check the output folder (formats.md), the API, the recovered
coefficients, determinism and the ``align=False`` ablation.

Tolerances come from measurements, not hopes. 320 x 180 px, 120 lit frames, 16 x 16 texels,
grid of white-paint, pink-plastic, blue-rubber and gold-polished, seeds 0–5 (default chart):

* near-diffuse materials (split s summed over RGB < 0.05): worst per-channel relative error of
  d 1.6–4.0 % (white-paint), 5.3–10.2 % (pink-plastic), 3.0–6.7 % (blue-rubber, channel floor
  0.02); hence 15 % (the pipeline trades a little d for s through the broad fabric lobes);
* Σ s: gold-polished 2.0–2.5 (true 2.15), the near-diffuse ones 0.016–0.067: ranking by > 10x.

Not asserted, measured: nylon in a 6-material grid loses 16–36 % of its d to s (0.07–0.10 of
Σ s instead of 0.014) for seeds 0, 2, 5, but not in a 4-material grid; the Ngan metric of the
near-diffuse materials is 0.1–3.3 (its A_max normalization makes tiny lobes dominate).
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import pocketrefl
from pocketrefl.brdf import get_material
from pocketrefl.brdf.split import split
from pocketrefl.chart import load_chart
from pocketrefl.pipeline import UNSWEPT, choose_reference, reconstruct, unswept_references
from pocketrefl.svbrdf.images import read_exr
from pocketrefl.validate import load_ground_truth, material_errors

MATERIALS = ("white-paint", "pink-plastic", "blue-rubber", "gold-polished")
SHINY = "gold-polished"
SIM = {"width": 320, "height": 180, "frames": 120, "seed": 3, "target": "grid"}
RES = 16
NEAR_DIFFUSE_S = 0.05  # Σ_c s_c below this: a Lambertian-like material
D_RTOL = 0.15
D_FLOOR = 0.02  # relative errors of darker channels are taken against this


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pocketrefl.simulate import simulate_capture

    out = tmp_path_factory.mktemp("roundtrip") / "capture"
    return simulate_capture(
        out, materials=[get_material(n) for n in MATERIALS], progress=False, **SIM
    )


@pytest.fixture(scope="module")
def result(capture: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("roundtrip-out") / "svbrdf"
    return reconstruct(capture, out, resolution=RES, progress=False)


@pytest.fixture(scope="module")
def errors(capture: Path, result):
    errs = {e.name: e for e in material_errors(result.svbrdf, load_ground_truth(capture))}
    for e in errs.values():
        print(
            f"{e.name:16s} texels {e.texels:3d}  d true {np.round(e.diffuse_true, 3)} "
            f"est {np.round(e.diffuse_est, 3)}  sum s true {e.specular_true.sum():.3f} "
            f"est {e.specular_est.sum():.3f}"
        )
    return errs


def _near_diffuse() -> list[str]:
    return [n for n in MATERIALS if float(np.sum(split(get_material(n).brdf()).s)) < NEAR_DIFFUSE_S]


def _upper_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-3
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_output_folder_matches_formats(result):
    out = result.path
    assert out is not None and out.is_dir()
    doc = json.loads((out / "svbrdf.json").read_text())
    assert doc["format"] == "pocketrefl-svbrdf/1"
    assert doc["size_mm"] == [100.0, 100.0]
    assert doc["resolution"] == [RES, RES]
    assert doc["chart"] == "chart.json"
    assert load_chart(out / doc["chart"]).names == result.svbrdf.chart.names
    assert {"diffuse", "specular", "lobes", "residual"} <= set(doc["maps"])
    for name in doc["maps"].values():
        assert (out / name).is_file(), name
    for key in ("diffuse", "specular"):
        a = read_exr(out / doc["maps"][key])
        assert a.shape == (RES, RES, 3) and np.all(np.isfinite(a)) and np.all(a >= 0)
    lobes = np.load(out / doc["maps"]["lobes"])
    n_spec = len(result.svbrdf.chart.specular)
    assert lobes["indices"].shape[:2] == (RES, RES)
    assert lobes["indices"].min() >= 0 and lobes["indices"].max() < n_spec
    w = lobes["weights"]
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=2)[w.sum(axis=2) > 0], 1.0, atol=1e-4)
    assert read_exr(out / doc["maps"]["residual"]).shape[:2] == (RES, RES)
    assert doc["method"]["align"] is True
    # written atomically: no temporary folder beside it
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def test_load_and_eval(result):
    sv = pocketrefl.load(result.path)
    assert sv.resolution == (RES, RES)
    np.testing.assert_array_equal(sv.diffuse, result.svbrdf.diffuse)
    np.testing.assert_array_equal(sv.specular, result.svbrdf.specular)
    rng = np.random.default_rng(0)
    n = 500
    uv = rng.uniform(0, 1, (n, 2))
    wi, wo = _upper_dirs(rng, n), _upper_dirs(rng, n)
    rho = sv.eval(uv, wi, wo)
    assert rho.shape == (n, 3)
    assert np.all(np.isfinite(rho)) and np.all(rho >= 0)
    np.testing.assert_allclose(rho, result.svbrdf.eval(uv, wi, wo), rtol=1e-6, atol=1e-9)
    # at normal light and view a texel is at least its diffuse part d / π
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    rho_n = sv.eval(uv, nrm, nrm)
    r = np.clip((uv[:, 1] * RES).astype(int), 0, RES - 1)
    c = np.clip((uv[:, 0] * RES).astype(int), 0, RES - 1)
    # bilinear blending: compare with the smallest d of the texel's neighbourhood
    d_min = np.minimum.reduce(
        [
            sv.diffuse[np.clip(r + dr, 0, RES - 1), np.clip(c + dc, 0, RES - 1)]
            for dr in (-1, 0, 1)
            for dc in (-1, 0, 1)
        ]
    )
    assert np.all(rho_n >= d_min / np.pi - 1e-6)


def test_diffuse_albedo_of_near_diffuse_materials(errors):
    names = _near_diffuse()
    assert set(names) == set(MATERIALS) - {SHINY}  # the database's fits have not changed
    for name in names:
        e = errors[name]
        assert e.texels >= 4 * 4, name
        rel = np.abs(e.diffuse_est - e.diffuse_true) / np.maximum(e.diffuse_true, D_FLOOR)
        assert np.all(rel < D_RTOL), (name, e.diffuse_true, e.diffuse_est, rel)


def test_specular_ranking_shiny_above_matte(errors):
    shiny = errors[SHINY]
    s_shiny = float(shiny.specular_est.sum())
    assert s_shiny > 0.5 * float(shiny.specular_true.sum())  # most of the lobe is recovered
    assert float(shiny.diffuse_est.max()) < 0.1  # a metal: (almost) no diffuse part
    for name in _near_diffuse():
        assert s_shiny > 10 * float(errors[name].specular_est.sum()), name


def test_every_texel_reconstructed(result):
    res = result.svbrdf.residual
    assert np.all(np.isfinite(res)), "no texel of a clean capture is flagged"
    assert result.reference in {t.name for t in result.svbrdf.chart.specular}


def test_deterministic(capture: Path, result, tmp_path: Path):
    again = reconstruct(capture, tmp_path / "again", resolution=RES, progress=False)
    a, b = result.svbrdf, again.svbrdf
    for name in ("diffuse", "specular", "lobe_index", "lobe_weight", "residual"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert again.reference == result.reference
    np.testing.assert_array_equal(again.neighbourhoods, result.neighbourhoods)
    ja = json.loads((result.path / "svbrdf.json").read_text())
    jb = json.loads((again.path / "svbrdf.json").read_text())
    for j in (ja, jb):
        j.pop("timings", None)
    assert ja == jb
    for name in ja["maps"].values():
        if name.endswith(".exr"):
            np.testing.assert_array_equal(
                read_exr(result.path / name), read_exr(again.path / name), err_msg=name
            )


def test_cover_neighbourhoods_hold_every_reference(capture: Path, result):
    """``neighbourhoods="cover"``: the paper's drawn sets first, then each reference's own
    k nearest not drawn, so every reference is some candidate's; recorded in the metadata."""
    cov = reconstruct(capture, None, resolution=RES, progress=False, neighbourhoods="cover")
    drawn = result.neighbourhoods
    assert result.svbrdf.metadata["method"]["neighbourhoods"] == "drawn"
    assert cov.svbrdf.metadata["method"]["neighbourhoods"] == "cover"
    np.testing.assert_array_equal(cov.neighbourhoods[: len(drawn)], drawn)
    J = len(load_chart(capture / "chart.json").specular)
    assert set(drawn.ravel()) != set(range(J))  # here 4 of the 23 are in no drawn set
    assert set(cov.neighbourhoods.ravel()) == set(range(J))
    assert cov.svbrdf.metadata["method"]["n_neighbourhoods"] == len(cov.neighbourhoods)
    # more candidates can only lower each texel's chosen residual (the same fit per set)
    assert np.all(cov.svbrdf.residual <= result.svbrdf.residual * (1 + 1e-6) + 1e-9)


def test_no_align_ablation(capture: Path, tmp_path: Path, errors):
    r = reconstruct(capture, tmp_path / "noalign", resolution=RES, align=False, progress=False)
    doc = json.loads((r.path / "svbrdf.json").read_text())
    assert doc["method"]["align"] is False
    sv = pocketrefl.load(r.path)
    assert sv.resolution == (RES, RES)
    assert np.all(np.isfinite(sv.diffuse)) and np.all(sv.diffuse >= 0)
    rng = np.random.default_rng(1)
    uv = rng.uniform(0, 1, (100, 2))
    rho = sv.eval(uv, _upper_dirs(rng, 100), _upper_dirs(rng, 100))
    assert np.all(np.isfinite(rho)) and np.all(rho >= 0)
    positions = r.diagnostics["target_positions"]
    np.testing.assert_array_equal(positions[0], np.arange(positions.shape[1]))


def test_choose_reference_does_not_warn(result):
    """Regression: np.nanmean over all-NaN (tile, frame) slices warned 'Mean of empty slice'."""
    cal = result.diagnostics["calibrated"]
    valid = cal.tiles_valid.copy()
    valid[1, 5] = False  # a tile clipped at a frame (common in real captures): the case that warns
    cal = dataclasses.replace(cal, tiles_valid=valid)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        choose_reference(cal)


@pytest.mark.parametrize("repair", [True, False])
def test_overwrite_samples_changes_no_result(capture: Path, repair: bool):
    """``overwrite_samples`` (what :func:`reconstruct` uses: r̄ written over the samples, the
    albedo folded into the calibration kernel) gives the same solution, bit for bit."""
    from pocketrefl.capture.sample import sample_capture
    from pocketrefl.capture.spec import load_capture
    from pocketrefl.pipeline import reconstruct_samples

    cap = load_capture(capture)
    chart = load_chart(cap.chart_spec)
    smp = sample_capture(cap, chart=chart, resolution=RES, progress=False)
    linear = smp.target.copy()
    a, diag_a = reconstruct_samples(smp, chart, repair=repair, progress=False)
    assert np.array_equal(smp.target, linear)  # not overwritten by default
    b, diag_b = reconstruct_samples(
        smp, chart, repair=repair, progress=False, overwrite_samples=True
    )
    assert diag_b["calibrated"].target is smp.target
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f.name
    for name in ("target", "target_match", "tiles", "tiles_match"):
        x, y = getattr(diag_a["calibrated"], name), getattr(diag_b["calibrated"], name)
        assert x.tobytes() == y.tobytes(), name


def test_plain_pages_restores_numpy_setting():
    from pocketrefl._shared.memory import _numpy_hugepage_switch
    from pocketrefl._shared.memory import plain_pages as _plain_pages

    switch = _numpy_hugepage_switch()
    if switch is None:
        pytest.skip("numpy has no huge-page switch")
    before = switch(True)
    try:
        with _plain_pages():
            assert switch(False) is False  # off inside
            with _plain_pages():  # nested
                pass
            assert switch(False) is False  # still off after the inner one left
        assert switch(True) is True  # back on after the outer one
    finally:
        switch(before)


def _faults_of_a_fresh_array(nbytes: int) -> int:
    import resource

    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.empty(nbytes, dtype=np.uint8)
    a[::4096] = 1  # touch every page
    del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_reuse_freed_memory_keeps_pages_for_the_next_array():
    """Inside, a freed 64 MiB array's pages serve the next one (no new page faults), also after
    a nested user has left; after the last one leaves, glibc maps such an array on its own
    again and every fresh one faults its 16,384 pages in. (Under ``plain_pages``, as in
    ``reconstruct``: with numpy's huge-page advice the faults are 2 MiB pages.)"""
    from pocketrefl._shared.memory import _glibc, plain_pages, reuse_freed_memory

    if _glibc() is None:
        pytest.skip("not glibc")
    size = 64 * 2**20
    pages = size // 4096
    with plain_pages():
        assert _faults_of_a_fresh_array(size) > pages // 2  # the default: mapped on its own
        with reuse_freed_memory():
            with reuse_freed_memory():  # nested
                _faults_of_a_fresh_array(size)  # the heap grows once
            again = [_faults_of_a_fresh_array(size) for _ in range(3)]
        after = _faults_of_a_fresh_array(size)
    assert max(again) < pages // 10, again
    assert after > pages // 2, after


def test_white_clipped_highlights_are_mapped_and_reported(tmp_path: Path, capsys):
    """A polished silver tile clips white (every channel) over a run of frames: the
    ``clipped_all`` map says so there and nowhere else, the run warns, svbrdf.json reports it."""
    from pocketrefl.pipeline import WHITE_CLIP_WARN
    from pocketrefl.simulate import simulate_capture

    mats = ["white-paint", "silver-polished"]
    cap = simulate_capture(
        tmp_path / "cap", materials=[get_material(n) for n in mats], progress=False, **SIM
    )
    r = reconstruct(cap, tmp_path / "out", resolution=RES, progress=False)
    frac = r.svbrdf.extra_maps["clipped_all"]
    idx = load_ground_truth(cap).at_texels((RES, RES), erode=1)
    silver, paint = frac[idx == 1], frac[idx == 0]
    assert silver.size and paint.size
    assert np.all(paint == 0), "a matte paint never clips"
    # the texels whose mirror direction the light crosses clip white for a tenth of the frames
    assert silver.max() >= WHITE_CLIP_WARN and np.count_nonzero(silver) >= 5
    np.testing.assert_array_equal(read_exr(r.path / "clipped_all.exr"), frac)
    doc = json.loads((r.path / "svbrdf.json").read_text())
    assert doc["maps"]["clipped_all"] == "clipped_all.exr"
    clip = doc["clipping"]
    assert clip["threshold"] == WHITE_CLIP_WARN
    assert clip["texels_over"] == pytest.approx(np.mean(frac >= WHITE_CLIP_WARN))
    assert clip["max_fraction"] == pytest.approx(float(frac.max()))
    said = capsys.readouterr()
    assert "every channel clips" in said.out + said.err


def test_unswept_references_are_the_ones_the_light_never_reaches():
    """Over a sweep that crosses a lobe, b_j integrates to about the lobe's swept part, whatever
    its width (a Gaussian of height h and width w: h w √π); a tile the light never reaches
    integrates to its noise. Clipped frames do not count."""
    rng = np.random.default_rng(2)
    t = np.linspace(-1, 1, 900)
    widths = np.array([0.005, 0.02, 0.05, 0.1, 0.3])
    B = np.exp(-((t[None] / widths[:, None]) ** 2)) / widths[:, None]  # equal integrals
    B = np.vstack([B, 1e-3 * rng.standard_normal(900), 0.3 * B[0]])
    sat = np.zeros(B.shape, bool)
    assert unswept_references(B, sat).tolist() == [False] * 5 + [True, False]
    sat[6] = np.abs(t) < 0.5  # its whole highlight clipped: nothing of it is read
    assert unswept_references(B, sat)[6]
    B[5] = 0.5 * UNSWEPT * B[2]  # just under the share of the median's integral
    assert unswept_references(B, np.zeros(B.shape, bool))[5]
