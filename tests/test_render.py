"""Rendering: top-down frames (real EGL rendering), videos and trajectory pictures on disk."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest

from hide.agents.maze import Layout, validate
from hide.agents.maze_env import MazeEnv
from hide.agents.render import episode_frames, plot_trajectory, save_video

COMPLEX = validate(Layout(("######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"), "complex"))


@pytest.fixture(scope="module")
def ball_env():
    env = MazeEnv("ball", COMPLEX, render_mode="rgb_array", render_size=(96, 120))
    yield env
    env.close()


def test_frames_shape_and_content(ball_env: MazeEnv) -> None:
    ball_env.reset(seed=0)
    frame = ball_env.render()
    assert frame.shape == (96, 120, 3) and frame.dtype == np.uint8
    assert frame.std() > 20  # walls vs floor, not a blank image
    # The camera is top-down, north up: the start cell (row 1, col 1) is in the upper-left quarter,
    # so moving the ball from there to the south-east corridor changes that quarter.
    before = frame[:48, :60].astype(int)
    ball_env.teleport((6.0, -6.0))
    after = ball_env.render()
    assert np.abs(after[:48, :60].astype(int) - before).sum() > 0
    assert np.abs(after[48:, 60:].astype(int) - frame[48:, 60:].astype(int)).sum() > 0


def test_wall_pixels_are_dark() -> None:
    env = MazeEnv("ant", COMPLEX, render_mode="rgb_array", render_size=(120, 120))
    env.reset(seed=0)
    frame = env.render().astype(float).mean(axis=2)
    env.close()
    # 120 px over 24 m × 1.02: pixel ≈ 0.204 m. Cell (2, 3) (a wall) vs cell (3, 1) (free floor).
    def cell_mean(r: int, c: int) -> float:
        x, y = COMPLEX.cell_center(r, c, 4.0)
        col, row = int(60 + x / 0.204), int(60 - y / 0.204)
        return float(frame[row - 3:row + 3, col - 3:col + 3].mean())
    assert cell_mean(2, 3) < 0.5 * cell_mean(3, 1)


def test_render_without_mode_returns_none() -> None:
    env = MazeEnv("ball", COMPLEX)
    env.reset(seed=0)
    assert env.render() is None


def test_save_video_mp4_and_gif(ball_env: MazeEnv, tmp_path) -> None:
    frames = episode_frames(ball_env, steps=12, seed=1)
    assert len(frames) == 13
    mp4 = save_video(frames, tmp_path / "ep.mp4", fps=10)
    assert mp4.stat().st_size > 1000
    back = imageio.mimread(mp4, memtest=False)
    assert len(back) == 13 and back[0].shape[:2] == (96, 120)
    gif = save_video(frames, tmp_path / "ep.gif")
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    with pytest.raises(ValueError, match="must end in .mp4 or .gif"):
        save_video(frames, tmp_path / "ep.avi")
    with pytest.raises(ValueError, match="no frames"):
        save_video([], tmp_path / "none.mp4")


def test_save_video_pads_odd_sizes(tmp_path) -> None:
    frames = [np.full((33, 47, 3), v, np.uint8) for v in (0, 128, 255)]
    path = save_video(frames, tmp_path / "odd.mp4")
    assert imageio.mimread(path)[0].shape[:2] == (34, 48)


def test_plot_trajectory_png(tmp_path) -> None:
    xy = np.array([[-6, 6], [-6, -6], [6, -6], [6, 6], [2, 6]], float)
    path = plot_trajectory(COMPLEX, 4.0, xy, tmp_path / "traj.png", subgoals=[[-6, -2], [2, -6]], title="t")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    img = imageio.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img[..., :3].std() > 30


def test_hide_video_records_a_chosen_outcome(tmp_path) -> None:
    """``hide video`` finds an episode with the asked-for outcome and writes it (plus a JSON note)."""
    import json

    from typer.testing import CliRunner

    from hide.cli import app

    out = tmp_path / "ep.gif"
    result = CliRunner().invoke(app, ["video", "agent/ball-ball", "--mazes", "agents/data/complex.maze", "--out",
                                      str(out), "--find", "failure", "--max-steps", "5", "--size", "96"])
    assert result.exit_code == 0, result.output
    info = json.loads(out.with_suffix(".json").read_text())
    assert info["success"] is False and info["steps"] == 5 and info["frames"] == 6   # reset + 5 steps
    assert out.stat().st_size > 1000
    result = CliRunner().invoke(app, ["video", "agent/ball-ball", "--mazes", "agents/data/complex.maze", "--out",
                                      str(out), "--find", "success", "--max-steps", "5", "--tries", "2"])
    assert result.exit_code == 1 and "no success" in result.output
