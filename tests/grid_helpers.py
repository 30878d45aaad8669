"""Shared test helpers for grid maths (imported by test modules; pytest puts tests/ on sys.path)."""

from __future__ import annotations

import numpy as np


def bfs8(grid: np.ndarray, goal) -> np.ndarray:
    """8-connected BFS hop distance from ``goal`` (row, col) over free pixels (> 0.5); −1 if unreachable."""
    h, w = grid.shape
    goal = (int(goal[0]), int(goal[1]))
    d = np.full((h, w), -1)
    d[goal] = 0
    q = [goal]
    while q:
        nq = []
        for r, c in q:
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < h and 0 <= cc < w and d[rr, cc] < 0 and grid[rr, cc] > 0.5:
                        d[rr, cc] = d[r, c] + 1
                        nq.append((rr, cc))
        q = nq
    return d
