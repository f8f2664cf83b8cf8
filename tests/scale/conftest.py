"""A small simulated capture shared by the scale tests (simulated once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

#: 320 x 180 px, 120 frames: seconds to simulate, enough for a 33 x 42 map of several tiles.
SIM = {"width": 320, "height": 180, "frames": 120, "seed": 5}
#: An awkward map: 33 rows (a lone halo row at the end), 42 columns (a short last tile).
RES = (33, 42)


@pytest.fixture(scope="session")
def scale_capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pocketrefl.simulate import simulate_capture

    return simulate_capture(tmp_path_factory.mktemp("scale") / "capture", progress=False, **SIM)


@pytest.fixture(scope="session")
def res() -> tuple[int, int]:
    """The map size of the scale tests (:data:`RES`)."""
    return RES


@pytest.fixture(scope="session")
def in_memory(scale_capture: Path):
    """The untiled, in-memory reconstruction (today's path) of the capture at :data:`RES`."""
    from pocketrefl.pipeline import reconstruct

    return reconstruct(scale_capture, None, resolution=RES, progress=False)


#: Clipped highlights: two polished metals among dimmer materials, so the auto-exposure lets
#: their highlights clip (in :data:`SIM`'s capture nothing clips).
CLIPPED_MATERIALS = (
    "blue-rubber", "colonial-maple-223", "silver-polished", "white-paint", "blue-acrylic",
    "gold-polished", "yellow-phenolic", "brass", "green-fabric",
)  # fmt: skip


@pytest.fixture(scope="session")
def clipped_capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """:data:`SIM`'s capture of a 3 x 3 grid of :data:`CLIPPED_MATERIALS`."""
    from pocketrefl.brdf import get_material
    from pocketrefl.simulate import simulate_capture
    from pocketrefl.simulate.targets import grid_target

    target = grid_target([get_material(n) for n in CLIPPED_MATERIALS], 3, 3, size_mm=(100, 100))
    folder = tmp_path_factory.mktemp("clipped") / "capture"
    return simulate_capture(folder, progress=False, target=target, **SIM)
