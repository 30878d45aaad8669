"""The attention window: where on the value map the planner may put its next subgoal.

Learned window (paper eq. 5-6, made to actually learn): a small network looks at a fixed-size patch
(``patch`` × ``patch`` pixels, default 15) of ``[1 + V, occupancy]`` centred on the agent's pixel
(outside the grid: walls with value 0) plus the agent's sub-pixel offset inside its pixel, and
predicts ``(z₁, z₂, z₃)``. It is an MLP on the flattened patch: the patch has a fixed size whatever the
grid, so the same weights run on any grid size or shape, and unlike a CNN + global pooling it sees
*where* the walls are around the agent (which the orientation ρ needs); it is also ~20× cheaper than
a small CNN on 1024 patches on CPU. Σ (pixel units, axes ``(row, col)``) is

    σ_row, σ_col = σ_min + (σ_max − σ_min)·sigmoid(z₁,₂)      (bounded and smooth: no dead gradient)
    ρ = ρ_max · tanh(z₃)

The mask is evaluated at pixel centres ``(r + ½, c + ½)`` with d = centre − position and Mahalanobis
distance ``q = dᵀΣ⁻¹d``:

* ``"ellipse"`` (default): ``m = sigmoid((c² − q)/T)`` — ≈ 1 inside the c-σ ellipse, ≈ 0 outside, a
  soft boundary of width T. Inside, ``m·(1+V)`` ≈ ``1+V``, so the argmax makes progress to the goal as
  with the reference's hard window, while the Bellman error at pixels near the boundary moves Σ.
* ``"gaussian"``: ``m = exp(−q/2)``, the density normalised to a peak of 1 (the paper's "M · V"
  literally); it also prefers pixels near the agent, so subgoals are shorter.

Both are zero beyond ``truncate`` σ (q > truncate²), which bounds how far a subgoal can be
(``reach_px``). Fixed windows are hard squares of 3, 5 or 9 **pixels** per side centred on the agent's
pixel (at the paper's 1 px/m: 3 m, 5 m, 9 m), like the paper's HiDe-3×3/5×5/9×9 ablation; ``"none"``
lets the whole map through (the subgoal is then the goal itself).

Batch-1 numpy twins (``params_np``, ``mask_np``, ``covariance_np``, :func:`soft_mask_np`,
:func:`crop_patch_np`): one live decision (``HiDePlanner.plan``) runs the same float32 formulas in a few NumPy
calls instead of dozens of small torch ones, on numpy views of the window network's weights.
``tests/test_fast_plan.py`` checks each twin against its torch original and the whole plan against the torch
path on the published planners.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

WindowKind = Literal["learned", "fixed3", "fixed5", "fixed9", "none"]
MaskShape = Literal["ellipse", "gaussian"]
FIXED_SIZES = {"fixed3": 3, "fixed5": 5, "fixed9": 9}


@dataclass
class WindowParams:
    """Per-sample Gaussian window parameters in pixels (each (B,))."""

    sigma_row: torch.Tensor
    sigma_col: torch.Tensor
    rho: torch.Tensor

    def covariance(self) -> torch.Tensor:
        """(B, 2, 2) covariance in px², axes (row, col)."""
        sr, sc, rho = self.sigma_row, self.sigma_col, self.rho
        off = rho * sr * sc
        return torch.stack([torch.stack([sr * sr, off], -1), torch.stack([off, sc * sc], -1)], -2)

    def detach(self) -> WindowParams:
        return WindowParams(self.sigma_row.detach(), self.sigma_col.detach(), self.rho.detach())

    def mahalanobis2(self, d_row: torch.Tensor, d_col: torch.Tensor) -> torch.Tensor:
        """Squared Mahalanobis distance of offsets; d_* broadcast against (B, 1, 1) or (B,)."""
        shape = (-1,) + (1,) * (d_row.dim() - 1)
        sr, sc, rho = (t.view(shape) for t in (self.sigma_row, self.sigma_col, self.rho))
        a, b = d_row / sr, d_col / sc
        return (a * a - 2 * rho * a * b + b * b) / (1 - rho * rho)

    def nll(self, disp_rc: torch.Tensor) -> torch.Tensor:
        """Negative log-likelihood (B,) of displacements (B, 2) in px under N(0, Σ)."""
        q = self.mahalanobis2(disp_rc[:, 0], disp_rc[:, 1])
        return (0.5 * q + math.log(2 * math.pi) + torch.log(self.sigma_row) + torch.log(self.sigma_col)
                + 0.5 * torch.log1p(-self.rho * self.rho))


def soft_mask(q: torch.Tensor, shape: MaskShape, radius: float, temperature: float, truncate: float) -> torch.Tensor:
    """The window's value at squared Mahalanobis distances ``q`` (any rank): ``ellipse`` or ``gaussian`` (see
    the module docstring), zero beyond ``truncate`` σ."""
    if shape == "ellipse":
        m = torch.sigmoid((radius ** 2 - q) / temperature)
    else:
        m = torch.exp(-0.5 * q)
    return torch.where(q <= truncate ** 2, m, torch.zeros_like(m))


def soft_mask_np(q: np.ndarray, shape: MaskShape, radius: float, temperature: float, truncate: float) -> np.ndarray:
    """Numpy twin of :func:`soft_mask` (float32 ``q`` in, float32 out)."""
    if shape == "ellipse":
        with np.errstate(over="ignore"):  # far pixels: exp → inf, m → 0, as torch's sigmoid gives
            m = 1.0 / (1.0 + np.exp((q - radius ** 2) / temperature))  # sigmoid((c² − q)/T)
    else:
        m = np.exp(-0.5 * q)
    m[~(q <= truncate ** 2)] = 0.0
    return m


def crop_patches(maps: torch.Tensor, pos_rc: torch.Tensor, size: int, fill: float = 0.0) -> torch.Tensor:
    """Crop (B, C, size, size) patches of ``maps`` (B, C, H, W) centred on the pixels containing ``pos_rc``."""
    b, c, h, w = maps.shape
    half = size // 2
    padded = F.pad(maps, (half, half, half, half), value=fill)
    wp = w + 2 * half
    idx = torch.floor(pos_rc).long().clamp_min(0)
    idx = torch.minimum(idx, torch.tensor([h - 1, w - 1], device=maps.device))
    # flat index of each patch pixel in the padded map (pixel r sits at r + half there), one gather
    ar = torch.arange(size, device=maps.device)
    offs = (ar.view(size, 1) * wp + ar.view(1, size)).view(1, -1)
    flat = (idx[:, 0:1] * wp + idx[:, 1:2]) + offs                                # (B, size²)
    out = torch.gather(padded.flatten(2), 2, flat.unsqueeze(1).expand(b, c, size * size))
    return out.view(b, c, size, size)


def crop_patch_np(maps: Sequence[np.ndarray], pos_rc: np.ndarray, size: int, fill: float = 0.0) -> np.ndarray:
    """Batch-1 numpy twin of :func:`crop_patches`: the (C, size, size) patch of the C maps (H, W) centred on the
    pixel containing ``pos_rc`` (2,) (clamped to the grid), ``fill`` outside it."""
    h, w = maps[0].shape
    half = size // 2
    r = min(max(int(math.floor(pos_rc[0])), 0), h - 1) - half  # patch origin in the map
    c = min(max(int(math.floor(pos_rc[1])), 0), w - 1) - half
    r0, r1, c0, c1 = max(r, 0), min(r + size, h), max(c, 0), min(c + size, w)
    out = np.full((len(maps), size, size), fill, dtype=maps[0].dtype)
    for k, m in enumerate(maps):
        out[k, r0 - r:r1 - r, c0 - c:c1 - c] = m[r0:r1, c0:c1]
    return out


def pixel_offsets(pos_rc: torch.Tensor, h: int, w: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, H, 1) row and (B, 1, W) column offsets of pixel centres from ``pos_rc``."""
    dr = (torch.arange(h, device=pos_rc.device, dtype=pos_rc.dtype) + 0.5).view(1, h, 1) - pos_rc[:, 0].view(-1, 1, 1)
    dc = (torch.arange(w, device=pos_rc.device, dtype=pos_rc.dtype) + 0.5).view(1, 1, w) - pos_rc[:, 1].view(-1, 1, 1)
    return dr, dc


