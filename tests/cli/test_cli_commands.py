"""Smoke tests of the ``pocketrefl`` commands: help texts, simulate → load back, reconstruct."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

import pocketrefl
from pocketrefl.capture import open_frames
from pocketrefl.capture.spec import load_capture
from pocketrefl.chart import load_chart
from pocketrefl.cli import main


def _run(*args: str):
    return CliRunner().invoke(main, list(args))


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        ((), ["simulate", "reconstruct", "demo"]),
        (("simulate",), ["--out", "--width", "--height", "--frames", "--seed", "--no-progress"]),
        (
            ("reconstruct",),
            ["CAPTURE", "--out", "--resolution", "--no-align", "--references", "--no-progress"],
        ),
        (("demo",), ["--out", "--quick", "--resolution", "--references", "--no-progress"]),
    ],
    ids=["main", "simulate", "reconstruct", "demo"],
)
def test_help(args: tuple[str, ...], expected: list[str]):
    for flag in ("--help", "-h"):
        r = _run(*args, flag)
        assert r.exit_code == 0, r.output
        assert "Usage:" in r.output
        for s in expected:
            assert s in r.output, (s, r.output)


def test_version():
    r = _run("--version")
    assert r.exit_code == 0 and "version" in r.output


def test_unknown_option_is_a_usage_error():
    r = _run("reconstruct", "--no-such-option")
    assert r.exit_code == 2 and "Traceback" not in r.output


def test_unknown_material_is_a_clear_error(tmp_path: Path):
    out = tmp_path / "cap"
    r = _run("simulate", "-o", str(out), "--target", "grid", "--materials", "no-such-material")
    assert r.exit_code == 2, r.output
    assert "no-such-material" in r.output and "Traceback" not in r.output
    assert not out.exists()


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "capture"
    r = _run(
        "simulate",
        "-o",
        str(out),
        "--width",
        "160",
        "--height",
        "90",
        "--frames",
        "40",
        "--exposure-ev",
        "-1",
        "--no-progress",
    )
    assert r.exit_code == 0, r.output
    assert "capture written to" in r.output
    return out


def test_simulate_writes_a_loadable_capture(simulated: Path):
    cap = load_capture(simulated)
    assert cap.path == (simulated / "capture.json").resolve()
    chart = load_chart(cap.chart_spec)
    assert chart.lambertian is not None and len(chart.specular) > 0
    assert cap.target_corners_px is not None and cap.chart_corners_px is not None
    src = open_frames(cap)
    assert len(src) == 41  # the light-off frame and 40 lit frames
    assert src.shape == (90, 160, 3)
    assert cap.light_off_frame == 0
    sensor = json.loads((simulated / "ground_truth" / "sensor.json").read_text())
    assert sensor["settings"]["exposure_compensation"] == -1.0


def test_reconstruct_exit_0(simulated: Path, tmp_path: Path):
    out = tmp_path / "svbrdf"
    r = _run("reconstruct", str(simulated), "-o", str(out), "--resolution", "12", "--no-progress")
    assert r.exit_code == 0, r.output
    assert "SVBRDF written to" in r.output
    doc = json.loads((out / "svbrdf.json").read_text())
    assert doc["format"] == "pocketrefl-svbrdf/1" and doc["resolution"] == [12, 12]
    assert pocketrefl.load(out).resolution == (12, 12)
