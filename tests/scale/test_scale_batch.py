"""``pocketrefl batch`` and the tiling options of ``pocketrefl reconstruct``."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

import pocketrefl
from pocketrefl import InputError
from pocketrefl.cli import main
from pocketrefl.pipeline import reconstruct
from pocketrefl.scale.batch import batch_reconstruct, capture_name


def _copy(capture, folder):
    folder.mkdir()
    for f in capture.iterdir():
        (folder / f.name).symlink_to(f)
    return folder


def test_batch_reconstructs_then_skips(scale_capture, tmp_path):
    a, b = _copy(scale_capture, tmp_path / "a"), _copy(scale_capture, tmp_path / "b")
    out = tmp_path / "out"
    args = ["batch", str(a), str(b / "capture.json"), "-o", str(out), "--resolution", "16"]
    r = CliRunner().invoke(main, [*args, "--no-progress"])
    assert r.exit_code == 0, r.output
    assert "2 reconstructed, 0 skipped" in r.output
    sa, sb = pocketrefl.load(out / "a"), pocketrefl.load(out / "b")
    np.testing.assert_array_equal(sa.diffuse, sb.diffuse)
    r = CliRunner().invoke(main, [*args, "--no-progress"])
    assert r.exit_code == 0 and "0 reconstructed, 2 skipped" in r.output


def test_batch_goes_on_past_a_failed_capture(scale_capture, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    good = _copy(scale_capture, tmp_path / "good")
    calls = []

    def fake(cap, out, **kw):
        calls.append(cap)
        return reconstruct(cap, out, **kw)

    with pytest.raises(InputError, match="1 of 2 captures failed"):
        batch_reconstruct(
            [bad, good], tmp_path / "out", resolution=16, progress=False, reconstruct=fake
        )
    assert calls == [bad, good] and (tmp_path / "out" / "good" / "svbrdf.json").is_file()


def test_batch_refuses_two_captures_with_one_name(tmp_path):
    assert capture_name(tmp_path / "x" / "capture.json") == "x"
    with pytest.raises(InputError, match="same output folder"):
        batch_reconstruct([tmp_path / "x", tmp_path / "y" / ".." / "x"], tmp_path / "out")


def test_cli_reconstruct_tiled_equals_in_memory(scale_capture, tmp_path):
    out = tmp_path / "svbrdf"
    args = ["reconstruct", str(scale_capture), "-o", str(out), "--resolution", "16"]
    r = CliRunner().invoke(main, [*args, "--tile-size", "8", "--no-progress"])
    assert r.exit_code == 0, r.output
    want = reconstruct(scale_capture, None, resolution=16, progress=False).svbrdf
    got = pocketrefl.load(out)
    for name in ("diffuse", "specular", "lobe_weight"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    r = CliRunner().invoke(main, [*args, "--tile-size", "12", "--no-progress"])
    assert r.exit_code == 2 and "multiple of 8" in r.output
