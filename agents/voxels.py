"""Voxel grids: the 3-D counterpart of :mod:`hide.agents.grid` (for joint-space maps, in radians).

A voxel grid is a float32 array ``(D, H, W)``: ``1.0`` free, ``0.0`` occupied. Voxel ``(i, j, k)`` covers
``low + [i, i+1)·cell_sizes[0] × …`` of the configuration space; continuous voxel coordinates put voxel
``(i, j, k)``'s centre at ``(i + ½, j + ½, k + ½)``. Unlike :class:`hide.agents.grid.GridFrame` (row 0 = north) the
axes are the configuration's own, in order: axis 0 is ``q[0]``, axis 1 ``q[1]``, axis 2 ``q[2]``.

Also here: the straight-segment test on a voxel grid (:func:`segments_free`), which the 3-D planners use
as their line of sight — the controllers below move roughly straight in joint space and are obstacle-blind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

MAX_VOXELS = 262_144
"""The most voxels any 3-D planning call accepts (64³): bounds the cost of a value map."""


@dataclass(frozen=True)
class VoxelFrame:
    """Placement of a voxel grid in configuration space: its shape, lower corner and voxel sizes."""

    shape: tuple[int, int, int]
    low: tuple[float, float, float]
    cell_sizes: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.shape) != 3 or not all(isinstance(n, (int, np.integer)) and n >= 1 for n in self.shape):
            raise ValueError(f"shape must be 3 positive integers, got {self.shape!r}")
        if len(self.low) != 3 or not all(math.isfinite(v) for v in self.low):
            raise ValueError(f"low must be 3 finite numbers, got {self.low!r}")
        if len(self.cell_sizes) != 3 or not all(math.isfinite(v) and v > 0 for v in self.cell_sizes):
            raise ValueError(f"cell_sizes must be 3 positive finite numbers, got {self.cell_sizes!r}")
        object.__setattr__(self, "shape", tuple(int(n) for n in self.shape))

    @classmethod
    def spanning(cls, low: tuple[float, ...], high: tuple[float, ...], shape: tuple[int, ...]) -> VoxelFrame:
        """The frame of ``shape`` voxels covering the box ``[low, high]``."""
        sizes = tuple((h - lo) / n for lo, h, n in zip(low, high, shape, strict=True))
        return cls(tuple(int(n) for n in shape), tuple(float(v) for v in low), sizes)  # type: ignore[arg-type]

    @property
    def n_voxels(self) -> int:
        return int(np.prod(self.shape))

    @property
    def high(self) -> np.ndarray:
        return np.asarray(self.low) + np.asarray(self.shape) * np.asarray(self.cell_sizes)

    def to_voxel(self, q: np.ndarray) -> np.ndarray:
        """Configurations (..., 3) → continuous voxel coordinates (..., 3)."""
        return (np.asarray(q, dtype=np.float64) - np.asarray(self.low)) / np.asarray(self.cell_sizes)

    def from_voxel(self, ijk: np.ndarray) -> np.ndarray:
        """Continuous voxel coordinates (..., 3) → configurations (..., 3)."""
        return np.asarray(ijk, dtype=np.float64) * np.asarray(self.cell_sizes) + np.asarray(self.low)

    def voxel_index(self, q: np.ndarray) -> np.ndarray:
        """Configurations (..., 3) → integer index (..., 3) of the voxel containing them."""
        return np.floor(self.to_voxel(q)).astype(np.int64)

    def voxel_center(self, index: np.ndarray) -> np.ndarray:
        """Integer voxel index (..., 3) → the configuration at that voxel's centre."""
        return self.from_voxel(np.asarray(index, dtype=np.float64) + 0.5)

    def contains(self, q: np.ndarray) -> np.ndarray:
        """Whether configurations lie inside the grid."""
        v = self.to_voxel(q)
        return np.all((v >= 0) & (v < np.asarray(self.shape)), axis=-1)

    def clip_inside(self, q: np.ndarray, margin_voxels: float = 0.25) -> np.ndarray:
        """``q`` moved onto the grid if it lies outside (``margin_voxels`` inside the edge)."""
        sizes = np.asarray(self.cell_sizes)
        return np.clip(q, np.asarray(self.low) + margin_voxels * sizes, self.high - margin_voxels * sizes)


