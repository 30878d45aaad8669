"""MazeEnv: observation split, reward/termination, walls, seeding, layout switching, gymnasium ids."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hide.agents import SUITES, VARIANTS
from hide.agents.maze import Layout, validate
from hide.agents.maze_env import MazeEnv, arena_layout

COMPLEX = validate(Layout(("######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"), "complex"))
SIMPLE = validate(Layout(("#####", "#G..#", "###.#", "#S..#", "#####"), "simple"))


@pytest.fixture(params=["ball", "ant"])
def env(request: pytest.FixtureRequest):
    e = MazeEnv(body=request.param, layouts=COMPLEX, max_steps=50)
    yield e
    e.close()


def test_reset_observation_layout(env: MazeEnv) -> None:
    obs, info = env.reset(seed=0)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    assert obs["observation"].shape == (env.body_spec.obs_dim,) and obs["observation"].dtype == np.float64
    assert np.allclose(obs["achieved_goal"], COMPLEX.cell_center(*COMPLEX.start, 4.0))
    assert np.allclose(obs["desired_goal"], COMPLEX.cell_center(*COMPLEX.goal, 4.0))
    assert info["is_success"] is False
    assert env.observation_space.contains(obs)
    assert env.unwrapped.layout == COMPLEX and env.cell_size == 4.0
    assert env.occupancy(4).shape == (24, 24) and env.occupancy(4)[4:8, 4:8].min() == 1.0
    assert env.grid_frame(4).metres_per_pixel == 1.0


def test_observation_has_no_world_position(env: MazeEnv) -> None:
    """Proprioception is identical wherever the body stands: xy reaches the planner only."""
    env.reset(seed=1)
    a = env.teleport((-6.0, -6.0))
    b = env.teleport((6.0, 2.0))
    assert np.array_equal(a["observation"], b["observation"])
    assert not np.allclose(a["achieved_goal"], b["achieved_goal"])
    assert np.allclose(b["achieved_goal"], (6.0, 2.0))


def test_success_reward_and_termination(env: MazeEnv) -> None:
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert (reward, terminated, info["is_success"]) == (-1.0, False, False)
    env.teleport(env.goal + np.array([0.6, -0.6]))  # inside the 1 m L∞ box, off-centre
    _, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert (reward, terminated, truncated, info["is_success"]) == (0.0, True, False, True)


def test_success_box_is_linf_one_metre() -> None:
    env = MazeEnv("ball", SIMPLE)
    env.reset(seed=0)
    env.set_goal((0.0, -4.0))  # centre of the free cell (3, 2)
    for (dx, dy), inside in [((0.9, 0.9), True), ((-0.95, 0.3), True), ((1.2, 0.0), False),
                             ((0.0, -1.2), False)]:
        env.teleport((dx, -4.0 + dy))
        assert env.step(np.zeros(2, np.float32))[4]["is_success"] is inside, (dx, dy)


def test_truncation_at_max_steps(env: MazeEnv) -> None:
    env.reset(seed=0)
    flags = [env.step(np.zeros(env.action_space.shape, np.float32))[3] for _ in range(50)]
    assert flags == [False] * 49 + [True]


def test_set_goal_moves_desired_goal_and_marker(env: MazeEnv) -> None:
    env.reset(seed=0)
    env.set_goal((2.5, -3.0))
    obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
    assert np.allclose(obs["desired_goal"], (2.5, -3.0))
    assert np.allclose(env.data.site("goal").xpos[:2], (2.5, -3.0))
    with pytest.raises(ValueError, match="two finite numbers"):
        env.set_goal((np.nan, 1.0))


def _trajectory(env: MazeEnv, seed: int, n: int = 30) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = [np.concatenate([obs["observation"], obs["achieved_goal"]])]
    for _ in range(n):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        rows.append(np.concatenate([obs["observation"], obs["achieved_goal"]]))
    return np.array(rows)


@pytest.mark.parametrize("body", ["ball", "ant"])
def test_same_seed_same_trajectory(body: str) -> None:
    a = _trajectory(MazeEnv(body, COMPLEX), seed=7)
    b = _trajectory(MazeEnv(body, COMPLEX), seed=7)
    c = _trajectory(MazeEnv(body, COMPLEX), seed=8)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_ball_cannot_cross_walls() -> None:
    """Full thrust into walls: the ball's centre never passes a wall face (nor penetrates > 0.2 m)."""
    env = MazeEnv("ball", COMPLEX, max_steps=10_000)
    env.reset(seed=0)  # start cell (1, 1), centre (-6, 6): wall to the east (face x = -4), north (y = 8)
    xs, ys = [], []
    for _ in range(60):
        obs, *_ = env.step(np.array([1.0, 1.0], np.float32))
        xs.append(obs["achieved_goal"][0])
        ys.append(obs["achieved_goal"][1])
    assert max(xs) <= -4.0 - 0.5 + 0.2 and max(ys) <= 8.0 - 0.5 + 0.2
    assert max(xs) > -4.0 - 0.5 - 0.05  # it did reach the wall
    # At top speed across an 8-cell arena (≈ 35 m/s at impact) the walls still hold.
    arena = MazeEnv("ball", arena_layout(10), max_steps=10_000)
    arena.reset(seed=0, options={"start": (-14.0, 0.0)})
    xs = [arena.step(np.array([1.0, 0.0], np.float32))[0]["achieved_goal"][0] for _ in range(150)]
    assert max(np.abs(arena.data.qvel[:2])) < 50
    assert 16.0 - 0.5 - 0.05 < max(xs) <= 16.0 - 0.5 + 0.2


