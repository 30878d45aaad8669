"""Line of sight on an occupancy grid: which pixels a body can reach in a straight line.

The controllers are obstacle-blind (they see proprioception and a relative subgoal only) and move
toward a subgoal in a roughly straight line. A subgoal behind a wall is therefore unreachable however
close it is — yet an elliptical window can contain it. The planner multiplies its window by this
visibility mask, so the argmax only considers subgoals the controller can actually go to.

A target pixel is visible from the body's pixel when the straight segment between the two pixel
centres, thickened by ``clearance`` pixels on both sides (the body's radius), crosses no wall pixel.
Maps are cached per (grid, body pixel): in a maze the body visits a few hundred pixels.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numba
import numpy as np
import torch


@numba.njit(cache=True, nogil=True)
def _visible_from(free: np.ndarray, r0: int, c0: int, clearance: float, step: float) -> np.ndarray:
    h, w = free.shape
    out = np.zeros((h, w), dtype=np.bool_)
    y0, x0 = r0 + 0.5, c0 + 0.5
    for r in range(h):
        for c in range(w):
            if not free[r, c]:
                continue
            dy, dx = r + 0.5 - y0, c + 0.5 - x0
            length = np.sqrt(dy * dy + dx * dx)
            n = int(np.ceil(length / step)) + 1
            # unit normal to the segment, for the thickened (clearance) rays
            ny, nx = (-dx / length, dy / length) if length > 0 else (0.0, 0.0)
            ok = True
            for k in range(n + 1):
                t = k / n
                for side in (-1.0, 0.0, 1.0):
                    y = y0 + t * dy + side * clearance * ny
                    x = x0 + t * dx + side * clearance * nx
                    ri, ci = int(np.floor(y)), int(np.floor(x))
                    if ri < 0 or ri >= h or ci < 0 or ci >= w or not free[ri, ci]:
                        ok = False
                        break
                if not ok:
                    break
            out[r, c] = ok
    return out


def visible_from(grid: np.ndarray, pixel: tuple[int, int], clearance: float = 0.45) -> np.ndarray:
    """(H, W) bool: pixels visible from integer ``pixel`` (row, col) on occupancy ``grid`` (1 free)."""
    free = np.ascontiguousarray(np.asarray(grid) > 0.5)
    r, c = int(pixel[0]), int(pixel[1])
    if not (0 <= r < free.shape[0] and 0 <= c < free.shape[1]):
        raise ValueError(f"pixel {pixel} outside the {free.shape} grid")
    return _visible_from(free, r, c, float(clearance), 0.25)


def _nearest_free(free: np.ndarray, pix: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Bodies pressed against a wall can sit a little inside a wall pixel: see from the nearest free one."""
    b, h, w = free.shape
    blocked = ~free[np.arange(b), pix[:, 0], pix[:, 1]]
    for i in np.flatnonzero(blocked):
        best, best_d = pix[i], np.inf
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r, c = pix[i, 0] + dr, pix[i, 1] + dc
                if 0 <= r < h and 0 <= c < w and free[i, r, c]:
                    d = (r + 0.5 - pos[i, 0]) ** 2 + (c + 0.5 - pos[i, 1]) ** 2
                    if d < best_d:
                        best, best_d = np.array([r, c]), d
        pix[i] = best
    return pix


class VisibilityCache:
    """Batched visibility maps with an LRU cache keyed by (grid digest, body pixel)."""

    def __init__(self, clearance: float = 0.45, capacity: int = 50_000) -> None:
        self.clearance = clearance
        self.capacity = capacity
        self._maps: OrderedDict[tuple[bytes, int, int], np.ndarray] = OrderedDict()

    def __call__(self, grid: torch.Tensor, pos_rc: torch.Tensor) -> torch.Tensor:
        """(B, H, W) float mask: 1 where visible from the pixel containing ``pos_rc`` (B, 2)."""
        g = grid.detach().cpu().numpy() > 0.5
        b, h, w = g.shape
        pix = np.floor(pos_rc.detach().cpu().numpy()).astype(np.int64)
        pix[:, 0] = np.clip(pix[:, 0], 0, h - 1)
        pix[:, 1] = np.clip(pix[:, 1], 0, w - 1)
        pix = _nearest_free(g, pix, pos_rc.detach().cpu().numpy())
        digests: dict[int, bytes] = {}
        out = np.empty((b, h, w), dtype=np.float32)
        for i in range(b):
            gi = g[i]
            raw = gi.tobytes()
            digest = digests.setdefault(hash(raw), hashlib.blake2b(raw, digest_size=12).digest())
            key = (digest, int(pix[i, 0]), int(pix[i, 1]))
            vis = self._maps.get(key)
            if vis is None:
                vis = _visible_from(np.ascontiguousarray(gi), key[1], key[2], self.clearance, 0.25)
                self._maps[key] = vis
                if len(self._maps) > self.capacity:
                    self._maps.popitem(last=False)
            else:
                self._maps.move_to_end(key)
            out[i] = vis
        return torch.from_numpy(out).to(grid.device)
