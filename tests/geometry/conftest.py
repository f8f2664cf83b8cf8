"""One small simulated capture per session for the geometry tests (camera and light path)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pocketrefl.capture.sample import sample_capture
from pocketrefl.capture.spec import load_capture
from pocketrefl.chart import load_chart
from pocketrefl.simulate import simulate_capture

WIDTH, HEIGHT, FRAMES, SEED = 320, 180, 200, 1


@dataclass
class SmallCapture:
    """A sampled simulated capture and its ground truth (read by the tests only)."""

    path: Path
    samples: Any
    chart: Any
    camera_gt: dict[str, Any]
    scene_gt: dict[str, Any]
    ends_gt: np.ndarray  # (T, 2, 3) per column of the samples
    exposure_ratio_gt: np.ndarray  # (T, 3) exposure * wb relative to the light-off frame's


@pytest.fixture(scope="session")
def small_capture(tmp_path_factory: pytest.TempPathFactory) -> SmallCapture:
    out = tmp_path_factory.mktemp("geometry") / "capture"
    simulate_capture(out, width=WIDTH, height=HEIGHT, frames=FRAMES, seed=SEED, progress=False)
    cap = load_capture(out)
    samples = sample_capture(cap, resolution=32, progress=False)
    gt = out / "ground_truth"
    lp = json.loads((gt / "light_path.json").read_text())
    ends = np.array([[f["p0"], f["p1"]] for f in lp["frames"]], float)[samples.frame_indices]
    sens = json.loads((gt / "sensor.json").read_text())["frames"]
    ew = np.array([f["exposure"] * np.array(f["wb"]) for f in sens])
    off = samples.light_off.frame_index
    return SmallCapture(
        path=out,
        samples=samples,
        chart=load_chart(cap.chart_spec),
        camera_gt=json.loads((gt / "camera.json").read_text()),
        scene_gt=json.loads((gt / "scene.json").read_text()),
        ends_gt=ends,
        exposure_ratio_gt=ew[samples.frame_indices] / ew[off],
    )
