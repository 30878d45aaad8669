"""Pictures of planning decisions, like the paper's Fig. 3/5: value map, window, subgoal(s)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

from hide.planners.planner import PlanResult  # noqa: E402


def _ellipse(ax, centre_rc: np.ndarray, cov_px: np.ndarray, n_sigma: float, **kw) -> None:
    """Draw the n-σ ellipse of a (row, col) covariance in image coordinates (x = col, y = row)."""
    cov_xy = cov_px[::-1, ::-1]  # (row, col) → (col, row) = image (x, y)
    vals, vecs = np.linalg.eigh(cov_xy)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2 * n_sigma * np.sqrt(np.maximum(vals[::-1], 0))
    ax.add_patch(Ellipse((centre_rc[1], centre_rc[0]), w, h, angle=angle, fill=False, **kw))


def plot_plan(occupancy: np.ndarray, plan_result: PlanResult, path: str | Path, pos: Sequence[float],
              goal: Sequence[float], chain: Sequence[Sequence[float]] | None = None,
              n_sigma: float = 2.0, title: str = "") -> Path:
    """Save a two-panel picture: left the value map ``1 + V`` with walls, the window's n-σ ellipse,
    the agent, the goal and the chosen subgoal (and an optional ``chain`` of subgoals); right the
    window mask times ``1 + V`` (what the argmax sees).

    ``pos``, ``goal`` and the ``chain`` entries are continuous **pixel** coordinates ``(row, col)``
    (convert world positions with ``GridFrame.world_to_pixel``). Returns the written path.
    """
    occ = np.asarray(occupancy, dtype=np.float32)
    u = 1.0 + np.asarray(plan_result.value_map)
    if u.shape != occ.shape:
        raise ValueError(f"value map {u.shape} and occupancy {occ.shape} differ")
    pos, goal = np.asarray(pos, float), np.asarray(goal, float)
    sub = np.asarray(plan_result.pixel, float) + 0.5
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    extent = (0, occ.shape[1], occ.shape[0], 0)  # pixel (r, c) covers [c, c+1) × [r, r+1)
    shown = np.ma.masked_where(occ < 0.5, u)
    for ax, img, label in ((axes[0], shown, "value 1+V"),
                           (axes[1], np.ma.masked_where(occ < 0.5, plan_result.mask * u), "mask · (1+V)")):
        ax.imshow(np.where(occ < 0.5, 0.15, 1.0), cmap="gray", vmin=0, vmax=1, extent=extent)
        im = ax.imshow(img, cmap="viridis", vmin=0, vmax=1, extent=extent)
        fig.colorbar(im, ax=ax, fraction=0.046, label=label)
        ax.plot(pos[1], pos[0], "o", color="white", mec="black", ms=9, label="agent")
        ax.plot(goal[1], goal[0], "*", color="red", mec="black", ms=14, label="goal")
        ax.plot(sub[1], sub[0], "o", color="lime", mec="black", ms=9, label="subgoal")
        if chain is not None and len(chain):
            ch = np.vstack([pos[None], np.asarray(chain, float)])
            ax.plot(ch[:, 1], ch[:, 0], "-o", color="orange", ms=4, lw=1.5, label="subgoal chain")
        ax.set_xlim(0, occ.shape[1])
        ax.set_ylim(occ.shape[0], 0)
    _ellipse(axes[0], pos, np.asarray(plan_result.covariance_px), n_sigma, color="white", lw=2,
             ls="--", label=f"window {n_sigma:g}σ")
    axes[0].legend(loc="lower left", fontsize=7, framealpha=0.7)
    axes[0].set_title(title or "value map and window")
    axes[1].set_title(f"masked map, Q = {plan_result.q:.2f}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_window_cases(occupancies: Sequence[np.ndarray], results: Sequence[PlanResult],
                      positions: Sequence[Sequence[float]], titles: Sequence[str], path: str | Path,
                      n_sigma: float = 2.0) -> Path:
    """One panel per case: walls, the window mask, its n-σ ellipse, the agent and the chosen subgoal.

    Shows how the learned Σ depends on the surroundings (corridor vs open room, near vs far from a
    wall). ``positions`` are continuous pixel (row, col) coordinates.
    """
    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(3.3 * n, 3.6), squeeze=False)
    for ax, occ, res, pos, title in zip(axes[0], occupancies, results, positions, titles, strict=True):
        occ = np.asarray(occ)
        extent = (0, occ.shape[1], occ.shape[0], 0)
        ax.imshow(np.where(occ < 0.5, 0.15, 1.0), cmap="gray", vmin=0, vmax=1, extent=extent)
        ax.imshow(np.ma.masked_where(occ < 0.5, res.mask), cmap="magma", vmin=0, vmax=1, alpha=0.75,
                  extent=extent)
        pos = np.asarray(pos, float)
        _ellipse(ax, pos, np.asarray(res.covariance_px), n_sigma, color="cyan", lw=2)
        sub = np.asarray(res.pixel, float) + 0.5
        ax.plot(pos[1], pos[0], "o", color="white", mec="black", ms=8)
        ax.plot(sub[1], sub[0], "o", color="lime", mec="black", ms=8)
        sr, sc = np.sqrt(np.diag(res.covariance_px))
        ax.set_title(f"{title}\nσ_row {sr:.1f} px, σ_col {sc:.1f} px", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_window_over_training(episodes: Sequence[int], sigmas: dict[str, np.ndarray], path: str | Path) -> Path:
    """σ_row and σ_col (px) of the window at fixed probe positions, over training episodes.

    ``sigmas[name]`` is an (E, 2) array of (σ_row, σ_col) for each snapshot episode.
    """
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for name, s in sigmas.items():
        s = np.asarray(s)
        line, = ax.plot(episodes, s[:, 0], "-", label=f"{name}: σ_row")
        ax.plot(episodes, s[:, 1], "--", color=line.get_color(), label=f"{name}: σ_col")
    ax.set_xlabel("training episode")
    ax.set_ylabel("window σ (pixels = metres)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
