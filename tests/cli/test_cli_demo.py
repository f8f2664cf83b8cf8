"""The README's first command, ``pocketrefl demo``, on a tiny capture."""

from __future__ import annotations

import json
import re

from pocketrefl.demo import demo_materials, run_demo


def test_demo_writes_everything_and_ends_with_the_summary_line(tmp_path, capsys):
    out = tmp_path / "demo"
    summary = run_demo(out, capture_size=(320, 180, 120), resolution=16, progress=False)
    for f in (
        "summary.json",
        "side_by_side.png",
        "svbrdf/svbrdf.json",
        "capture/capture.json",
        "svbrdf/previews/diffuse.png",
    ):
        assert (out / f).exists(), f
    assert json.loads((out / "summary.json").read_text())["mean_error"] == summary["mean_error"]
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert re.fullmatch(r"mean error \d+\.\d %, worst \d+\.\d %", last), last
    assert summary["worst_error"] >= summary["mean_error"] > 0
    # the demo runs the locality-aware references (falling back to the paper's if unreliable)
    assert summary["references"] in ("local", "chart")
    method = json.loads((out / "svbrdf" / "svbrdf.json").read_text())["method"]
    assert method["references"] == summary["references"] and "locality" in method
    # and fits clipped samples as lower bounds
    assert summary["clipped"] == method["clipped"] == "bound"
    # the target's materials are not on the chart (the demo's promise)
    chart = json.loads((out / "capture" / "chart.json").read_text())
    names = set(summary["materials"])
    assert names and names.isdisjoint(t["name"] for t in chart["tiles"])
    assert names <= {m.name for m in demo_materials()}
    # the camera's exposure as simulated (no compensation unless --exposure-ev)
    sensor = json.loads((out / "capture" / "ground_truth" / "sensor.json").read_text())
    assert summary["capture"]["exposure_ev"] == sensor["settings"]["exposure_compensation"] == 0
