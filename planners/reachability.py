"""A learned reachability map: which pixels the controller below gets to from here, learned from its outcomes.

The controllers are obstacle-blind, so a subgoal behind a wall is unreachable however close it is. The hand
answer is the line-of-sight mask (:mod:`hide.planners.visibility`: a binary straight-line test with a hand-set
clearance). This module learns the answer instead, from HiDe's own signal: every subgoal the controller was
given is a labelled example — reached within H steps (and every point it actually got to, the hindsight
action), or missed (the subgoal-testing penalty).

Model — a *transmittance* along the straight segment from the body to a pixel (the controller heads straight
for its subgoal; what blocks it, and how much, is learned):

    r(s, a) = exp( ∫_segment log q(x) dx )        (x in pixels; Beer-Lambert along the ray)

with a **passability** map ``q = sigmoid(f(grid))``, ``f`` a small fully-convolutional network over the
occupancy grid (3×3 convolutions: it sees the walls within 3 px of a point, so it can learn the body's
clearance and the corners it clips). The integral is a Riemann sum over ``samples`` points at the segment's
centres of equal parts, with bilinear reads of ``log q`` (outside the grid: ``log q`` of a wall, i.e. the
padded convolution's output). ``r`` is in (0, 1], 1 at zero length; it falls with length where q < 1 on free
pixels too, so it also carries how far the controller gets in H steps. At initialisation ``q ≈ q_init``
everywhere (walls included): the planner starts not knowing that walls block, and learns it.

Trained by binary cross-entropy on the labelled (position, pixel, reached) examples
(:class:`hide.planners.learner.PlannerLearner`, ``reach_weight``); the Bellman term does not reach it.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class ReachabilityMap(nn.Module):
    """``r(s, a)`` of the module docstring: :meth:`at` for (position, pixel) pairs, :meth:`map` for all pixels."""

    def __init__(self, hidden: int = 8, samples: int = 12, q_init: float = 0.97) -> None:
        super().__init__()
        if samples < 2 or hidden < 1 or not 0.0 < q_init < 1.0:
            raise ValueError(f"bad reachability config: hidden={hidden}, samples={samples}, q_init={q_init}")
        self.samples = samples
        self.net = nn.Sequential(
            nn.Conv2d(1, hidden, 3, padding=1), nn.ReLU(),
            nn.Conv2d(hidden, hidden, 3, padding=1), nn.ReLU(),
            nn.Conv2d(hidden, 1, 3, padding=1),
        )
        with torch.no_grad():  # start as a uniform passability q_init (walls not yet known to block)
            self.net[-1].weight.mul_(0.01)
            self.net[-1].bias.fill_(math.log(q_init / (1.0 - q_init)))

    def log_passability(self, grid: torch.Tensor) -> torch.Tensor:
        """(B, H, W) occupancy (1 free / 0 wall) → (B, H, W) ``log q`` ≤ 0."""
        return F.logsigmoid(self.net(grid.float().unsqueeze(1))).squeeze(1)

    def open_log_q(self) -> torch.Tensor:
        """``log q`` of a pixel in open space: the centre of an all-free grid as wide as the network's
        receptive field (7×7 for three 3×3 convolutions), a scalar."""
        k = 1 + 2 * sum(m.kernel_size[0] // 2 for m in self.net if isinstance(m, nn.Conv2d))
        device = next(self.parameters()).device
        return self.log_passability(torch.ones(1, k, k, device=device))[0, k // 2, k // 2]

    def _integrate(self, log_q: torch.Tensor, pos_rc: torch.Tensor, target_rc: torch.Tensor) -> torch.Tensor:
        """``∫ log q`` from ``pos_rc`` (B, 2) to continuous targets (B, N, 2) (pixel units) → (B, N)."""
        b, h, w = log_q.shape
        k = self.samples
        t = ((torch.arange(k, device=log_q.device, dtype=log_q.dtype) + 0.5) / k).view(1, 1, k)
        delta = target_rc - pos_rc.view(b, 1, 2)                                              # (B, N, 2)
        # grid_sample wants (x, y) = (col, row) in [-1, 1] with align_corners=False: pixel centres at +0.5
        scale = torch.tensor([2.0 / h, 2.0 / w], device=log_q.device, dtype=log_q.dtype)
        start, step = pos_rc * scale - 1.0, delta * scale                                     # (B, 2), (B, N, 2)
        gy = start[:, 0].view(b, 1, 1) + t * step[..., 0:1]                                  # (B, N, K)
        gx = start[:, 1].view(b, 1, 1) + t * step[..., 1:2]
        wall = self._wall_log_q(log_q)
        vals = F.grid_sample((log_q - wall).unsqueeze(1), torch.stack([gx, gy], -1), mode="bilinear",
                             padding_mode="zeros", align_corners=False).squeeze(1) + wall     # (B, N, K)
        return vals.mean(-1) * delta.norm(dim=-1)

    @staticmethod
    def cross_entropy(log_r: torch.Tensor, reached: torch.Tensor) -> torch.Tensor:
        """Mean binary cross-entropy of ``r = exp(log_r)`` (B,) against labels ``reached`` (B,) in {0, 1},
        computed from ``log r`` (stable as r → 0 and r → 1)."""
        log_r = log_r.clamp_max(-1e-6)
        return -(reached * log_r + (1.0 - reached) * torch.log(-torch.expm1(log_r))).mean()

    @staticmethod
    def _wall_log_q(log_q: torch.Tensor) -> torch.Tensor:
        """The value outside the grid: the lowest ``log q`` of the batch (a wall's), without gradient."""
        return log_q.detach().min() if log_q.numel() else torch.zeros(())

    def at(self, grid: torch.Tensor, pos_rc: torch.Tensor, pix_rc: torch.Tensor,
           log_q: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) ``log r`` from continuous positions ``pos_rc`` (B, 2) to the centres of pixels ``pix_rc`` (B, 2)."""
        log_q = self.log_passability(grid) if log_q is None else log_q
        return self._integrate(log_q, pos_rc.float(), (pix_rc.float() + 0.5).unsqueeze(1))[:, 0]

    def map(self, grid: torch.Tensor, pos_rc: torch.Tensor, log_q: torch.Tensor | None = None,
            half: int | None = None) -> torch.Tensor:
        """(B, H, W) ``r`` ∈ (0, 1] from each position to every pixel centre; with ``half``, only to the pixels
        of the square of half side ``half`` around each position's pixel (0 elsewhere — where the planner's
        window is 0 anyway), which bounds the cost on large grids."""
        b, h, w = grid.shape
        log_q = self.log_passability(grid) if log_q is None else log_q
        pos = pos_rc.float()
        if half is None or 2 * half + 1 >= max(h, w):
            rr, cc = torch.meshgrid(torch.arange(h, device=grid.device), torch.arange(w, device=grid.device),
                                    indexing="ij")
            centres = torch.stack([rr, cc], -1).view(1, h * w, 2).float().expand(b, h * w, 2) + 0.5
            return self._integrate(log_q, pos, centres).view(b, h, w).exp()
        ar = torch.arange(-half, half + 1, device=grid.device)
        offs = torch.stack(torch.meshgrid(ar, ar, indexing="ij"), -1).view(1, -1, 2)           # (1, P², 2)
        pix = torch.floor(pos).long().view(b, 1, 2) + offs                                       # (B, P², 2)
        inside = (pix[..., 0] >= 0) & (pix[..., 0] < h) & (pix[..., 1] >= 0) & (pix[..., 1] < w)
        r = self._integrate(log_q, pos, pix.float() + 0.5).exp() * inside
        flat = pix[..., 0].clamp(0, h - 1) * w + pix[..., 1].clamp(0, w - 1)
        # clamped outside entries carry 0 and land on edge pixels: amax keeps the real (positive) value there
        out = torch.zeros(b, h * w, device=grid.device, dtype=r.dtype)
        return out.scatter_reduce(1, flat, r, reduce="amax").view(b, h, w)
