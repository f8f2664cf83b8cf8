"""The optional GPU path (:mod:`pocketrefl._shared.gpu`): device selection, its errors, and the
CUDA kernels run under numba's CUDA simulator against the CPU kernels, bit for bit.

CI has no GPU: the kernels are checked in the simulator (``_simulated.py``, in a child process,
since ``NUMBA_ENABLE_CUDASIM`` must be set before numba is imported). On a real GPU the results
may differ from the CPU's by the rounding of fused multiply-adds (benchmarks/gpu.py measures
it); what the simulator checks is everything else: slices, scratch layout, arguments, re-runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from pocketrefl._shared import gpu
from pocketrefl._shared.errors import InputError

HERE = Path(__file__).resolve().parent
NO_GPU = not gpu.gpu_available()


@pytest.mark.parametrize("case", ["align", "nnls", "solve", "pipeline"])
def test_gpu_kernels_equal_the_cpu_kernels_in_the_simulator(case: str, tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_ENABLE_CUDASIM": "1"}
    proc = subprocess.run(
        [sys.executable, str(HERE / "_simulated.py"), case, str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-8000:]
    assert f"ok {case}" in proc.stdout


def test_cpu_is_the_default_and_never_imports_cuda() -> None:
    code = (
        "import sys, numpy as np\n"
        "from pocketrefl.align.dtw import align_batch\n"
        "from pocketrefl.reconstruct.nnls import nnls_gram_batch\n"
        "align_batch(np.linspace(0, 1, 9), np.linspace(0, 1, 9)[None], np.ones((1, 9)))\n"
        "nnls_gram_batch(np.eye(2)[None], np.ones((1, 2)), np.ones(1))\n"
        "assert 'numba.cuda' not in sys.modules, 'the CPU path imported numba.cuda'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]


def test_device_names() -> None:
    assert gpu.resolve_device("cpu") == "cpu"
    assert gpu.resolve_device("auto") == ("cpu" if NO_GPU else "gpu")
    for bad in ("cuda", "GPU", None, 0):
        with pytest.raises(InputError, match="unknown device") as e:
            gpu.resolve_device(bad)
        assert e.value.field == "device"
        assert "cpu" in str(e.value) and "auto" in str(e.value)


@pytest.mark.skipif(not NO_GPU, reason="a GPU is usable here")
def test_gpu_without_one_says_how_to_get_one() -> None:
    from pocketrefl.align.dtw import align_batch
    from pocketrefl.reconstruct.nnls import nnls_gram_batch

    with pytest.raises(InputError, match="no usable GPU") as e:
        gpu.resolve_device("gpu")
    assert e.value.field == "device" and "pocketrefl[gpu]" in str(e.value)
    with pytest.raises(InputError, match="no usable GPU"):
        align_batch(np.linspace(0, 1, 9), np.linspace(0, 1, 9)[None], np.ones((1, 9)), device="gpu")
    with pytest.raises(InputError, match="no usable GPU"):
        nnls_gram_batch(np.eye(2)[None], np.ones((1, 2)), np.ones(1), device="gpu")


@pytest.mark.skipif(not NO_GPU, reason="a GPU is usable here")
def test_cli_device_gpu_without_one_fails_before_reading(tmp_path: Path, monkeypatch) -> None:
    import pocketrefl.pipeline as pipeline
    from pocketrefl.cli import main

    def never(*args, **kwargs):
        raise AssertionError("the capture was read before the device was checked")

    monkeypatch.setattr(pipeline, "resolve_capture", never)
    out = tmp_path / "svbrdf"
    args = ["reconstruct", str(tmp_path), "-o", str(out), "--device", "gpu"]
    res = CliRunner().invoke(main, args)
    assert res.exit_code != 0
    assert "no usable GPU" in res.output and "--device cpu" in res.output
    assert not out.exists()
