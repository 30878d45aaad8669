"""MVProp value propagation (paper eq. 4), fast.

The value map of MVProp is defined by the iteration (stride-1 3×3 max pool, −∞ padding)::

    v⁰ = r,   vᵏ = max(vᵏ⁻¹, r + p ⊙ (maxpool₃ₓ₃(vᵏ⁻¹) − r)),   r = onehot(goal) − 1

With ``u = 1 + v`` this is ``u ← max(u, p ⊙ maxpool(u))`` from ``u⁰ = onehot(goal)``, so at the
fixed point ``u`` is the **max over 8-connected paths to the goal of the product of p** along the path
(the goal's own p excluded): a max-product shortest path with node weights ``−log p``. The value is
``v = u − 1 ∈ [−1, 0]``, 0 only at the goal.

The authors iterate a fixed ``k = 35`` times, which does not cover grids of 32×32 and more (the far
region keeps ``v = −1``). Here every implementation computes the **fixed point** itself, so no ``k``
has to be chosen:

* ``"numba"`` (CPU default): a Dijkstra-style max-product search per grid (``p ≤ 1`` makes every
  extension non-increasing, so settling pixels in decreasing ``u`` is exact, also in float32),
  parallel over the batch; the backward pass is exact: the fixed point is a tree (each pixel takes its
  value from one neighbour, its *parent*), and the adjoint ``D`` of ``u`` is accumulated from the
  leaves to the goal, ``D_parent += p_i · D_i``, ``∂L/∂p_i = D_i · u_parent(i)``.
* ``"torch"`` (any device): the Jacobi iteration with a separable max (row shifts, then column shifts,
  via slicing and ``torch.maximum``), stopped when an iteration changes nothing; autograd through it.
* ``"naive"``: the reference loop of ``k`` ``F.max_pool2d`` calls in v-space (the baseline and the
  gradient reference in tests); ``k=None`` iterates until nothing changes.

All paths compute the same least fixed point of the same float32 products, so ``"numba"`` and
``"torch"`` agree bitwise on values; the parent chosen for the backward pass is the first maximum of
the 3×3 window in row-major order — the one ``max_pool2d`` picks — so gradients agree with autograd of
the naive loop wherever there are no exact ties between different paths.
"""

from __future__ import annotations

from typing import Literal

import numba
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

Impl = Literal["auto", "numba", "torch", "naive"]

# --------------------------------------------------------------------------------------------------
# numba kernels