def _linear_np(x: np.ndarray, w_t: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x @ w_t + b`` for one input vector, without BLAS: OpenBLAS hands the window's first product (452×64)
    to its thread pool, whose wake-ups on a busy machine cost ~10× the product itself (``bench/bench_plan.py``)."""
    return np.einsum("i,ij->j", x, w_t) + b


class AttentionWindow(nn.Module):
    """Window of one kind; ``learned`` owns the size-agnostic covariance network."""

    def __init__(self, kind: WindowKind = "learned", *, patch: int = 15, hidden: int = 64,
                 sigma_min: float = 0.5, sigma_max: float = 6.0, sigma_init: float = 2.0,
                 rho_max: float = 0.9, shape: MaskShape = "ellipse", radius: float = 2.0,
                 temperature: float = 0.25, truncate: float = 3.0) -> None:
        super().__init__()
        if kind not in ("learned", "none") and kind not in FIXED_SIZES:
            raise ValueError(f"unknown window {kind!r}; expected learned, fixed3, fixed5, fixed9 or none")
        if shape not in ("ellipse", "gaussian"):
            raise ValueError(f"unknown mask shape {shape!r}; expected ellipse or gaussian")
        if patch < 3 or patch % 2 == 0:
            raise ValueError(f"patch must be an odd size >= 3, got {patch}")
        if not 0 < sigma_min < sigma_init < sigma_max:
            raise ValueError(f"need 0 < sigma_min < sigma_init < sigma_max, got {sigma_min}, {sigma_init}, {sigma_max}")
        self.kind, self.patch, self.shape = kind, patch, shape
        self.sigma_min, self.sigma_max, self.rho_max = sigma_min, sigma_max, rho_max
        self.radius, self.temperature, self.truncate = radius, temperature, truncate
        if kind == "learned":
            self.net = nn.Sequential(
                nn.Linear(2 * patch * patch + 2, hidden), nn.ReLU(),
                nn.Linear(hidden, hidden), nn.ReLU(),
            )
            self.head = nn.Linear(hidden, 3)
            with torch.no_grad():  # start as an isotropic window of sigma_init px
                self.head.weight.mul_(0.1)
                frac = (sigma_init - sigma_min) / (sigma_max - sigma_min)
                self.head.bias.copy_(torch.tensor([math.log(frac / (1 - frac))] * 2 + [0.0]))

    @property
    def reach_px(self) -> float:
        """Largest |Δrow| or |Δcol| (px) from the agent's position to a selectable pixel centre."""
        if self.kind in FIXED_SIZES:
            return FIXED_SIZES[self.kind] // 2 + 1.0
        if self.kind == "learned":
            return self.truncate * self.sigma_max
        return math.inf

    def params(self, value: torch.Tensor, grid: torch.Tensor, pos_rc: torch.Tensor) -> WindowParams | None:
        """Σ parameters from the patch around the agent; ``None`` for fixed windows and ``none``."""
        if self.kind != "learned":
            return None
        b = grid.shape[0]
        patch = crop_patches(torch.stack([1.0 + value, grid], 1), pos_rc, self.patch)
        frac = pos_rc - torch.floor(pos_rc) - 0.5  # where inside its pixel the agent is, in [-½, ½)
        z = self.head(self.net(torch.cat([patch.reshape(b, -1), frac], 1)))
        span = self.sigma_max - self.sigma_min
        sr = self.sigma_min + span * torch.sigmoid(z[:, 0])
        sc = self.sigma_min + span * torch.sigmoid(z[:, 1])
        return WindowParams(sr, sc, self.rho_max * torch.tanh(z[:, 2]))

    def numpy_weights(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(Wᵀ, b)`` of the learned window's three layers as numpy views, for :meth:`params_np`.

        The views share memory with the parameters: optimiser steps and ``load_state_dict`` write in place, so
        they stay current; a rebinding (``.to()``, a new ``Parameter``, a deep copy) changes a ``data_ptr`` and
        rebuilds them (as ``Controller._numpy_params``) — never stale. ``RuntimeError`` unless float32 on CPU."""
        layers = (self.net._modules["0"], self.net._modules["2"], self._modules["head"])  # as net[0], net[2], head
        tensors = [t for layer in layers for t in (layer._parameters["weight"], layer._parameters["bias"])]
        key = tuple(t.data_ptr() for t in tensors)
        if key != self.__dict__.get("_np_key"):
            if any(t.device.type != "cpu" or t.dtype != torch.float32 for t in tensors):
                raise RuntimeError("AttentionWindow.params_np needs float32 CPU parameters; use params() otherwise")
            self._np_layers = [(w.detach().numpy().T, b.detach().numpy())
                               for w, b in zip(tensors[::2], tensors[1::2], strict=True)]
            self._np_key = key
        return self._np_layers

    def params_np(self, value: np.ndarray, grid: np.ndarray, pos_rc: np.ndarray) -> np.ndarray | None:
        """Batch-1 numpy twin of :meth:`params`: ``(σ_row, σ_col, ρ)`` float32 (3,) for the value map and
        occupancy (H, W) float32 at ``pos_rc`` (2,) float32; ``None`` for fixed windows and ``none``."""
        if self.kind != "learned":
            return None
        (w1, b1), (w2, b2), (w3, b3) = self.numpy_weights()
        patch = crop_patch_np((1.0 + value, grid), pos_rc, self.patch)
        frac = pos_rc - np.floor(pos_rc) - 0.5
        x = np.maximum(_linear_np(np.concatenate([patch.reshape(-1), frac]), w1, b1), 0.0)
        z = _linear_np(np.maximum(_linear_np(x, w2, b2), 0.0), w3, b3)
        span = self.sigma_max - self.sigma_min
        out = np.empty(3, dtype=np.float32)
        with np.errstate(over="ignore"):  # z ≪ 0: exp → inf, sigmoid → 0, as torch's
            out[:2] = self.sigma_min + span * (1.0 / (1.0 + np.exp(-z[:2])))
        out[2:] = self.rho_max * np.tanh(z[2:])
        return out

    def mask_np(self, params: np.ndarray | None, pos_rc: np.ndarray, h: int, w: int) -> np.ndarray:
        """Batch-1 numpy twin of :meth:`mask`: (H, W) float32 around ``pos_rc`` (2,) float32."""
        if self.kind == "none":
            return np.ones((h, w), dtype=np.float32)
        if self.kind in FIXED_SIZES:
            half = FIXED_SIZES[self.kind] // 2
            r, c = math.floor(pos_rc[0]), math.floor(pos_rc[1])
            out = np.zeros((h, w), dtype=np.float32)
            out[max(r - half, 0):max(r + half + 1, 0), max(c - half, 0):max(c + half + 1, 0)] = 1.0
            return out
        assert params is not None
        sr, sc, rho = params[0:1], params[1:2], params[2:3]  # (1,) float32: python scalars stay float32
        a = ((np.arange(h, dtype=np.float32) + 0.5) - pos_rc[0:1])[:, None] / sr  # as pixel_offsets, mahalanobis2
        b = ((np.arange(w, dtype=np.float32) + 0.5) - pos_rc[1:2])[None, :] / sc
        q = (a * a - 2 * rho * a * b + b * b) / (1 - rho * rho)
        return soft_mask_np(q, self.shape, self.radius, self.temperature, self.truncate)

    def covariance_np(self, params: np.ndarray | None, h: int, w: int) -> np.ndarray:
        """Batch-1 numpy twin of :meth:`WindowParams.covariance` (learned) or :meth:`fixed_covariance`: (2, 2)
        float32 px², axes (row, col)."""
        if params is None:
            side_r, side_c = (float(h), float(w)) if self.kind == "none" else (float(FIXED_SIZES[self.kind]),) * 2
            return np.diag(np.array([side_r ** 2 / 12.0, side_c ** 2 / 12.0], dtype=np.float32))
        sr, sc, rho = params  # float32 scalars: their products stay float32
        off = rho * sr * sc
        return np.array([[sr * sr, off], [off, sc * sc]], dtype=np.float32)

    def _soft(self, q: torch.Tensor) -> torch.Tensor:
        return soft_mask(q, self.shape, self.radius, self.temperature, self.truncate)

    def mask(self, params: WindowParams | None, pos_rc: torch.Tensor, h: int, w: int) -> torch.Tensor:
        """(B, H, W) mask in [0, 1] around ``pos_rc`` (differentiable in Σ for the learned window)."""
        b = pos_rc.shape[0]
        if self.kind == "none":
            return torch.ones(b, h, w, device=pos_rc.device)
        if self.kind in FIXED_SIZES:
            half = FIXED_SIZES[self.kind] // 2
            idx = torch.floor(pos_rc).long()
            rr = torch.arange(h, device=pos_rc.device).view(1, h, 1)
            cc = torch.arange(w, device=pos_rc.device).view(1, 1, w)
            inside = ((rr - idx[:, 0].view(b, 1, 1)).abs() <= half) & ((cc - idx[:, 1].view(b, 1, 1)).abs() <= half)
            return inside.float()
        assert params is not None
        dr, dc = pixel_offsets(pos_rc.float(), h, w)
        return self._soft(params.mahalanobis2(dr, dc))

    def mask_at(self, params: WindowParams | None, pos_rc: torch.Tensor, pix_rc: torch.Tensor) -> torch.Tensor:
        """(B,) mask value at integer pixels ``pix_rc`` (B, 2) — what Q(s, a) needs, without the full map."""
        b = pos_rc.shape[0]
        if self.kind == "none":
            return torch.ones(b, device=pos_rc.device)
        if self.kind in FIXED_SIZES:
            half = FIXED_SIZES[self.kind] // 2
            idx = torch.floor(pos_rc).long()
            return ((pix_rc - idx).abs() <= half).all(1).float()
        assert params is not None
        d = pix_rc.float() + 0.5 - pos_rc.float()
        return self._soft(params.mahalanobis2(d[:, 0], d[:, 1]))

    def fixed_covariance(self, b: int, h: int, w: int, device: torch.device | None = None) -> torch.Tensor:
        """Covariance (B, 2, 2) px² of the uniform distribution over a hard window (or the whole grid)."""
        side_r, side_c = (float(h), float(w)) if self.kind == "none" else (float(FIXED_SIZES[self.kind]),) * 2
        cov = torch.diag(torch.tensor([side_r ** 2 / 12.0, side_c ** 2 / 12.0], device=device))
        return cov.expand(b, 2, 2).clone()