def test_ant_cannot_cross_walls() -> None:
    """The ant thrown at a wall at 4 m/s under random actions stays on its side of the face."""
    env = MazeEnv("ant", COMPLEX, max_steps=10_000)
    env.reset(seed=0)
    env.teleport((-5.0, 6.0))  # 1 m west of the wall face x = -4
    env.data.qvel[0] = 4.0
    rng = np.random.default_rng(0)
    xs = []
    for _ in range(60):
        obs, *_ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
        xs.append(obs["achieved_goal"][0])
    assert max(xs) < -4.0 - 0.25 + 0.05  # torso sphere r = 0.25 stays outside the wall
    assert max(xs) > -4.9  # and it did get pushed toward it


def test_ant_reports_flip_without_terminating() -> None:
    env = MazeEnv("ant", COMPLEX)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(8, np.float32))
    assert info["flipped"] is False
    env.data.qpos[2] = 1.0
    env.data.qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # 180° about x: upside down
    env.teleport(env.xy)
    _, _, terminated, truncated, info = env.step(np.zeros(8, np.float32))
    assert info["flipped"] is True and not terminated and not truncated


def test_layout_switching_and_model_cache() -> None:
    env = MazeEnv("ball", [COMPLEX, SIMPLE])
    env.reset(seed=0, options={"layout": SIMPLE})
    assert env.layout == SIMPLE and env.occupancy(1).shape == (5, 5)
    model_simple = env.model
    assert np.allclose(env.xy, SIMPLE.cell_center(*SIMPLE.start, 4.0))
    env.reset(options={"layout": COMPLEX})
    assert env.layout == COMPLEX and env.model is not model_simple
    env.reset(options={"layout": SIMPLE})
    assert env.model is model_simple  # cached, not recompiled
    seen = {env.reset(seed=s)[0]["desired_goal"].tobytes() for s in range(12)}
    assert len(seen) == 2  # both layouts get drawn
    with pytest.raises(TypeError, match="must be a hide.agents.maze.Layout"):
        env.reset(options={"layout": ["#####"]})


def test_arena_random_start_and_goal() -> None:
    env = gym.make("hide/BallArena-v0")
    goals, starts = [], []
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        goals.append(obs["desired_goal"])
        starts.append(obs["achieved_goal"])
        layout = env.unwrapped.layout
        r, c = layout.world_to_cell(*obs["desired_goal"], 4.0)
        assert layout.is_free(r, c)
        assert layout.world_to_cell(*obs["achieved_goal"], 4.0) != (r, c)
    assert len({g.tobytes() for g in goals}) == 10 and len({s.tobytes() for s in starts}) > 3
    assert env.unwrapped.layout.n_rows == 10 and "#" not in "".join(r[1:-1] for r in env.unwrapped.layout.rows[1:-1])


def test_constructor_errors() -> None:
    with pytest.raises(ValueError, match="unknown body 'snake'"):
        MazeEnv("snake", COMPLEX)
    with pytest.raises(ValueError, match="needs a layout"):
        MazeEnv("ball", None)
    with pytest.raises(ValueError, match="cell_size must be > 0"):
        MazeEnv("ball", COMPLEX, cell_size=0)
    with pytest.raises(ValueError, match="render_mode 'human'"):
        MazeEnv("ball", COMPLEX, render_mode="human")


ALL_IDS = ([f"hide/{b}Maze-{s}-{v}-v0" for b in ("Ball", "Ant") for s in SUITES for v in VARIANTS]
           + [f"hide/{b}Maze-{s}-v0" for b in ("Ball", "Ant") for s in SUITES]
           + ["hide/BallArena-v0", "hide/AntArena-v0"])


def test_gymnasium_ids_make() -> None:
    from hide.agents.layouts import get_layout

    for env_id in ALL_IDS:
        env = gym.make(env_id, max_steps=20)
        obs, _ = env.reset(seed=0)
        body = "ant" if "/Ant" in env_id else "ball"
        assert env.unwrapped.body_spec.name == body
        assert obs["observation"].shape == ((27,) if body == "ant" else (4,))
        parts = env_id.split("/")[1].split("-")
        if "Maze" in parts[0]:
            variant = parts[2] if len(parts) == 4 else "training"
            assert env.unwrapped.layout == get_layout(parts[1], variant)
        env.step(env.action_space.sample())
        env.close()


@pytest.mark.parametrize("env_id", ["hide/BallMaze-complex-v0", "hide/AntMaze-simple-rotated-v0"])
def test_gymnasium_env_checker(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array", render_size=(64, 64))
    check_env(env.unwrapped)  # includes the seeding/determinism and render checks
    env.close()