@numba.njit(cache=True, nogil=True)
def _dijkstra_one(p: np.ndarray, goal: int, u: np.ndarray, order: np.ndarray, parent: np.ndarray,
                  heap_key: np.ndarray, heap_idx: np.ndarray, rank: np.ndarray) -> None:
    """Max-product search on one (H, W) grid; fills ``u`` (flat), settle ``order`` and ``parent``."""
    h, w = p.shape
    n = h * w
    for i in range(n):
        u[i] = np.float32(0.0)
        order[i] = -1
        parent[i] = -1
        rank[i] = n
    size = 0
    u[goal] = np.float32(1.0)
    heap_key[0] = np.float32(1.0)
    heap_idx[0] = goal
    size = 1
    count = 0
    while size > 0:
        # pop the max (binary max-heap, lazy deletion of stale entries)
        key = heap_key[0]
        i = heap_idx[0]
        size -= 1
        if size > 0:
            lk = heap_key[size]
            li = heap_idx[size]
            pos = 0
            while True:
                child = 2 * pos + 1
                if child >= size:
                    break
                if child + 1 < size and heap_key[child + 1] > heap_key[child]:
                    child += 1
                if heap_key[child] <= lk:
                    break
                heap_key[pos] = heap_key[child]
                heap_idx[pos] = heap_idx[child]
                pos = child
            heap_key[pos] = lk
            heap_idx[pos] = li
        if rank[i] < n or key < u[i]:
            continue
        rank[i] = count
        order[count] = i
        count += 1
        r = i // w
        c = i - r * w
        for dr in range(-1, 2):
            rr = r + dr
            if rr < 0 or rr >= h:
                continue
            for dc in range(-1, 2):
                cc = c + dc
                if cc < 0 or cc >= w or (dr == 0 and dc == 0):
                    continue
                j = rr * w + cc
                if rank[j] < n:
                    continue
                cand = p[rr, cc] * key  # float32 × float32, the same rounding as the torch path
                if cand > u[j]:
                    u[j] = cand
                    # push
                    pos = size
                    size += 1
                    while pos > 0:
                        par = (pos - 1) // 2
                        if heap_key[par] >= cand:
                            break
                        heap_key[pos] = heap_key[par]
                        heap_idx[pos] = heap_idx[par]
                        pos = par
                    heap_key[pos] = cand
                    heap_idx[pos] = j
    # parents: the first maximum of the 3×3 window in row-major order (what max_pool2d's argmax
    # picks), among neighbours settled before i (which only matters for exact ties, e.g. p == 1)
    for i in range(n):
        if rank[i] >= n or i == goal:
            continue
        r = i // w
        c = i - r * w
        best = -1
        best_val = np.float32(-1.0)
        for dr in range(-1, 2):
            rr = r + dr
            if rr < 0 or rr >= h:
                continue
            for dc in range(-1, 2):
                cc = c + dc
                if cc < 0 or cc >= w or (dr == 0 and dc == 0):
                    continue
                j = rr * w + cc
                if u[j] > u[i] or (u[j] == u[i] and rank[j] < rank[i]):
                    if u[j] > best_val:
                        best_val = u[j]
                        best = j
        parent[i] = best


@numba.njit(cache=True, nogil=True)
def _forward_serial(p, goal, u, order, parent):  # pragma: no cover - thin numba wrapper
    b_, h, w = p.shape
    n = h * w
    heap_key = np.empty(8 * n + 1, np.float32)
    heap_idx = np.empty(8 * n + 1, np.int32)
    rank = np.empty(n, np.int32)
    for b in range(b_):
        _dijkstra_one(p[b], goal[b], u[b], order[b], parent[b], heap_key, heap_idx, rank)


@numba.njit(cache=True, nogil=True, parallel=True)
def _forward_parallel(p, goal, u, order, parent, n_chunks):  # pragma: no cover - thin numba wrapper
    b_, h, w = p.shape
    n = h * w
    for k in numba.prange(n_chunks):
        heap_key = np.empty(8 * n + 1, np.float32)
        heap_idx = np.empty(8 * n + 1, np.int32)
        rank = np.empty(n, np.int32)
        for b in range(k, b_, n_chunks):
            _dijkstra_one(p[b], goal[b], u[b], order[b], parent[b], heap_key, heap_idx, rank)


@numba.njit(cache=True, nogil=True)
def _backward_one(p, u, order, parent, g, gp):
    n = u.shape[0]
    d = np.empty(n, np.float64)
    for i in range(n):
        d[i] = g[i]
        gp[i] = np.float32(0.0)
    for k in range(n - 1, -1, -1):  # reverse settle order: every child before its parent
        i = order[k]
        if i < 0:
            continue
        par = parent[i]
        if par < 0:
            continue
        gp[i] = d[i] * u[par]
        d[par] += p[i] * d[i]


@numba.njit(cache=True, nogil=True, parallel=True)
def _backward_parallel(p, u, order, parent, g, gp):  # pragma: no cover - thin numba wrapper
    for b in numba.prange(p.shape[0]):
        _backward_one(p[b], u[b], order[b], parent[b], g[b], gp[b])


@numba.njit(cache=True, nogil=True)
def _backward_serial(p, u, order, parent, g, gp):  # pragma: no cover - thin numba wrapper
    for b in range(p.shape[0]):
        _backward_one(p[b], u[b], order[b], parent[b], g[b], gp[b])


