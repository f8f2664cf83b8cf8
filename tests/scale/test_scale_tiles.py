"""The tile layout: tiles partition the map and are cut on the grid search's coarse lines."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pocketrefl import InputError
from pocketrefl.align.grid import coarse_axis
from pocketrefl.scale.tiles import GRID_STEP, tile_layout


@given(
    ry=st.integers(1, 90),
    rx=st.integers(1, 90),
    tile=st.sampled_from([8, 16, 24, 64]),
)
def test_tiles_partition_the_map_on_coarse_lines(ry, rx, tile):
    tiles = tile_layout((ry, rx), tile)
    owner = np.full((ry, rx), -1)
    coarse_r = set(coarse_axis(ry, GRID_STEP).tolist())
    coarse_c = set(coarse_axis(rx, GRID_STEP).tolist())
    for t in tiles:
        assert (owner[t.r0 : t.r1, t.c0 : t.c1] == -1).all(), "tiles overlap"
        owner[t.r0 : t.r1, t.c0 : t.c1] = t.index
        # the window is the owned part plus one halo line where the map goes on
        assert t.wr1 == min(t.r1 + 1, ry) and t.wc1 == min(t.c1 + 1, rx)
        # the window's own coarse lines are the map's coarse lines inside it
        wr, wc = t.window_shape
        assert {t.r0 + i for i in coarse_axis(wr, GRID_STEP).tolist()} == {
            r for r in coarse_r if t.r0 <= r < t.wr1
        }
        assert {t.c0 + j for j in coarse_axis(wc, GRID_STEP).tolist()} == {
            c for c in coarse_c if t.c0 <= c < t.wc1
        }
        pix = t.window_pixels(rx)
        assert pix.size == wr * wc and pix[0] == t.r0 * rx + t.c0
    assert (owner >= 0).all(), "every texel has a tile"


def test_lone_halo_line_is_owned_by_the_tile_before():
    tiles = tile_layout((33, 16), 16)
    assert [(t.r0, t.r1, t.wr1) for t in tiles] == [(0, 16, 17), (16, 33, 33)]


@pytest.mark.parametrize("bad", [0, 12, -8, 8.0, True])
def test_tile_size_must_be_a_multiple_of_the_coarse_step(bad):
    with pytest.raises(InputError, match="multiple of 8"):
        tile_layout((40, 40), bad)
