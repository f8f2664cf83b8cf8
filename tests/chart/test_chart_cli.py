"""``pocketrefl chart design`` and ``pocketrefl chart print`` end to end."""

from __future__ import annotations

import json

from click.testing import CliRunner

from pocketrefl.chart import load_chart
from pocketrefl.cli import main


def test_design_then_print(tmp_path):
    out = tmp_path / "metals.json"
    r = CliRunner().invoke(
        main,
        ["chart", "design", "--category", "paper", "--category", "tape", "--threshold", "0.1",
         "--resolution", "coarse", "-o", str(out), "--no-progress"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    chart = load_chart(out)
    report = json.loads((tmp_path / "metals.design.json").read_text())
    assert report["format"] == "pocketrefl-chart-design/1"
    assert (
        len(chart.specular) == report["representatives"] == chart.extra["design"]["representatives"]
    )
    assert f"{report['representatives']} representatives" in r.output
    assert (tmp_path / "metals.design.png").stat().st_size > 1000
    assert chart.name == "metals"
    r = CliRunner().invoke(main, ["chart", "print", str(out), "-o", str(tmp_path / "p")])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == [
        "chart.pdf",
        "chart.svg",
        "target_card.pdf",
        "target_card.svg",
    ]


def test_errors_are_one_line_and_exit_2(tmp_path):
    r = CliRunner().invoke(
        main, ["chart", "design", "--category", "unobtainium", "-o", str(tmp_path / "c.json")]
    )
    assert r.exit_code == 2 and "unknown material category" in r.output
    assert "Traceback" not in r.output and not (tmp_path / "c.json").exists()
    r = CliRunner().invoke(main, ["chart", "print", str(tmp_path / "nope.json"), "-o", "x"])
    assert r.exit_code == 2 and "chart file not found" in r.output


def test_design_cli_rebuilds_the_default_charts_references(tmp_path):
    """The default chart's settings as flags, design steps 5 and 6 included (``--replace``,
    ``--capture-swaps``): the same 23 references in the same tiles as the shipped file."""
    out = tmp_path / "d.json"
    r = CliRunner().invoke(
        main,
        ["chart", "design", "--measured", "--threshold", "0", "--max-tiles", "23",
         "--graph-k", "0", "--farthest", "12", "--resolution", "coarse",
         "--min-specular", "0.008", "--min-specular-ratio", "0.05",
         "--replace", "1", "--replace-min-specular", "0.004", "--capture-swaps", "1",
         "-o", str(out), "--no-progress"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    got, shipped = load_chart(out), load_chart()
    assert [(t.name, list(t.rect_mm)) for t in got.tiles] == [
        (t.name, list(t.rect_mm)) for t in shipped.tiles
    ]
    report = json.loads((tmp_path / "d.design.json").read_text())
    assert [m["name"] for m in report["materials"] if m["phase"] == "replace"] == ["green-plastic"]
    swapped = [m for m in report["materials"] if m["phase"] == "capture-swap"]
    assert [m["name"] for m in swapped] == ["specular-black-phenolic"]
    assert all(0 <= m["capture_error"] < 1 for m in report["materials"])
