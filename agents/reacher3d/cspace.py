"""Configuration-space obstacles: which voxels of the reacher's joint-space grid make the arm collide.

A voxel is **occupied** when the arm, at the configuration of the voxel's centre or of any of its 8 corners,
touches the floor, the pedestal or an obstacle within ``margin`` metres (MuJoCo's own collision detection:
the world's geoms carry ``margin``, and a configuration collides when ``mj_collision`` reports a contact).
The corners form a lattice shared by neighbouring voxels, so a grid of D·H·W voxels costs
``(D+1)(H+1)(W+1) + D·H·W`` checks (6,416 for the default 16 × 12 × 15), not 9 per voxel. The margin covers
part of what happens between the sampled configurations; a straight joint-space segment between free voxel
centres can still graze an obstacle, which is why the controller's episodes count contacts.

Grids are cached per (obstacle set, shape, margin) in a bounded LRU: every task on one obstacle set, and every
episode of a task, shares one computation.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from hide.agents.bodies.reacher3 import GRID_SHAPE, JOINT_HIGH, JOINT_LOW, Obstacle, reacher_xml
from hide.agents.voxels import VoxelFrame

DEFAULT_SHAPE = GRID_SHAPE
"""Voxels along q1, q2, q3: 0.393, 0.208, 0.349 rad each over the joint ranges."""
DEFAULT_MARGIN = 0.02
"""Safety distance (m) of the collision checks."""
_CACHE_ENTRIES = 512
"""Grids kept (each (D·H·W) float32: 11.5 KB at the default shape)."""


def joint_frame(shape: tuple[int, int, int] = DEFAULT_SHAPE) -> VoxelFrame:
    """The voxel frame of ``shape`` over the reacher's joint ranges."""
    return VoxelFrame.spanning(JOINT_LOW, JOINT_HIGH, shape)


class CollisionChecker:
    """MuJoCo collision queries for one obstacle set: ``collides(configs (N, 3)) -> bool (N,)``."""

    def __init__(self, obstacles: Sequence[Obstacle], margin: float = DEFAULT_MARGIN) -> None:
        import mujoco

        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_string(reacher_xml(obstacles, world_margin=margin, targets=False))
        self.data = mujoco.MjData(self.model)

    def collides(self, configs: np.ndarray) -> np.ndarray:
        mj, m, d = self._mj, self.model, self.data
        configs = np.asarray(configs, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(configs), dtype=bool)
        qpos = d.qpos
        for i, q in enumerate(configs):
            qpos[:] = q
            mj.mj_kinematics(m, d)
            mj.mj_collision(m, d)
            out[i] = d.ncon > 0
        return out


@functools.lru_cache(maxsize=_CACHE_ENTRIES)
def _occupancy_cached(obstacles: tuple[Obstacle, ...], shape: tuple[int, int, int], margin: float) -> np.ndarray:
    frame = joint_frame(shape)
    checker = CollisionChecker(obstacles, margin)
    d, h, w = shape
    corners = np.stack(np.meshgrid(*(np.arange(n + 1) for n in shape), indexing="ij"), -1).reshape(-1, 3)
    corner_hit = checker.collides(frame.from_voxel(corners)).reshape(d + 1, h + 1, w + 1)
    centres = np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"), -1).reshape(-1, 3)
    occupied = checker.collides(frame.voxel_center(centres)).reshape(shape)
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                occupied |= corner_hit[a:a + d, b:b + h, c:c + w]
    grid = (~occupied).astype(np.float32)
    grid.setflags(write=False)  # shared by every caller: never written
    return grid


def occupancy_grid(obstacles: Sequence[Obstacle], shape: tuple[int, int, int] = DEFAULT_SHAPE,
                   margin: float = DEFAULT_MARGIN) -> np.ndarray:
    """(D, H, W) float32, 1 free / 0 occupied, of the joint space among ``obstacles`` (read-only, cached)."""
    return _occupancy_cached(tuple(obstacles), tuple(int(n) for n in shape), float(margin))