def check_voxel_plan_call(occupancy: np.ndarray, frame: VoxelFrame, pos: np.ndarray, goal: np.ndarray,
                          cell_sizes: tuple[float, ...], *, inside: bool = True
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arguments of a 3-D planner's ``plan()`` checked and converted: ``(occupancy float32, pos, goal)``.

    ``ValueError`` naming the argument when the occupancy is not ``frame.shape`` (or over :data:`MAX_VOXELS`),
    holds values other than finite numbers, the frame's voxel sizes are not the planner's ``cell_sizes``
    (another resolution needs an explicit adapter), or a configuration is not 3 finite numbers or (with
    ``inside``) lies outside the grid — the strictness of :func:`hide.agents.grid.check_plan_call`, one rank up.
    """
    occ = np.asarray(occupancy, dtype=np.float32)
    if occ.ndim != 3 or occ.shape != frame.shape:
        raise ValueError(f"occupancy shape {occ.shape} does not match the frame {frame.shape}")
    if occ.size > MAX_VOXELS:
        raise ValueError(f"occupancy has {occ.size} voxels; at most {MAX_VOXELS} are accepted")
    if not np.isfinite(occ).all():
        raise ValueError("occupancy holds non-finite values")
    if len(cell_sizes) != 3 or not all(math.isclose(a, b, rel_tol=1e-6)
                                       for a, b in zip(frame.cell_sizes, cell_sizes, strict=True)):
        raise ValueError(f"frame has voxels of {list(frame.cell_sizes)} but the planner was built for "
                         f"{list(cell_sizes)} (use an explicit adapter)")
    pos, goal = np.asarray(pos, np.float64), np.asarray(goal, np.float64)
    for name, q in (("pos", pos), ("goal", goal)):
        if q.shape != (3,) or not np.isfinite(q).all():
            raise ValueError(f"{name} must be 3 finite numbers, got {q!r}")
        if inside and not frame.contains(q):
            raise ValueError(f"{name} {q.tolist()} is outside the grid [{list(frame.low)}, {frame.high.tolist()})")
    return occ, pos, goal


@numba.njit(cache=True, nogil=True)
def _segments_free(free: np.ndarray, start: np.ndarray, targets: np.ndarray, step: float) -> np.ndarray:
    d_, h, w = free.shape
    out = np.zeros(targets.shape[0], dtype=np.bool_)
    for t in range(targets.shape[0]):
        dx = targets[t, 0] - start[0]
        dy = targets[t, 1] - start[1]
        dz = targets[t, 2] - start[2]
        span = max(abs(dx), abs(dy), abs(dz))
        n = max(1, int(math.ceil(span / step)))
        ok = True
        for s in range(n + 1):
            f = s / n
            i = int(math.floor(start[0] + f * dx))
            j = int(math.floor(start[1] + f * dy))
            k = int(math.floor(start[2] + f * dz))
            if i < 0 or i >= d_ or j < 0 or j >= h or k < 0 or k >= w or not free[i, j, k]:
                ok = False
                break
        out[t] = ok
    return out


def segments_free(free: np.ndarray, start: np.ndarray, targets: np.ndarray, step: float = 0.25) -> np.ndarray:
    """Whether each straight segment from continuous voxel point ``start`` (3,) to ``targets`` (N, 3) stays on
    free voxels of the boolean grid ``free`` (D, H, W), sampled every ``step`` voxels along its longest axis
    (both ends included; a numba loop that stops at a segment's first occupied voxel)."""
    targets = np.ascontiguousarray(np.asarray(targets, dtype=np.float64).reshape(-1, 3))
    return _segments_free(np.ascontiguousarray(free, dtype=np.bool_), np.asarray(start, dtype=np.float64),
                          targets, float(step))


def nearest_free_voxel(free: np.ndarray, index: np.ndarray, pos_voxel: np.ndarray) -> np.ndarray:
    """``index`` if that voxel is free, else the free voxel whose centre is nearest ``pos_voxel``."""
    idx = np.clip(np.asarray(index, dtype=np.int64), 0, np.asarray(free.shape) - 1)
    if free[tuple(idx)]:
        return idx
    cells = np.argwhere(free)
    if not len(cells):
        return idx
    return cells[int(np.argmin(np.linalg.norm(cells + 0.5 - pos_voxel, axis=1)))]
