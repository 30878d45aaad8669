"""Pictures of bodies in mazes: top-down MuJoCo frames, episode videos, maze + trajectory plots.

Rendering is headless by default (``MUJOCO_GL=egl``, set before MuJoCo is first imported unless the
caller chose a backend); shadows and reflections are off (~2–7 ms per frame here). Frames come from
the model's orthographic camera ``top`` (see :func:`hide.agents.bodies.base.maze_world_xml`), which shows
the whole maze with north up, as the ``.maze`` text reads.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first `import mujoco` to take effect

import atexit  # noqa: E402
import weakref  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from hide.agents.maze import Layout  # noqa: E402

_LIVE_RENDERERS: weakref.WeakSet[mujoco.Renderer] = weakref.WeakSet()
_AT_EXIT_REGISTERED = False


def _close_live_renderers() -> None:
    # A renderer garbage-collected during interpreter teardown frees its EGL context after MuJoCo's
    # own exit hook terminated the EGL display, and prints an ignored EGLError; closing the
    # survivors first avoids that. Registered after the first context exists, so it runs before
    # MuJoCo's hook (exit hooks run last-registered first).
    for renderer in list(_LIVE_RENDERERS):
        renderer.close()


def make_renderer(model: mujoco.MjModel, height: int = 480, width: int = 480) -> mujoco.Renderer:
    """An offscreen renderer for ``model`` (frame size ``height × width``); closed at exit if still open."""
    if height < 16 or width < 16:
        raise ValueError(f"frame size must be at least 16×16 pixels, got {height}×{width}")
    if height > model.vis.global_.offheight or width > model.vis.global_.offwidth:
        raise ValueError(f"frame size {height}×{width} exceeds the model's offscreen buffer "
                         f"{model.vis.global_.offheight}×{model.vis.global_.offwidth}")
    global _AT_EXIT_REGISTERED
    backend = os.environ.get("MUJOCO_GL", "").lower()
    context = getattr(mujoco, "GLContext", None)
    if backend == "egl" and (context is None or context.__module__ != "mujoco.egl"):
        # MuJoCo was imported before MUJOCO_GL=egl was set and bound another backend (GLFW aborts
        # the whole process without a display): fail with a message instead.
        raise RuntimeError("MuJoCo was imported before MUJOCO_GL=egl took effect (its GL backend is "
                           f"{getattr(context, '__module__', None)!r}); set MUJOCO_GL=egl in the "
                           "environment or import agents before mujoco")
    renderer = mujoco.Renderer(model, height, width)
    _LIVE_RENDERERS.add(renderer)
    if not _AT_EXIT_REGISTERED:
        atexit.register(_close_live_renderers)
        _AT_EXIT_REGISTERED = True
    return renderer


def render_top_down(renderer: mujoco.Renderer, data: mujoco.MjData, camera: str = "top") -> np.ndarray:
    """One ``(H, W, 3) uint8`` RGB frame from ``camera``, shadows and reflections off."""
    renderer.update_scene(data, camera=camera)
    flags = renderer.scene.flags
    flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
    return renderer.render()


def save_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 10.0) -> Path:
    """Write RGB frames to ``path``: ``.mp4`` (H.264 via imageio-ffmpeg) or ``.gif``; returns the path.

    Frame sizes are padded to even numbers for mp4 (the H.264 encoder needs them).
    """
    path = Path(path)
    if len(frames) == 0:
        raise ValueError(f"no frames to write to {path}")
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"video path must end in .mp4 or .gif, got {path.name!r}")
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = [np.asarray(f, dtype=np.uint8) for f in frames]
    if any(a.ndim != 3 or a.shape[2] != 3 or a.shape != arrays[0].shape for a in arrays):
        raise ValueError(f"frames must all be (H, W, 3) uint8 of one size, got first {arrays[0].shape}")
    if suffix == ".mp4":
        h, w = arrays[0].shape[:2]
        ph, pw = h % 2, w % 2
        if ph or pw:
            arrays = [np.pad(a, ((0, ph), (0, pw), (0, 0)), mode="edge") for a in arrays]
        with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=1,
                                ffmpeg_log_level="error") as writer:
            for a in arrays:
                writer.append_data(a)
    else:
        imageio.mimsave(path, arrays, duration=1000.0 / fps, loop=0)
    return path


def plot_trajectory(layout: Layout, cell_size: float, xy_list: Sequence[Sequence[float]] | np.ndarray,
                    path: str | Path, subgoals: Sequence[Sequence[float]] | np.ndarray | None = None,
                    title: str | None = None, goal: Sequence[float] | None = None,
                    dpi: int = 120) -> Path:
    """Draw the maze (walls, start, goal), the body's path and optional subgoals; save as PNG.

    ``xy_list``: world positions ``(T, 2)`` in metres; ``subgoals``: absolute world positions
    ``(K, 2)`` (numbered in order); ``goal`` overrides the layout's goal cell centre (e.g. a random
    arena goal). Returns the path written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    xy = np.asarray(xy_list, dtype=np.float64).reshape(-1, 2)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    hx, hy = layout.extent(cell_size)
    fig, ax = plt.subplots(figsize=(5.5, 5.5 * hy / hx if hx else 5.5))
    try:
        ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, color="#eef0f2", zorder=0))
        for i, row in enumerate(layout.rows):
            for j, c in enumerate(row):
                if c == "#":
                    cx, cy = layout.cell_center(i, j, cell_size)
                    ax.add_patch(Rectangle((cx - cell_size / 2, cy - cell_size / 2), cell_size, cell_size,
                                           color="#3a3f4b", zorder=1))
        sx, sy = layout.cell_center(*layout.start, cell_size)
        gx, gy = goal if goal is not None else layout.cell_center(*layout.goal, cell_size)
        ax.add_patch(Rectangle((gx - 1, gy - 1), 2, 2, color="#e04040", alpha=0.35, zorder=2,
                               label="goal (±1 m)"))
        ax.plot([sx], [sy], marker="o", ms=10, color="#2a9d4b", zorder=4, label="start", ls="none")
        ax.plot([gx], [gy], marker="*", ms=14, color="#c0392b", zorder=4, ls="none")
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], color="#1f6fd1", lw=1.6, zorder=3, label="path")
            ax.plot(xy[-1, 0], xy[-1, 1], marker="s", ms=6, color="#1f6fd1", zorder=4, ls="none")
        if subgoals is not None and len(subgoals):
            sg = np.asarray(subgoals, dtype=np.float64).reshape(-1, 2)
            ax.plot(sg[:, 0], sg[:, 1], marker="x", ms=8, mew=2, color="#f39c12", ls="none", zorder=5,
                    label="subgoals")
            for k, (x, y) in enumerate(sg):
                ax.annotate(str(k + 1), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7,
                            color="#b36b00", zorder=6)
        ax.set_xlim(-hx, hx)
        ax.set_ylim(-hy, hy)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(title if title is not None else (layout.name or "maze"))
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def episode_frames(env: Any, actions: Sequence[np.ndarray] | None = None, steps: int = 50,
                   seed: int | None = None) -> list[np.ndarray]:
    """Reset ``env`` (``render_mode="rgb_array"``) and collect one frame per step.

    ``actions`` are applied in order (else ``steps`` random actions from the env's action space);
    stops early on ``terminated``/``truncated``. A small helper for the CLI and tests.
    """
    env.reset(seed=seed)
    if seed is not None:
        env.action_space.seed(seed)
    frames = [env.render()]
    seq = actions if actions is not None else [env.action_space.sample() for _ in range(steps)]
    for a in seq:
        _, _, terminated, truncated, _ = env.step(a)
        frames.append(env.render())
        if terminated or truncated:
            break
    return frames