_PARALLEL_MIN_BATCH = 8  # below this, thread wake-up costs more than it saves


def propagate_numba(p: np.ndarray, goal_flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed point ``u = 1 + v`` for a batch of propagation maps (numpy, float32).

    Args:
        p: (B, H, W) float32 propagation map in [0, 1].
        goal_flat: (B,) int goal pixel as flat index ``row * W + col``.

    Returns:
        ``(u, order, parent)``: u (B, H, W) float32; settle order (B, H·W) int32 (−1 padded) and
        parent flat index (B, H·W) int32 (−1 for the goal and unreached pixels), used by the backward.
    """
    p = np.ascontiguousarray(p, dtype=np.float32)
    if p.ndim != 3:
        raise ValueError(f"p must be (B, H, W), got shape {p.shape}")
    b, h, w = p.shape
    goal_flat = np.ascontiguousarray(goal_flat, dtype=np.int64)
    if goal_flat.shape != (b,):
        raise ValueError(f"goal_flat must have shape ({b},), got {goal_flat.shape}")
    if b and (goal_flat.min() < 0 or goal_flat.max() >= h * w):
        raise ValueError(f"goal index out of range [0, {h * w}): {goal_flat.min()}..{goal_flat.max()}")
    u = np.empty((b, h * w), np.float32)
    order = np.empty((b, h * w), np.int32)
    parent = np.empty((b, h * w), np.int32)
    if b >= _PARALLEL_MIN_BATCH:
        # a few chunks per thread: scratch arrays are allocated per chunk, not per grid
        _forward_parallel(p, goal_flat, u, order, parent, min(b, numba.get_num_threads() * 4))
    else:
        _forward_serial(p, goal_flat, u, order, parent)
    return u.reshape(b, h, w), order, parent


def backward_numba(p: np.ndarray, u: np.ndarray, order: np.ndarray, parent: np.ndarray,
                   grad_u: np.ndarray) -> np.ndarray:
    """Exact ∂L/∂p of the fixed point, given ∂L/∂u (all (B, H, W) float32 except order/parent)."""
    b, h, w = p.shape
    gp = np.empty((b, h * w), np.float32)
    fn = _backward_parallel if b >= _PARALLEL_MIN_BATCH else _backward_serial
    fn(np.ascontiguousarray(p.reshape(b, h * w)), np.ascontiguousarray(u.reshape(b, h * w)), order, parent,
       np.ascontiguousarray(grad_u.reshape(b, h * w), dtype=np.float32), gp)
    return gp.reshape(b, h, w)


class _NumbaPropagate(torch.autograd.Function):
    """``u = fixed point(p, goal)`` with the exact tree backward (CPU tensors)."""

    @staticmethod
    def forward(ctx, p: torch.Tensor, goal_flat: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        p_np = p.detach().contiguous().numpy()
        u, order, parent = propagate_numba(p_np, goal_flat.detach().cpu().numpy())
        ctx.numba_state = (p_np, u, order, parent)
        return torch.from_numpy(u)

    @staticmethod
    def backward(ctx, grad_u: torch.Tensor):  # type: ignore[override]
        p_np, u, order, parent = ctx.numba_state
        gp = backward_numba(p_np, u, order, parent, grad_u.detach().contiguous().numpy())
        return torch.from_numpy(gp), None


# --------------------------------------------------------------------------------------------------
# torch paths


def _max3x3_separable(u: torch.Tensor) -> torch.Tensor:
    """3×3 stride-1 max of a non-negative (B, H, W) map (zero padding ≡ −∞ padding since u ≥ 0).

    Separable: max over the row shifts, then over the column shifts (4 ``torch.maximum`` calls instead
    of a 9-tap pool). Float max is exact, so the result is bitwise the 3×3 max.
    """
    if torch.is_grad_enabled() and u.requires_grad:
        rows = torch.maximum(u, torch.maximum(F.pad(u[:, :-1], (0, 0, 1, 0)), F.pad(u[:, 1:], (0, 0, 0, 1))))
        return torch.maximum(rows, torch.maximum(F.pad(rows[:, :, :-1], (1, 0)), F.pad(rows[:, :, 1:], (0, 1))))
    rows = u.clone()
    torch.maximum(rows[:, 1:], u[:, :-1], out=rows[:, 1:])
    torch.maximum(rows[:, :-1], u[:, 1:], out=rows[:, :-1])
    out = rows.clone()
    torch.maximum(out[:, :, 1:], rows[:, :, :-1], out=out[:, :, 1:])
    torch.maximum(out[:, :, :-1], rows[:, :, 1:], out=out[:, :, :-1])
    return out


def propagate_torch(p: torch.Tensor, goal_flat: torch.Tensor, max_iter: int | None = None
                    ) -> tuple[torch.Tensor, int]:
    """Jacobi iteration ``u ← onehot + p_off ⊙ max3×3(u)`` until it stops changing (autograd-able).

    Returns ``(u, iterations)``; ``iterations`` counts the updates that changed something.
    ``max_iter`` defaults to ``H·W`` (enough for any grid: a path visits each pixel at most once).
    """
    b, h, w = p.shape
    onehot = torch.zeros(b, h * w, dtype=p.dtype, device=p.device)
    onehot[torch.arange(b, device=p.device), goal_flat] = 1.0
    onehot = onehot.view(b, h, w)
    p_off = p * (1.0 - onehot)  # the goal keeps u = 1 exactly; elsewhere u = fl(p · max)
    u = onehot
    limit = h * w if max_iter is None else max_iter
    it = 0
    while it < limit:
        new = torch.addcmul(onehot, p_off, _max3x3_separable(u))
        if torch.equal(new, u):
            break
        u = new
        it += 1
    return u, it


def propagate_naive(p: torch.Tensor, goal_flat: torch.Tensor, k: int | None = 35) -> tuple[torch.Tensor, int]:
    """The reference loop in v-space: ``v ← max(v, r + p(maxpool(v) − r))``, ``k`` times.

    ``k=None`` iterates until nothing changes. Returns ``(v, iterations)``. This is the slow baseline.
    """
    b, h, w = p.shape
    r = torch.full((b, h * w), -1.0, dtype=p.dtype, device=p.device)
    r[torch.arange(b, device=p.device), goal_flat] = 0.0
    r = r.view(b, 1, h, w)
    pp = p.view(b, 1, h, w)
    v = r
    limit = h * w if k is None else k
    it = 0
    while it < limit:
        new = torch.maximum(v, r + pp * (F.max_pool2d(v, 3, stride=1, padding=1) - r))
        it += 1
        if k is None and torch.equal(new, v):
            break
        v = new
    return v.view(b, h, w), it


def hop_bound(grid: np.ndarray, goal_rc: tuple[int, int]) -> int:
    """8-connected BFS distance (in pixels) from the goal to the farthest free pixel of ``grid``.

    This is the ``k`` a fixed-k loop needs when free pixels have ``p`` close to 1 and walls close to 0
    (shortest paths avoid walls); for arbitrary ``p`` the optimal path can have more hops, which is
    why the implementations above iterate to the fixed point instead.
    """
    grid = np.asarray(grid)
    h, w = grid.shape
    dist = np.full((h, w), -1, dtype=np.int64)
    r0, c0 = goal_rc
    dist[r0, c0] = 0
    frontier = [(r0, c0)]
    d = 0
    while frontier:
        d += 1
        nxt = []
        for r, c in frontier:
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    rr, cc = r + dr, c + dc
                    if 0 <= rr < h and 0 <= cc < w and dist[rr, cc] < 0 and grid[rr, cc] > 0.5:
                        dist[rr, cc] = d
                        nxt.append((rr, cc))
        frontier = nxt
    return int(dist.max())


# --------------------------------------------------------------------------------------------------
# the module


class MVProp(nn.Module):
    """Propagation network + value iteration: ``value(grid, goal_rc) -> v`` in [−1, 0].

    ``p = sigmoid(conv_p(relu(conv_h(grid))))``, two 1→1 3×3 convolutions with padding 1 and bias;
    weights initialised U(0, 0.5) as in the reference, biases PyTorch's default. Works on any grid
    size (fully convolutional). ``impl`` selects the propagation engine (not saved: all engines give
    the same values).
    """

    def __init__(self, impl: Impl = "auto") -> None:
        super().__init__()
        self.conv_h = nn.Conv2d(1, 1, 3, padding=1)
        self.conv_p = nn.Conv2d(1, 1, 3, padding=1)
        with torch.no_grad():
            self.conv_h.weight.uniform_(0.0, 0.5)
            self.conv_p.weight.uniform_(0.0, 0.5)
        self.impl: Impl = impl
        self.naive_k: int | None = None
        """``k`` of the naive engine (``None``: until nothing changes)."""

    def propagation(self, grid: torch.Tensor) -> torch.Tensor:
        """(B, H, W) occupancy → (B, H, W) propagation map p in (0, 1)."""
        x = grid.unsqueeze(1)
        return torch.sigmoid(self.conv_p(F.relu(self.conv_h(x)))).squeeze(1)

    def _engine(self, p: torch.Tensor) -> str:
        if self.impl == "auto":
            return "numba" if p.device.type == "cpu" else "torch"
        if self.impl not in ("numba", "torch", "naive"):
            raise ValueError(f"unknown MVProp impl {self.impl!r}; expected auto, numba, torch or naive")
        return self.impl

    def propagate(self, p: torch.Tensor, goal_flat: torch.Tensor) -> torch.Tensor:
        """Fixed-point value map ``v`` (B, H, W) from a propagation map and flat goal indices."""
        engine = self._engine(p)
        if engine == "numba":
            if p.device.type != "cpu" or p.dtype != torch.float32:
                raise ValueError(f"the numba engine needs float32 CPU tensors, got {p.dtype} on {p.device}")
            return _NumbaPropagate.apply(p, goal_flat) - 1.0
        if engine == "torch":
            return propagate_torch(p, goal_flat)[0] - 1.0
        return propagate_naive(p, goal_flat, self.naive_k)[0]

    def forward(self, grid: torch.Tensor, goal_rc: torch.Tensor, gate: torch.Tensor | None = None) -> torch.Tensor:
        """Value map v (B, H, W) ∈ [−1, 0] of occupancy ``grid`` (B, H, W) for goal pixels (B, 2); ``gate``
        (B, H, W) in [0, 1], if given, multiplies the propagation map (a pixel the body does not get through
        passes less value on)."""
        if grid.dim() != 3:
            raise ValueError(f"grid must be (B, H, W), got shape {tuple(grid.shape)}")
        b, h, w = grid.shape
        goal_rc = goal_rc.long()
        if goal_rc.shape != (b, 2):
            raise ValueError(f"goal_rc must be ({b}, 2), got {tuple(goal_rc.shape)}")
        if b and ((goal_rc[:, 0] < 0).any() or (goal_rc[:, 0] >= h).any()
                  or (goal_rc[:, 1] < 0).any() or (goal_rc[:, 1] >= w).any()):
            raise ValueError(f"goal_rc outside the {h}×{w} grid: {goal_rc.tolist()[:4]}…")
        p = self.propagation(grid.float())
        if gate is not None:
            if gate.shape != p.shape:
                raise ValueError(f"gate must be {tuple(p.shape)}, got {tuple(gate.shape)}")
            p = p * gate.to(p.dtype)
        return self.propagate(p, goal_rc[:, 0] * w + goal_rc[:, 1])
