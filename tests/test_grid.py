"""Occupancy images and GridFrame world <-> pixel conversions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hide.agents.grid import GridFrame, occupancy, occupancy_from_rows
from hide.agents.layouts import SUITES, get_layout, scaling_series

CELL = 4.0
PPC = 4  # the paper: 4 m cells at 1 px per metre


def test_occupancy_complex_shape_and_values():
    layout = get_layout("complex", "training")
    img = occupancy(layout, PPC)
    assert img.shape == (24, 24) and img.dtype == np.float32
    assert set(np.unique(img)) == {0.0, 1.0}
    # every 4x4 block is constant and equals its cell
    for i, row in enumerate(layout.rows):
        for j, c in enumerate(row):
            block = img[i * PPC:(i + 1) * PPC, j * PPC:(j + 1) * PPC]
            assert np.all(block == (0.0 if c == "#" else 1.0)), (i, j)
    assert img.sum() == 16 * len(layout.free_cells())
    # row 0 is north: the start cell (north-west, world (-6, 6)) is free at pixel rows 4..7, cols 4..7
    assert np.all(img[4:8, 4:8] == 1.0) and np.all(img[4:8, 8:12] == 0.0)


def test_occupancy_sizes_of_all_bundled_layouts():
    assert occupancy(get_layout("simple", "training"), PPC).shape == (20, 20)
    assert [occupancy(s, PPC).shape for s in scaling_series()] == [(28, 28), (32, 32), (36, 36), (40, 40)]
    assert occupancy(get_layout("complex", "training"), 1).shape == (6, 6)
    with pytest.raises(ValueError, match="pixels_per_cell must be >= 1, got 0"):
        occupancy(get_layout("complex", "training"), 0)


def test_occupancy_from_rows_needs_no_start_or_goal():
    img = occupancy_from_rows(["###", "#.#", "###"], 2)
    assert img.shape == (6, 6) and img.sum() == 4 and np.all(img[2:4, 2:4] == 1)


def test_frame_for_layout_and_cell_centres_map_to_the_right_pixels():
    for suite in SUITES.values():
        for layout in suite.values():
            frame = GridFrame.for_layout(layout, CELL, PPC)
            assert (frame.height, frame.width) == (layout.n_rows * PPC, layout.n_cols * PPC)
            assert frame.metres_per_pixel == 1.0
            assert frame.half_extent == layout.extent(CELL)
            img = occupancy(layout, PPC)
            for i in range(layout.n_rows):
                for j in range(layout.n_cols):
                    xy = np.array(layout.cell_center(i, j, CELL))
                    rc = frame.world_to_pixel(xy)
                    # a cell centre lies on the corner shared by the cell's 4 central pixels
                    np.testing.assert_allclose(rc, [i * PPC + PPC / 2, j * PPC + PPC / 2])
                    r, c = frame.pixel_index(xy)
                    assert (r // PPC, c // PPC) == (i, j)
                    assert img[r, c] == (0.0 if layout.rows[i][j] == "#" else 1.0)
                    assert layout.world_to_cell(*xy, CELL) == (i, j)


def test_known_pixels_of_the_complex_maze():
    frame = GridFrame(24, 24, 1.0)
    # reference notes §1.3: px = x + W/2, py = H/2 - y
    np.testing.assert_allclose(frame.world_to_pixel([-6.0, 6.0]), [6.0, 6.0])
    np.testing.assert_allclose(frame.world_to_pixel([[-12.0, 12.0], [12.0, -12.0]]), [[0, 0], [24, 24]])
    np.testing.assert_allclose(frame.pixel_center([0, 0]), [-11.5, 11.5])  # north-west pixel
    np.testing.assert_allclose(frame.pixel_center([23, 23]), [11.5, -11.5])
    # half-open pixels: the west (x = -12) and north (y = +12) edges are inside, east and south are not
    pts = [[0.0, 0.0], [11.99, -11.99], [-12.0, 12.0], [12.0, 0.0], [0.0, -12.0], [0.0, 12.01]]
    assert frame.contains(np.array(pts)).tolist() == [True, True, True, False, False, False]


frames = st.builds(GridFrame, st.integers(1, 64), st.integers(1, 64),
                   st.sampled_from([0.05, 0.25, 0.5, 1.0, 2.0, 4.0]))


@settings(derandomize=True, max_examples=200, deadline=None)
@given(frame=frames, u=st.floats(0, 0.999999), v=st.floats(0, 0.999999))
def test_world_pixel_roundtrip(frame, u, v):
    hx, hy = frame.half_extent
    # pixels are half-open [r, r+1) x [c, c+1): the grid holds its west and north edges, not the
    # east and south ones, so sample x from the west edge and y from the north edge inwards
    xy = np.array([-hx + 2 * hx * u, hy - 2 * hy * v])
    rc = frame.world_to_pixel(xy)
    np.testing.assert_allclose(frame.pixel_to_world(rc), xy, atol=1e-9)
    np.testing.assert_allclose(frame.world_to_pixel(frame.pixel_to_world(rc)), rc, atol=1e-9)
    assert frame.contains(xy)
    # the pixel that contains a point has its centre within half a pixel of it
    centre = frame.pixel_center(frame.pixel_index(xy))
    assert np.all(np.abs(centre - xy) <= frame.metres_per_pixel / 2 + 1e-9)


@settings(derandomize=True, max_examples=100, deadline=None)
@given(frame=frames, r=st.integers(0, 63), c=st.integers(0, 63))
def test_pixel_centre_indexes_back(frame, r, c):
    r, c = r % frame.height, c % frame.width
    xy = frame.pixel_center([r, c])
    assert frame.pixel_index(xy).tolist() == [r, c]
    # north is up: a larger row is further south, a larger column further east
    if r + 1 < frame.height:
        assert frame.pixel_center([r + 1, c])[1] < xy[1]
    if c + 1 < frame.width:
        assert frame.pixel_center([r, c + 1])[0] > xy[0]


def test_batched_shapes():
    frame = GridFrame(20, 20, 1.0)
    pts = np.zeros((3, 5, 2))
    assert frame.world_to_pixel(pts).shape == (3, 5, 2)
    assert frame.pixel_to_world(pts).shape == (3, 5, 2)
    assert frame.pixel_index(pts).dtype == np.int64
    assert frame.contains(pts).shape == (3, 5)


def test_grow_obstacles_keeps_centres_a_radius_from_walls() -> None:
    from hide.agents.grid import grow_obstacles

    grid = np.ones((9, 9), np.float32)
    grid[4, 4] = 0.0
    grown = grow_obstacles(grid, 1.0)
    assert grown[4, 4] == 0 and grown[4, 5] == 0 and grown[4, 3] == 0 and grown[3, 4] == 0  # centres 0.5 px away
    assert grown[3, 3] == 0 and grow_obstacles(grid, 0.9)[3, 3] == 1   # diagonal: √2 − 0.5 ≈ 0.91 px
    assert grown[4, 6] == 1 and grown.sum() == 81 - 9
    np.testing.assert_array_equal(grow_obstacles(grid, 0.0), grid)
    # a one-cell corridor (4 px wide) closes for a 2 px radius, a two-cell one stays open in the middle
    corridor = np.zeros((8, 16), np.float32)
    corridor[:, 4:8] = 1.0
    corridor[:, 10:16] = 1.0
    grown = grow_obstacles(corridor, 2.0)
    assert grown[:, 4:8].sum() == 0 and grown[:, 12:14].all() and not grown[:, 10:12].any()
    with pytest.raises(ValueError):
        grow_obstacles(grid, -1.0)
