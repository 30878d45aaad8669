"""Occupancy grids and the world↔pixel conversions the planner uses.

The planner sees a maze as an image: ``1.0`` free, ``0.0`` wall, image row 0 = the north edge
(largest y), column 0 = the west edge, at ``pixels_per_cell`` pixels per maze cell (the paper: 4 m
cells at 1 pixel per metre, i.e. 4 pixels per cell). The world origin is the grid centre.

Continuous pixel coordinates ``(row, col)``: the pixel with integer index ``(r, c)`` covers
``[r, r+1) × [c, c+1)``; its centre is ``(r + 0.5, c + 0.5)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hide.agents.maze import Layout


@dataclass(frozen=True)
class GridFrame:
    """Placement of an image grid in the world: its size in pixels and metres per pixel."""

    height: int
    width: int
    metres_per_pixel: float

    @classmethod
    def for_layout(cls, layout: Layout, cell_size: float, pixels_per_cell: int) -> GridFrame:
        return cls(layout.n_rows * pixels_per_cell, layout.n_cols * pixels_per_cell,
                   cell_size / pixels_per_cell)

    @property
    def half_extent(self) -> tuple[float, float]:
        """Half width (x) and half height (y) in metres."""
        return self.width * self.metres_per_pixel / 2, self.height * self.metres_per_pixel / 2

    def world_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """World (..., 2) ``[x, y]`` → continuous pixel coordinates (..., 2) ``[row, col]``."""
        xy = np.asarray(xy, dtype=np.float64)
        hx, hy = self.half_extent
        rc = np.empty(xy.shape[:-1] + (2,))  # filled in place: a third of np.stack's cost on the planner's (2,) calls
        rc[..., 0] = (hy - xy[..., 1]) / self.metres_per_pixel
        rc[..., 1] = (xy[..., 0] + hx) / self.metres_per_pixel
        return rc

    def pixel_to_world(self, rc: np.ndarray) -> np.ndarray:
        """Continuous pixel coordinates (..., 2) ``[row, col]`` → world (..., 2) ``[x, y]``."""
        rc = np.asarray(rc, dtype=np.float64)
        hx, hy = self.half_extent
        xy = np.empty(rc.shape[:-1] + (2,))
        xy[..., 0] = rc[..., 1] * self.metres_per_pixel - hx
        xy[..., 1] = hy - rc[..., 0] * self.metres_per_pixel
        return xy

    def pixel_index(self, xy: np.ndarray) -> np.ndarray:
        """World (..., 2) → integer pixel index (..., 2) ``[row, col]`` of the pixel containing it."""
        return np.floor(self.world_to_pixel(xy)).astype(np.int64)

    def pixel_center(self, rc_index: np.ndarray) -> np.ndarray:
        """Integer pixel index (..., 2) → world (..., 2) of that pixel's centre."""
        return self.pixel_to_world(np.asarray(rc_index, dtype=np.float64) + 0.5)

    def clip_inside(self, xy: np.ndarray, margin_pixels: float = 0.25) -> np.ndarray:
        """``xy`` moved onto the grid if it lies outside (``margin_pixels`` inside the edge)."""
        half = np.array(self.half_extent) - margin_pixels * self.metres_per_pixel
        return np.clip(xy, -half, half)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether world points lie inside the grid."""
        rc = self.world_to_pixel(xy)
        return ((rc[..., 0] >= 0) & (rc[..., 0] < self.height)
                & (rc[..., 1] >= 0) & (rc[..., 1] < self.width))


def check_plan_call(occupancy: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray,
                    metres_per_pixel: float, *, inside: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arguments of a planner's ``plan()`` checked and converted: ``(occupancy float32, pos, goal float64)``.

    ``ValueError`` naming the argument when the occupancy does not match ``frame``, the frame is not at the
    planner's ``metres_per_pixel`` (a scale difference needs an explicit adapter), a position is not 2 finite
    numbers, or (with ``inside``) lies outside the grid.
    """
    occ = np.asarray(occupancy, dtype=np.float32)
    if occ.ndim != 2 or occ.shape != (frame.height, frame.width):
        raise ValueError(f"occupancy shape {occ.shape} does not match the frame ({frame.height}, {frame.width})")
    if not math.isclose(frame.metres_per_pixel, metres_per_pixel, rel_tol=1e-9):
        raise ValueError(f"frame has {frame.metres_per_pixel} m/px but the planner was built for "
                         f"{metres_per_pixel} m/px (use an explicit adapter)")
    pos, goal = np.asarray(pos_xy, np.float64), np.asarray(goal_xy, np.float64)
    for name, xy in (("pos_xy", pos), ("goal_xy", goal)):
        if xy.shape != (2,) or not np.isfinite(xy).all():
            raise ValueError(f"{name} must be 2 finite numbers, got {xy!r}")
        if inside and not frame.contains(xy):
            raise ValueError(f"{name} {xy.tolist()} is outside the grid (half extent {frame.half_extent})")
    return occ, pos, goal


def occupancy(layout: Layout, pixels_per_cell: int = 4) -> np.ndarray:
    """The layout as a float32 image (1 free, 0 wall), row 0 north, ``pixels_per_cell`` per cell."""
    if pixels_per_cell < 1:
        raise ValueError(f"pixels_per_cell must be >= 1, got {pixels_per_cell}")
    cells = np.array([[c != "#" for c in row] for row in layout.rows], dtype=np.float32)
    return np.kron(cells, np.ones((pixels_per_cell, pixels_per_cell), dtype=np.float32))


def grow_obstacles(grid: np.ndarray, radius_px: float) -> np.ndarray:
    """``grid`` (1 free, 0 wall) with every free pixel whose centre lies within ``radius_px`` of a wall
    pixel's edge turned into wall: the free space a body of that radius can put its centre in."""
    if radius_px < 0:
        raise ValueError(f"radius_px must be >= 0, got {radius_px}")
    free = np.asarray(grid) > 0.5
    if radius_px == 0 or free.all():
        return np.asarray(grid, dtype=np.float32).copy()
    from scipy.ndimage import distance_transform_edt

    centre_to_wall_centre = distance_transform_edt(free)
    return (free & (centre_to_wall_centre - 0.5 >= radius_px - 1e-9)).astype(np.float32)


def occupancy_from_rows(rows: list[str] | tuple[str, ...], pixels_per_cell: int = 1) -> np.ndarray:
    """Occupancy of a raw list of rows (no start/goal needed), e.g. a grid sent by a REST caller."""
    return occupancy(Layout(tuple(rows)), pixels_per_cell)
