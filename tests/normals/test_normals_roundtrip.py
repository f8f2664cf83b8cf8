"""Round trip of method.md §7: simulate a small bumpy two-sweep capture, recover its normals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pocketrefl._shared.errors import InputError
from pocketrefl.capture.sample import sample_capture
from pocketrefl.capture.spec import load_capture
from pocketrefl.chart import load_chart
from pocketrefl.normals.caps import sample_caps
from pocketrefl.normals.stage import recover_from_samples, select_passes
from pocketrefl.pipeline import reconstruct
from pocketrefl.simulate import default_chart
from pocketrefl.simulate.bumpy import simulate_bumpy_capture
from pocketrefl.svbrdf import load

RES = 24


@pytest.fixture(scope="module")
def bumpy(tmp_path_factory):
    """A metallic coarse weave (40 mm pitch, 13° steepest tilt), 200 x 112, 40 + 40 frames."""
    cap = simulate_bumpy_capture(
        tmp_path_factory.mktemp("normals") / "cap",
        kind="weave",
        material="metallic",
        width=200,
        height=112,
        frames_per_pass=40,
        target_resolution=96,
        heightfield_options={"pitch_mm": 40.0, "height_mm": 1.5},
        progress=False,
    )
    gt = load(cap / "ground_truth" / "target_svbrdf").normal
    g = gt.reshape(RES, 96 // RES, RES, 96 // RES, 3).mean(axis=(1, 3))
    return cap, g / np.linalg.norm(g, axis=-1, keepdims=True)


def _angles(n, g):
    e = np.degrees(np.arccos(np.clip(np.sum(n * g, axis=-1), -1.0, 1.0)))
    return e[2:-2, 2:-2]


def test_recovered_normals_round_trip(bumpy, tmp_path):
    cap, g = bumpy
    res = reconstruct(cap, tmp_path / "sv", resolution=RES, normals=True, progress=False)
    e = _angles(res.svbrdf.normal, g)
    flat = _angles(np.broadcast_to([0.0, 0.0, 1.0], g.shape), g)
    assert np.median(flat) > 8.0  # the target is bumpy enough to test anything
    assert np.median(e) < 4.0 and np.percentile(e, 95) < 9.0
    assert res.svbrdf.metadata["method"]["normals"]["specular_texels"] > 0.9 * RES * RES
    assert res.svbrdf.metadata["method"]["normals"]["subsample"] is True  # step 3b by default
    # the written folder carries the map and eval applies it
    sv = load(tmp_path / "sv")
    np.testing.assert_allclose(sv.normal, res.svbrdf.normal, atol=1e-6)
    assert (tmp_path / "sv" / "normal.exr").is_file()
    assert (tmp_path / "sv" / "previews" / "normal.png").is_file()
    uv = np.array([[0.5, 0.5]])
    wi, wo = np.array([[0.3, 0.0, 0.95]]), np.array([[-0.3, 0.0, 0.95]])
    flat_sv = dataclasses.replace(sv, normal=None)
    assert not np.allclose(sv.eval(uv, wi, wo), flat_sv.eval(uv, wi, wo))


def test_normal_recovery_needs_both_sweeps_and_caps(bumpy):
    cap_dir, _ = bumpy
    cap = load_capture(cap_dir)
    chart = load_chart(cap.chart_spec)
    samples = sample_capture(cap, chart=chart, resolution=8, progress=False)
    with pytest.raises(InputError, match="along y and one along x"):
        recover_from_samples(cap, chart, select_passes(samples, "y"), progress=False)
    with pytest.raises(InputError, match="no spherical caps"):
        sample_caps(cap, default_chart(), samples, progress=False)
    with pytest.raises(InputError, match="light_motion 'z'"):
        select_passes(samples, "z")


def test_cli_reconstruct_with_normals(bumpy, tmp_path):
    import json

    from click.testing import CliRunner

    from pocketrefl.cli import main

    cap, _ = bumpy
    run = CliRunner().invoke(
        main,
        [
            "normals",
            "reconstruct",
            str(cap),
            "-o",
            str(tmp_path / "o"),
            "--resolution",
            "8",
            "--no-subsample",
            "--no-progress",
        ],
    )
    assert run.exit_code == 0, run.output
    sv = load(tmp_path / "o")
    assert sv.normal.shape == (8, 8, 3)
    assert sv.metadata["method"]["normals"]["subsample"] is False  # the paper's step 3
    doc = json.loads((cap / "capture.json").read_text())
    doc["passes"] = doc["passes"][:1]
    (tmp_path / "y.json").write_text(json.dumps(doc))
    (tmp_path / "frames").symlink_to(cap / "frames")
    (tmp_path / "chart.json").symlink_to(cap / "chart.json")
    run = CliRunner().invoke(
        main,
        [
            "normals",
            "reconstruct",
            str(tmp_path / "y.json"),
            "-o",
            str(tmp_path / "p"),
            "--no-progress",
        ],
    )
    assert run.exit_code == 2 and "along y and one along x" in run.output
    assert not (tmp_path / "p").exists()
