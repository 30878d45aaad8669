"""Line of sight on an occupancy grid: which pixels a body can reach in a straight line.

The controllers are obstacle-blind (they see proprioception and a relative subgoal only) and move
toward a subgoal in a roughly straight line. A subgoal behind a wall is therefore unreachable however
close it is — yet an elliptical window can contain it. The planner multiplies its window by this
visibility mask, so the argmax only considers subgoals the controller can actually go to.

A target pixel is visible from the body's pixel when the straight segment between the two pixel
centres, thickened by ``clearance`` pixels on both sides (the body's radius), crosses no wall pixel.

Cost: only pixels the window can select matter (the planner multiplies the window by this mask, and
the window is zero beyond ``reach_px`` of the body along each axis), so :class:`VisibilityCache` with a
finite ``reach_px`` computes the targets in the square of half side ``reach_px + 2`` around the body
pixel and leaves the rest 0: O(reach³) instead of O(H·W·ray length) — on a 512×512-pixel grid
(128×128 cells) ~0.3 ms instead of ~3 s, and the same mask wherever the window is non-zero
(``tests/test_planner.py`` checks it on random grids). Maps are cached per (grid, body pixel) in an LRU
bounded in bytes (a body visits a few hundred pixels of a maze).
"""

from __future__ import annotations

import hashlib
import math

import numba
import numpy as np
import torch

from hide.planners.cache import ByteLRU


@numba.njit(cache=True, nogil=True)
def _visible_in_box(free: np.ndarray, r0: int, c0: int, clearance: float, step: float,
                    r_lo: int, r_hi: int, c_lo: int, c_hi: int) -> np.ndarray:
    """Visibility from pixel (r0, c0) of the targets in rows [r_lo, r_hi) × cols [c_lo, c_hi)."""
    h, w = free.shape
    out = np.zeros((r_hi - r_lo, c_hi - c_lo), dtype=np.bool_)
    y0, x0 = r0 + 0.5, c0 + 0.5
    for r in range(r_lo, r_hi):
        for c in range(c_lo, c_hi):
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
            out[r - r_lo, c - c_lo] = ok
    return out


def visible_from(grid: np.ndarray, pixel: tuple[int, int], clearance: float = 0.45) -> np.ndarray:
    """(H, W) bool: pixels visible from integer ``pixel`` (row, col) on occupancy ``grid`` (1 free)."""
    free = np.ascontiguousarray(np.asarray(grid) > 0.5)
    r, c = int(pixel[0]), int(pixel[1])
    if not (0 <= r < free.shape[0] and 0 <= c < free.shape[1]):
        raise ValueError(f"pixel {pixel} outside the {free.shape} grid")
    return _visible_in_box(free, r, c, float(clearance), STEP, 0, free.shape[0], 0, free.shape[1])


STEP = 0.25
"""Ray sampling step (px)."""
MARGIN_PX = 2
"""Box margin beyond the window's reach: the body pixel may be moved by one (``_nearest_free``) and the
window is centred on the continuous position inside the floor pixel."""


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
    """Batched visibility maps with an LRU cache keyed by (grid digest, body pixel), bounded in bytes.

    ``reach_px``: the window's reach (``AttentionWindow.reach_px``); targets farther than ``reach_px +
    MARGIN_PX`` along an axis are left 0 (the window is 0 there). ``math.inf`` computes the whole grid.
    """

    def __init__(self, clearance: float = 0.45, capacity_bytes: int = 32 << 20, reach_px: float = math.inf) -> None:
        self.clearance = clearance
        self.reach_px = reach_px
        # entries: (r_lo, c_lo, bool box); a box costs its bytes plus ~200 bytes of bookkeeping
        self._maps: ByteLRU[tuple[bytes, int, int], tuple[int, int, np.ndarray]] = ByteLRU(
            capacity_bytes, lambda e: e[2].nbytes + 200)

    def _box(self, r: int, c: int, h: int, w: int) -> tuple[int, int, int, int]:
        if not math.isfinite(self.reach_px):
            return 0, h, 0, w
        half = int(math.ceil(self.reach_px)) + MARGIN_PX
        return max(0, r - half), min(h, r + half + 1), max(0, c - half), min(w, c + half + 1)

    def box(self, free: np.ndarray, pos_rc: np.ndarray, digest: bytes | None = None) -> tuple[int, int, np.ndarray]:
        """Visibility from the pixel containing ``pos_rc`` (2,) on ``free`` (H, W) bool, as ``(r_lo, c_lo, box)``:
        the targets in the bool ``box`` at rows ``r_lo…``, cols ``c_lo…`` (0 outside it); cached. ``digest``:
        the grid's key, if the caller has it (else the blake2b of ``free``)."""
        h, w = free.shape
        r, c = min(max(math.floor(pos_rc[0]), 0), h - 1), min(max(math.floor(pos_rc[1]), 0), w - 1)
        if not free[r, c]:
            r, c = _nearest_free(free[None], np.array([[r, c]]), np.asarray(pos_rc)[None])[0]
        if digest is None:
            digest = hashlib.blake2b(free.tobytes(), digest_size=12).digest()
        key = (digest, int(r), int(c))
        entry = self._maps.get(key)
        if entry is None:
            r_lo, r_hi, c_lo, c_hi = self._box(key[1], key[2], h, w)
            vis = _visible_in_box(np.ascontiguousarray(free), key[1], key[2], self.clearance, STEP,
                                  r_lo, r_hi, c_lo, c_hi)
            entry = self._maps.put(key, (r_lo, c_lo, vis))
        return entry

    def map_np(self, free: np.ndarray, pos_rc: np.ndarray) -> np.ndarray:
        """(H, W) float32 mask of :meth:`box`: the batch-1 numpy form of a call."""
        r_lo, c_lo, vis = self.box(free, pos_rc)
        out = np.zeros(free.shape, dtype=np.float32)
        out[r_lo:r_lo + vis.shape[0], c_lo:c_lo + vis.shape[1]] = vis
        return out

    def __call__(self, grid: torch.Tensor, pos_rc: torch.Tensor) -> torch.Tensor:
        """(B, H, W) float mask: 1 where visible from the pixel containing ``pos_rc`` (B, 2)."""
        g = grid.detach().cpu().numpy() > 0.5
        pos = pos_rc.detach().cpu().numpy()
        digests: dict[int, bytes] = {}
        out = np.zeros(g.shape, dtype=np.float32)
        for i, gi in enumerate(g):
            raw = gi.tobytes()
            digest = digests.setdefault(hash(raw), hashlib.blake2b(raw, digest_size=12).digest())
            r_lo, c_lo, vis = self.box(gi, pos[i], digest)
            out[i, r_lo:r_lo + vis.shape[0], c_lo:c_lo + vis.shape[1]] = vis
        return torch.from_numpy(out).to(grid.device)
