"""MVProp value propagation over 3-D voxel grids (paper eq. 4 with 3-D neighbourhoods).

The same fixed point as :mod:`hide.planners.mvprop`, one dimension up: with ``u = 1 + v``,
``u ← max(u, p ⊙ maxpool₃ₓ₃ₓ₃(u))`` from ``u⁰ = onehot(goal)``, i.e. at the fixed point ``u`` is the max
over **26-connected** voxel paths to the goal of the product of ``p`` along the path (the goal's own ``p``
excluded), and ``v = u − 1 ∈ [−1, 0]``.

Engines (as in 2-D, all computing the same least fixed point of the same float32 products):

* ``"numba"`` (CPU default): a max-product Dijkstra per grid over the 26-neighbourhood, parallel over the
  batch, with the exact tree backward of :mod:`hide.planners.mvprop` (it is written on flat indices, so the
  same kernel serves 2-D and 3-D);
* ``"torch"`` (any device): the Jacobi iteration with a separable 3×3×3 max (shifts along depth, rows,
  columns via slicing and ``torch.maximum``), stopped when an iteration changes nothing; autograd through;
* ``"naive"``: the reference loop of ``F.max_pool3d`` calls in v-space (the benchmark baseline).

Axes: a grid is ``(B, D, H, W)``; a voxel index is ``(i, j, k)`` along ``(D, H, W)``, flat ``(i·H + j)·W + k``.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hide.planners.mvprop import _PARALLEL_MIN_BATCH, Impl, backward_numba


@numba.njit(cache=True, nogil=True)
def _dijkstra_one_3d(p: np.ndarray, goal: int, u: np.ndarray, order: np.ndarray, parent: np.ndarray,
                     heap_key: np.ndarray, heap_idx: np.ndarray, rank: np.ndarray) -> None:
    """Max-product search on one (D, H, W) grid over 26 neighbours; fills ``u`` (flat), ``order``, ``parent``."""
    d_, h, w = p.shape
    n = d_ * h * w
    hw = h * w
    for i in range(n):
        u[i] = np.float32(0.0)
        order[i] = -1
        parent[i] = -1
        rank[i] = n
    u[goal] = np.float32(1.0)
    heap_key[0] = np.float32(1.0)
    heap_idx[0] = goal
    size = 1
    count = 0
    while size > 0:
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
        a = i // hw
        r = (i - a * hw) // w
        c = i - a * hw - r * w
        for da in range(-1, 2):
            aa = a + da
            if aa < 0 or aa >= d_:
                continue
            for dr in range(-1, 2):
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                for dc in range(-1, 2):
                    cc = c + dc
                    if cc < 0 or cc >= w or (da == 0 and dr == 0 and dc == 0):
                        continue
                    j = aa * hw + rr * w + cc
                    if rank[j] < n:
                        continue
                    cand = p[aa, rr, cc] * key
                    if cand > u[j]:
                        u[j] = cand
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
    # parents: the first maximum of the 3×3×3 window in raster order (max_pool3d's argmax), among
    # neighbours settled before i
    for i in range(n):
        if rank[i] >= n or i == goal:
            continue
        a = i // hw
        r = (i - a * hw) // w
        c = i - a * hw - r * w
        best = -1
        best_val = np.float32(-1.0)
        for da in range(-1, 2):
            aa = a + da
            if aa < 0 or aa >= d_:
                continue
            for dr in range(-1, 2):
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                for dc in range(-1, 2):
                    cc = c + dc
                    if cc < 0 or cc >= w or (da == 0 and dr == 0 and dc == 0):
                        continue
                    j = aa * hw + rr * w + cc
                    if u[j] > u[i] or (u[j] == u[i] and rank[j] < rank[i]):
                        if u[j] > best_val:
                            best_val = u[j]
                            best = j
        parent[i] = best


@numba.njit(cache=True, nogil=True)
def _forward_serial_3d(p, goal, u, order, parent):  # pragma: no cover - thin numba wrapper
    n = p.shape[1] * p.shape[2] * p.shape[3]
    heap_key = np.empty(26 * n + 1, np.float32)
    heap_idx = np.empty(26 * n + 1, np.int32)
    rank = np.empty(n, np.int32)
    for b in range(p.shape[0]):
        _dijkstra_one_3d(p[b], goal[b], u[b], order[b], parent[b], heap_key, heap_idx, rank)


@numba.njit(cache=True, nogil=True, parallel=True)
def _forward_parallel_3d(p, goal, u, order, parent, n_chunks):  # pragma: no cover - thin numba wrapper
    b_ = p.shape[0]
    n = p.shape[1] * p.shape[2] * p.shape[3]
    for k in numba.prange(n_chunks):
        heap_key = np.empty(26 * n + 1, np.float32)
        heap_idx = np.empty(26 * n + 1, np.int32)
        rank = np.empty(n, np.int32)
        for b in range(k, b_, n_chunks):
            _dijkstra_one_3d(p[b], goal[b], u[b], order[b], parent[b], heap_key, heap_idx, rank)


def propagate_numba_3d(p: np.ndarray, goal_flat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed point ``u = 1 + v`` for a batch of 3-D propagation maps (numpy, float32).

    Args:
        p: (B, D, H, W) float32 propagation map in [0, 1].
        goal_flat: (B,) int goal voxel as flat index ``(i·H + j)·W + k``.

    Returns:
        ``(u (B, D, H, W), order (B, N), parent (B, N))`` as :func:`hide.planners.mvprop.propagate_numba`.
    """
    p = np.ascontiguousarray(p, dtype=np.float32)
    if p.ndim != 4:
        raise ValueError(f"p must be (B, D, H, W), got shape {p.shape}")
    b, d, h, w = p.shape
    n = d * h * w
    goal_flat = np.ascontiguousarray(goal_flat, dtype=np.int64)
    if goal_flat.shape != (b,):
        raise ValueError(f"goal_flat must have shape ({b},), got {goal_flat.shape}")
    if b and (goal_flat.min() < 0 or goal_flat.max() >= n):
        raise ValueError(f"goal index out of range [0, {n}): {goal_flat.min()}..{goal_flat.max()}")
    u = np.empty((b, n), np.float32)
    order = np.empty((b, n), np.int32)
    parent = np.empty((b, n), np.int32)
    if b >= _PARALLEL_MIN_BATCH:
        _forward_parallel_3d(p, goal_flat, u, order, parent, min(b, numba.get_num_threads() * 4))
    else:
        _forward_serial_3d(p, goal_flat, u, order, parent)
    return u.reshape(b, d, h, w), order, parent


