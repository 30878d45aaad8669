"""Pictures of 3-D planning: slices of a voxel value map with the subgoal chain, and the chain in joint space."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hide.agents.voxels import VoxelFrame  # noqa: E402


def plot_value_slices(value: np.ndarray, occupancy: np.ndarray, frame: VoxelFrame, path: str | Path,
                      chain: Sequence[Sequence[float]] = (), start: Sequence[float] | None = None,
                      goal: Sequence[float] | None = None, axis: int = 2, dims: Sequence[str] = ("q1", "q2", "q3"),
                      title: str = "") -> Path:
    """One panel per slice along ``axis`` of ``1 + V`` (occupied voxels grey), with the configurations of
    ``chain`` (the subgoals, in order), ``start`` and ``goal`` drawn in the slice that holds them."""
    value, occupancy = np.asarray(value), np.asarray(occupancy)
    n = value.shape[axis]
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.4 * rows), squeeze=False)
    others = [a for a in range(3) if a != axis]
    lo, hi = np.asarray(frame.low), frame.high
    extent = (lo[others[1]], hi[others[1]], lo[others[0]], hi[others[0]])
    pts = np.asarray(chain, dtype=float).reshape(-1, 3)
    for k in range(rows * cols):
        ax = axes[k // cols][k % cols]
        if k >= n:
            ax.axis("off")
            continue
        img = np.take(1.0 + value, k, axis=axis)
        free = np.take(occupancy, k, axis=axis) > 0.5
        ax.imshow(np.where(free, img, np.nan), origin="lower", extent=extent, aspect="auto", cmap="viridis",
                  vmin=0.0, vmax=1.0)
        ax.imshow(np.where(free, np.nan, 1.0), origin="lower", extent=extent, aspect="auto", cmap="gray_r",
                  vmin=0.0, vmax=2.0)
        slab = (lo[axis] + k * frame.cell_sizes[axis], lo[axis] + (k + 1) * frame.cell_sizes[axis])
        ax.set_title(f"{dims[axis]} ∈ [{slab[0]:.2f}, {slab[1]:.2f})", fontsize=7)
        ax.tick_params(labelsize=6)

        def here(q: np.ndarray, slab: tuple[float, float] = slab) -> np.ndarray:
            return (q[..., axis] >= slab[0]) & (q[..., axis] < slab[1])

        if len(pts):
            sel = here(pts)
            ax.plot(pts[sel, others[1]], pts[sel, others[0]], "o", color="white", mec="black", ms=4)
        for q, style in ((start, "s"), (goal, "*")):
            if q is not None and here(np.asarray(q)):
                ax.plot(q[others[1]], q[others[0]], style, color="red", mec="black", ms=8)
    fig.supxlabel(f"{dims[others[1]]} (rad)", fontsize=8)
    fig.supylabel(f"{dims[others[0]]} (rad)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_chain_3d(occupancy: np.ndarray, frame: VoxelFrame, chains: dict[str, Sequence[Sequence[float]]],
                  path: str | Path, start: Sequence[float], goal: Sequence[float],
                  dims: Sequence[str] = ("q1", "q2", "q3"), title: str = "") -> Path:
    """Occupied voxels (faint) and one polyline per named chain of configurations, in joint space."""
    fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(projection="3d")
    occ = np.argwhere(np.asarray(occupancy) < 0.5)
    centres = frame.voxel_center(occ)
    ax.scatter(centres[:, 0], centres[:, 1], centres[:, 2], s=6, c="grey", alpha=0.12, depthshade=False)
    for (name, chain), colour in zip(chains.items(), ("tab:blue", "tab:orange", "tab:green", "tab:red"),
                                     strict=False):
        pts = np.asarray([start, *chain], dtype=float)
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "-o", color=colour, ms=3, lw=1.5, label=name)
    ax.scatter(*np.asarray(start), s=60, c="red", marker="s", label="start")
    ax.scatter(*np.asarray(goal), s=120, c="gold", marker="*", edgecolors="black", label="target pose")
    ax.set_xlabel(f"{dims[0]} (rad)")
    ax.set_ylabel(f"{dims[1]} (rad)")
    ax.set_zlabel(f"{dims[2]} (rad)")
    ax.legend(fontsize=7, loc="upper left")
    if title:
        ax.set_title(title, fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
