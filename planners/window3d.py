"""The attention window in 3-D: a Gaussian with a **full 3×3 covariance** (paper eq. 5) around the agent's voxel.

A small network reads a ``patch``³ crop of ``[1 + V, occupancy]`` centred on the agent's voxel (outside the
grid: occupied, value 0) plus the agent's sub-voxel offset, and predicts six numbers ``z`` that parametrise
the **Cholesky factor** ``L`` of Σ (voxel units, axes ``(i, j, k)``), so Σ = L Lᵀ is symmetric positive
definite by construction, whatever the weights:

    L_ii = σ_min + (σ_max − σ_min)·sigmoid(z_i)              (i = 1..3: bounded, smooth, > 0)
    L_ij = c·σ_max·tanh(z_ij)                                 (i > j: the correlations; c = ``offdiag_max``)

The mask at voxel centres, with d = centre − position and q = dᵀΣ⁻¹d = |L⁻¹d|², is the 2-D window's
(:func:`hide.planners.window.soft_mask`): ``ellipse`` ``sigmoid((r² − q)/T)`` or ``gaussian`` ``exp(−q/2)`` (eq. 5
normalised to a peak of 1), zero beyond ``truncate`` σ. Since ``Σ_ii = Σ_j L_ij² ≤ σ_max²(1 + 2c²)``, a
selectable voxel is at most ``truncate·σ_max·√(1 + 2c²)`` voxels from the agent along any axis
(:attr:`AttentionWindow3D.reach_vox`). Fixed windows are cubes of 3 or 5 voxels per side; ``none`` lets the
whole grid through.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from hide.planners.window import MaskShape, soft_mask

Window3DKind = Literal["learned", "fixed3", "fixed5", "none"]
FIXED_SIZES_3D = {"fixed3": 3, "fixed5": 5}


@dataclass
class Window3DParams:
    """Per-sample Cholesky factors ``chol`` (B, 3, 3), lower triangular with a positive diagonal (voxels)."""

    chol: torch.Tensor

    def covariance(self) -> torch.Tensor:
        """(B, 3, 3) Σ = L Lᵀ in voxel², axes (i, j, k)."""
        return self.chol @ self.chol.transpose(-1, -2)

    def detach(self) -> Window3DParams:
        return Window3DParams(self.chol.detach())

    def mahalanobis2(self, d: torch.Tensor) -> torch.Tensor:
        """Squared Mahalanobis distances of offsets ``d`` (B, N, 3) → (B, N): ``|L⁻¹d|²`` by forward
        substitution, element-wise (``torch.linalg.solve_triangular`` on (B, 3, N) is ~50× slower on CPU)."""
        lo = self.chol
        a, b, c = lo[:, 0, 0, None], lo[:, 1, 0, None], lo[:, 1, 1, None]
        e, f, g = lo[:, 2, 0, None], lo[:, 2, 1, None], lo[:, 2, 2, None]
        y0 = d[..., 0] / a
        y1 = (d[..., 1] - b * y0) / c
        y2 = (d[..., 2] - e * y0 - f * y1) / g
        return y0 * y0 + y1 * y1 + y2 * y2

    def nll(self, disp: torch.Tensor) -> torch.Tensor:
        """Negative log-likelihood (B,) of displacements (B, 3) in voxels under N(0, Σ)."""
        q = self.mahalanobis2(disp.unsqueeze(1))[:, 0]
        logdet_half = torch.log(torch.diagonal(self.chol, dim1=-2, dim2=-1)).sum(-1)
        return 0.5 * q + 1.5 * math.log(2 * math.pi) + logdet_half


def crop_patches_3d(maps: torch.Tensor, pos: torch.Tensor, size: int, fill: float = 0.0) -> torch.Tensor:
    """(B, C, size, size, size) crops of ``maps`` (B, C, D, H, W) centred on the voxels containing ``pos`` (B, 3)."""
    b, c, d, h, w = maps.shape
    half = size // 2
    padded = F.pad(maps, (half,) * 6, value=fill)
    hp, wp = h + 2 * half, w + 2 * half
    idx = torch.floor(pos).long().clamp_min(0)
    idx = torch.minimum(idx, torch.tensor([d - 1, h - 1, w - 1], device=maps.device))
    ar = torch.arange(size, device=maps.device)
    offs = ((ar.view(size, 1, 1) * hp + ar.view(1, size, 1)) * wp + ar.view(1, 1, size)).view(1, -1)
    flat = (idx[:, 0:1] * hp + idx[:, 1:2]) * wp + idx[:, 2:3] + offs
    out = torch.gather(padded.flatten(2), 2, flat.unsqueeze(1).expand(b, c, size ** 3))
    return out.view(b, c, size, size, size)


def voxel_offsets(pos: torch.Tensor, shape: tuple[int, int, int]) -> torch.Tensor:
    """(B, D·H·W, 3) offsets of every voxel centre from ``pos`` (B, 3), in flat (i, j, k) order."""
    d, h, w = shape
    grids = torch.meshgrid(*(torch.arange(n, device=pos.device, dtype=pos.dtype) + 0.5 for n in (d, h, w)),
                           indexing="ij")
    centres = torch.stack(grids, -1).view(1, -1, 3)
    return centres - pos.view(-1, 1, 3)


class AttentionWindow3D(nn.Module):
    """Window of one kind; ``learned`` owns the covariance network (see the module docstring)."""

    def __init__(self, kind: Window3DKind = "learned", *, patch: int = 7, hidden: int = 64,
                 sigma_min: float = 0.5, sigma_max: float = 3.0, sigma_init: float = 1.5,
                 offdiag_max: float = 0.5, shape: MaskShape = "ellipse", radius: float = 2.0,
                 temperature: float = 0.25, truncate: float = 3.0) -> None:
        super().__init__()
        if kind not in ("learned", "none") and kind not in FIXED_SIZES_3D:
            raise ValueError(f"unknown 3-D window {kind!r}; expected learned, fixed3, fixed5 or none")
        if shape not in ("ellipse", "gaussian"):
            raise ValueError(f"unknown mask shape {shape!r}; expected ellipse or gaussian")
        if patch < 3 or patch % 2 == 0:
            raise ValueError(f"patch must be an odd size >= 3, got {patch}")
        if not 0 < sigma_min < sigma_init < sigma_max:
            raise ValueError(f"need 0 < sigma_min < sigma_init < sigma_max, got {sigma_min}, {sigma_init}, {sigma_max}")
        if not 0 <= offdiag_max <= 1:
            raise ValueError(f"offdiag_max must be in [0, 1], got {offdiag_max}")
        self.kind, self.patch, self.shape = kind, patch, shape
        self.sigma_min, self.sigma_max, self.offdiag_max = sigma_min, sigma_max, offdiag_max
        self.radius, self.temperature, self.truncate = radius, temperature, truncate
        if kind == "learned":
            self.net = nn.Sequential(nn.Linear(2 * patch ** 3 + 3, hidden), nn.ReLU(),
                                     nn.Linear(hidden, hidden), nn.ReLU())
            self.head = nn.Linear(hidden, 6)
            with torch.no_grad():  # start as an isotropic window of sigma_init voxels
                self.head.weight.mul_(0.1)
                frac = (sigma_init - sigma_min) / (sigma_max - sigma_min)
                self.head.bias.copy_(torch.tensor([math.log(frac / (1 - frac))] * 3 + [0.0] * 3))

    @property
    def reach_vox(self) -> float:
        """Largest |Δ| along any axis (voxels) from the agent's position to a selectable voxel centre."""
        if self.kind in FIXED_SIZES_3D:
            return FIXED_SIZES_3D[self.kind] // 2 + 1.0
        if self.kind == "learned":
            return self.truncate * self.sigma_max * math.sqrt(1 + 2 * self.offdiag_max ** 2)
        return math.inf

    def params(self, value: torch.Tensor, grid: torch.Tensor, pos: torch.Tensor) -> Window3DParams | None:
        """Cholesky factors from the patch around the agent; ``None`` for fixed windows and ``none``."""
        if self.kind != "learned":
            return None
        b = grid.shape[0]
        patch = crop_patches_3d(torch.stack([1.0 + value, grid], 1), pos, self.patch)
        frac = pos - torch.floor(pos) - 0.5
        z = self.head(self.net(torch.cat([patch.reshape(b, -1), frac], 1)))
        diag = self.sigma_min + (self.sigma_max - self.sigma_min) * torch.sigmoid(z[:, :3])
        off = self.offdiag_max * self.sigma_max * torch.tanh(z[:, 3:])
        zero = torch.zeros_like(off[:, 0])
        chol = torch.stack([
            torch.stack([diag[:, 0], zero, zero], -1),
            torch.stack([off[:, 0], diag[:, 1], zero], -1),
            torch.stack([off[:, 1], off[:, 2], diag[:, 2]], -1)], -2)
        return Window3DParams(chol)

    def _soft(self, q: torch.Tensor) -> torch.Tensor:
        return soft_mask(q, self.shape, self.radius, self.temperature, self.truncate)

    def mask(self, params: Window3DParams | None, pos: torch.Tensor, shape: tuple[int, int, int]) -> torch.Tensor:
        """(B, D, H, W) mask in [0, 1] around ``pos`` (differentiable in Σ for the learned window)."""
        b = pos.shape[0]
        if self.kind == "none":
            return torch.ones(b, *shape, device=pos.device)
        if self.kind in FIXED_SIZES_3D:
            half = FIXED_SIZES_3D[self.kind] // 2
            idx = torch.floor(pos).long()
            centre = torch.floor(voxel_offsets(torch.zeros_like(pos), shape)).long()  # voxel indices
            inside = ((centre - idx.view(b, 1, 3)).abs() <= half).all(-1)
            return inside.float().view(b, *shape)
        assert params is not None
        return self._soft(params.mahalanobis2(voxel_offsets(pos.float(), shape))).view(b, *shape)

    def mask_at(self, params: Window3DParams | None, pos: torch.Tensor, vox: torch.Tensor) -> torch.Tensor:
        """(B,) mask value at integer voxels ``vox`` (B, 3) — what Q(s, a) needs, without the full map."""
        b = pos.shape[0]
        if self.kind == "none":
            return torch.ones(b, device=pos.device)
        if self.kind in FIXED_SIZES_3D:
            half = FIXED_SIZES_3D[self.kind] // 2
            return ((vox - torch.floor(pos).long()).abs() <= half).all(1).float()
        assert params is not None
        d = vox.float() + 0.5 - pos.float()
        return self._soft(params.mahalanobis2(d.unsqueeze(1))[:, 0])

    def fixed_covariance(self, b: int, shape: tuple[int, int, int], device: torch.device | None = None
                         ) -> torch.Tensor:
        """Covariance (B, 3, 3) voxel² of the uniform distribution over a hard window (or the whole grid)."""
        sides = [float(n) for n in shape] if self.kind == "none" else [float(FIXED_SIZES_3D[self.kind])] * 3
        return torch.diag(torch.tensor([s * s / 12.0 for s in sides], device=device)).expand(b, 3, 3).clone()