class _NumbaPropagate3D(torch.autograd.Function):
    """``u = fixed point(p, goal)`` on (B, D, H, W) with the exact tree backward (CPU tensors)."""

    @staticmethod
    def forward(ctx, p: torch.Tensor, goal_flat: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        p_np = p.detach().contiguous().numpy()
        u, order, parent = propagate_numba_3d(p_np, goal_flat.detach().cpu().numpy())
        ctx.numba_state = (p_np, u, order, parent)
        return torch.from_numpy(u)

    @staticmethod
    def backward(ctx, grad_u: torch.Tensor):  # type: ignore[override]
        p_np, u, order, parent = ctx.numba_state
        b, d, h, w = p_np.shape
        # the backward kernel works on flat indices: a (B, D·H, W) view is the same grid to it
        gp = backward_numba(p_np.reshape(b, d * h, w), u.reshape(b, d * h, w), order, parent,
                            grad_u.detach().contiguous().numpy().reshape(b, d * h, w))
        return torch.from_numpy(gp.reshape(b, d, h, w)), None


def _max3_along(u: torch.Tensor, dim: int) -> torch.Tensor:
    """Stride-1 max over 3 neighbours along ``dim`` of a non-negative tensor (zero padding ≡ −∞ here)."""
    n = u.shape[dim]
    if n == 1:
        return u
    lo, hi = u.narrow(dim, 0, n - 1), u.narrow(dim, 1, n - 1)
    pad_lo = [0, 0] * (u.dim() - 1 - dim) + [1, 0]
    pad_hi = [0, 0] * (u.dim() - 1 - dim) + [0, 1]
    return torch.maximum(u, torch.maximum(F.pad(lo, pad_lo), F.pad(hi, pad_hi)))


def max3x3x3_separable(u: torch.Tensor) -> torch.Tensor:
    """3×3×3 stride-1 max of a non-negative (B, D, H, W) map: three 1-D maxes (6 ``torch.maximum`` calls
    instead of a 27-tap pool); float max is exact, so the result is bitwise the 3×3×3 max."""
    return _max3_along(_max3_along(_max3_along(u, 1), 2), 3)


def propagate_torch_3d(p: torch.Tensor, goal_flat: torch.Tensor, max_iter: int | None = None
                       ) -> tuple[torch.Tensor, int]:
    """Jacobi iteration ``u ← onehot + p_off ⊙ max3×3×3(u)`` until nothing changes; ``(u, iterations)``."""
    b, d, h, w = p.shape
    onehot = torch.zeros(b, d * h * w, dtype=p.dtype, device=p.device)
    onehot[torch.arange(b, device=p.device), goal_flat] = 1.0
    onehot = onehot.view(b, d, h, w)
    p_off = p * (1.0 - onehot)
    u = onehot
    limit = d * h * w if max_iter is None else max_iter
    it = 0
    while it < limit:
        new = torch.addcmul(onehot, p_off, max3x3x3_separable(u))
        if torch.equal(new, u):
            break
        u = new
        it += 1
    return u, it


def propagate_naive_3d(p: torch.Tensor, goal_flat: torch.Tensor, k: int | None = None) -> tuple[torch.Tensor, int]:
    """The reference loop in v-space with ``F.max_pool3d``: ``v ← max(v, r + p(maxpool(v) − r))``.

    ``k=None`` iterates until nothing changes. Returns ``(v, iterations)``: the slow baseline."""
    b, d, h, w = p.shape
    r = torch.full((b, d * h * w), -1.0, dtype=p.dtype, device=p.device)
    r[torch.arange(b, device=p.device), goal_flat] = 0.0
    r = r.view(b, 1, d, h, w)
    pp = p.view(b, 1, d, h, w)
    v = r
    limit = d * h * w if k is None else k
    it = 0
    while it < limit:
        new = torch.maximum(v, r + pp * (F.max_pool3d(v, 3, stride=1, padding=1) - r))
        it += 1
        if k is None and torch.equal(new, v):
            break
        v = new
    return v.view(b, d, h, w), it


class MVProp3D(nn.Module):
    """3-D propagation network + value iteration: ``value(grid (B, D, H, W), goal (B, 3)) -> v`` ∈ [−1, 0].

    ``p = sigmoid(conv_p(relu(conv_h(grid))))`` with two 1→1 3×3×3 ``Conv3d`` (padding 1, bias); weights
    initialised U(0, 1/6): 27 taps at a third of the 2-D network's U(0, 0.5) over 9 taps, so a free voxel's
    initial ``p`` is a free pixel's (≈ 0.99; with U(0, 0.5) it rounds to 1.0 in float32 and every value ties).
    Fully convolutional, any grid size.
    """

    def __init__(self, impl: Impl = "auto") -> None:
        super().__init__()
        self.conv_h = nn.Conv3d(1, 1, 3, padding=1)
        self.conv_p = nn.Conv3d(1, 1, 3, padding=1)
        with torch.no_grad():
            self.conv_h.weight.uniform_(0.0, 1.0 / 6.0)
            self.conv_p.weight.uniform_(0.0, 1.0 / 6.0)
        self.impl: Impl = impl
        self.naive_k: int | None = None

    def propagation(self, grid: torch.Tensor) -> torch.Tensor:
        """(B, D, H, W) occupancy → propagation map p in (0, 1)."""
        return torch.sigmoid(self.conv_p(F.relu(self.conv_h(grid.unsqueeze(1))))).squeeze(1)

    def propagate(self, p: torch.Tensor, goal_flat: torch.Tensor) -> torch.Tensor:
        """Fixed-point value map ``v`` (B, D, H, W) from a propagation map and flat goal indices."""
        engine = ("numba" if p.device.type == "cpu" else "torch") if self.impl == "auto" else self.impl
        if engine == "numba":
            if p.device.type != "cpu" or p.dtype != torch.float32:
                raise ValueError(f"the numba engine needs float32 CPU tensors, got {p.dtype} on {p.device}")
            return _NumbaPropagate3D.apply(p, goal_flat) - 1.0
        if engine == "torch":
            return propagate_torch_3d(p, goal_flat)[0] - 1.0
        if engine == "naive":
            return propagate_naive_3d(p, goal_flat, self.naive_k)[0]
        raise ValueError(f"unknown MVProp impl {self.impl!r}; expected auto, numba, torch or naive")

    def forward(self, grid: torch.Tensor, goal_ijk: torch.Tensor) -> torch.Tensor:
        """Value map (B, D, H, W) ∈ [−1, 0] of occupancy ``grid`` for goal voxels ``goal_ijk`` (B, 3)."""
        if grid.dim() != 4:
            raise ValueError(f"grid must be (B, D, H, W), got shape {tuple(grid.shape)}")
        b, d, h, w = grid.shape
        goal_ijk = goal_ijk.long()
        if goal_ijk.shape != (b, 3):
            raise ValueError(f"goal_ijk must be ({b}, 3), got {tuple(goal_ijk.shape)}")
        dims = torch.tensor([d, h, w], device=goal_ijk.device)
        if b and ((goal_ijk < 0).any() or (goal_ijk >= dims).any()):
            raise ValueError(f"goal_ijk outside the {d}×{h}×{w} grid: {goal_ijk.tolist()[:4]}")
        p = self.propagation(grid.float())
        return self.propagate(p, (goal_ijk[:, 0] * h + goal_ijk[:, 1]) * w + goal_ijk[:, 2])
