"""The robosuite arm push task (real robosuite + MuJoCo): build, observation split, obstacles, pushing,
seeding, layout switches, failure signals, gymnasium registration. Select with ``-k arm``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from hide.agents.arm import register_arm_envs
from hide.agents.arm.push_env import ARM_OBSERVATION_SLICES, CUBE_HALF_SIZE, TABLE_HEIGHT, ArmPushEnv
from hide.agents.arm.scripted import ScriptedPusher
from hide.agents.arm.table import CELL_SIZE, empty_table_layout, load_random_set, obstacle_centers
from hide.agents.maze import Layout

# A wall of three obstacles at column 5 (x = +0.05 m) between the start (row 4, column 2: x = −0.10)
# and the goal (row 4, column 7: x = +0.15).
WALL = Layout((".........", ".........", ".........", ".....#...", "..S..#.G.",
               ".....#...", ".........", ".........", "........."), "wall")
EMPTY = empty_table_layout()


@pytest.fixture(scope="module")
def env() -> ArmPushEnv:
    e = ArmPushEnv([EMPTY, WALL], max_steps=200, seed=0)
    yield e
    e.close()


def test_arm_builds_and_steps(env: ArmPushEnv) -> None:
    obs, info = env.reset(seed=1, options={"layout": EMPTY})
    spec = env.body_spec
    assert spec.name == "arm" and spec.action_dim == 3 and (spec.action_low, spec.action_high) == (-1.0, 1.0)
    assert spec.obs_dim == 40 == obs["observation"].shape[0]
    assert spec.frame_skip == 10 and spec.timestep == pytest.approx(0.005)
    assert spec.control_period == pytest.approx(spec.timestep * spec.frame_skip)
    assert env.cell_size == CELL_SIZE and env.unwrapped.layout is EMPTY
    assert env.observation_space.contains(obs)
    assert set(info) >= {"is_success", "cube_off_table", "cube_off_grid", "cube_tilted",
                         "arm_hits_obstacle", "ee_stuck"}
    np.testing.assert_allclose(obs["achieved_goal"], EMPTY.cell_center(*EMPTY.start, CELL_SIZE))
    np.testing.assert_allclose(obs["desired_goal"], EMPTY.cell_center(*EMPTY.goal, CELL_SIZE))
    eef0 = env.eef_pos
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, -1.0]))
    assert np.all(np.isfinite(obs["observation"])) and reward == -1.0 and not terminated and not truncated
    assert env.eef_pos[2] < eef0[2] - 0.03  # the OSC target moved down, the arm followed
    s = ARM_OBSERVATION_SLICES
    assert obs["observation"][s["eef_vel"]][2] < 0  # ... and the observation says so


def test_arm_observation_has_no_cube_world_xy(env: ArmPushEnv) -> None:
    # Same seed → same arm state; only the cube's start differs. The cube's world xy may enter the
    # observation only through "cube − end effector".
    a, b = np.array([-0.1, 0.05]), np.array([0.1, -0.1])
    obs_a, _ = env.reset(seed=3, options={"layout": EMPTY, "start": a})
    obs_b, _ = env.reset(seed=3, options={"layout": EMPTY, "start": b})
    s = ARM_OBSERVATION_SLICES["cube_rel_pos"]
    diff = obs_a["observation"] - obs_b["observation"]
    np.testing.assert_allclose(diff[s][0:2], a - b, atol=1e-9)
    diff[s] = 0.0
    np.testing.assert_array_equal(diff, 0.0)
    np.testing.assert_allclose(obs_a["achieved_goal"], a)
    np.testing.assert_allclose(obs_b["achieved_goal"], b)


def test_arm_obstacles_are_where_the_layout_says(env: ArmPushEnv) -> None:
    env.reset(seed=0, options={"layout": WALL})
    expected = obstacle_centers(WALL)
    np.testing.assert_allclose(env.obstacle_xy(), expected)
    # What MuJoCo collides with: the obstacle geoms' world positions after the reset's forward pass.
    geoms = env.data.geom_xpos[env._obstacle_geoms]
    on_table = geoms[geoms[:, 2] > 0]
    assert len(on_table) >= len(expected)
    assert {tuple(np.round(p[0:2], 6)) for p in on_table} == {tuple(np.round(p, 6)) for p in expected}
    assert np.all(np.abs(on_table[:, 2] - (TABLE_HEIGHT + 0.015)) < 1e-9)


def test_arm_scripted_push_moves_cube_toward_plus_x(env: ArmPushEnv) -> None:
    obs, _ = env.reset(seed=0, options={"layout": EMPTY, "start": (-0.05, 0.0), "goal": (0.10, 0.0)})
    policy = ScriptedPusher()
    x0 = obs["achieved_goal"][0]
    steps = 0
    while steps < 120:
        obs, _, terminated, _, info = env.step(policy.act(env))
        steps += 1
        if terminated:
            break
    assert info["is_success"] and not info["cube_off_table"] and not info["cube_tilted"]
    assert obs["achieved_goal"][0] > x0 + 0.12
    assert abs(obs["achieved_goal"][1]) < 0.01
    assert steps < 100


def test_arm_obstacles_block_the_cube(env: ArmPushEnv) -> None:
    obs, _ = env.reset(seed=0, options={"layout": WALL})
    # pushes straight at the goal, through the wall; gently: a full-speed push can wedge the 5 cm cube up
    # onto the 3 cm box (real MuJoCo contact, and one of the ways an obstacle-blind pusher fails)
    policy = ScriptedPusher(push_speed=0.5)
    hits = False
    for _ in range(90):
        obs, _, terminated, _, info = env.step(policy.act(env))
        hits |= info["arm_hits_obstacle"]
        assert not terminated
    x = obs["achieved_goal"][0]
    wall_west_face = 0.05 - CELL_SIZE / 2
    assert -0.06 < x <= wall_west_face - CUBE_HALF_SIZE + 0.003  # moved, then stopped at the wall


def test_arm_reset_with_seed_reproduces(env: ArmPushEnv) -> None:
    actions = np.random.default_rng(0).uniform(-1, 1, size=(15, 3))

    def rollout(seed: int) -> np.ndarray:
        obs, _ = env.reset(seed=seed, options={"layout": EMPTY})
        out = [obs["observation"]]
        for a in actions:
            out.append(env.step(a)[0]["observation"])
        return np.array(out)

    first, again, other = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first[0], other[0])  # a different seed draws different joint noise


def test_arm_layout_switch_and_pool_growth() -> None:
    env = ArmPushEnv(WALL, seed=0, max_steps=50)
    try:
        assert len(env.obstacle_xy()) == 3
        env.reset(seed=0, options={"layout": EMPTY})
        assert env.layout is EMPTY and len(env.obstacle_xy()) == 0
        busy = max(load_random_set("complex")[:50], key=lambda lay: len(lay.find("#")))
        assert len(busy.find("#")) > 3
        obs, _ = env.reset(seed=0, options={"layout": busy})  # more obstacles than the pool: rebuild
        np.testing.assert_allclose(env.obstacle_xy(), obstacle_centers(busy))
        np.testing.assert_allclose(obs["achieved_goal"], busy.cell_center(*busy.start, CELL_SIZE))
        np.testing.assert_allclose(obs["desired_goal"], busy.cell_center(*busy.goal, CELL_SIZE))
        env.step(np.zeros(3))
        env.reset(seed=0, options={"layout": WALL})
        np.testing.assert_allclose(env.obstacle_xy(), obstacle_centers(WALL))
        with pytest.raises(TypeError, match="Layout"):
            env.reset(options={"layout": "not a layout"})
    finally:
        env.close()


def test_arm_failure_signals(env: ArmPushEnv) -> None:
    env.reset(seed=0, options={"layout": EMPTY})
    info = {}
    for _ in range(30):  # press down into the table: the target keeps moving, the arm cannot
        *_, info = env.step(np.array([0.0, 0.0, -1.0]))
    assert info["ee_stuck"] and not info["cube_off_table"]

    env.reset(seed=0, options={"layout": WALL})
    hit = False
    top = np.array([0.05, 0.05, 0.0])  # the middle obstacle's top face is 3 cm above the table
    for k in range(40):  # hover above the obstacle, then press the fingers onto it
        target = top + np.array([0.0, 0.0, 0.08 if k < 20 else 0.0])
        *_, info = env.step(np.clip((target - env.eef_pos) / 0.05, -1, 1))
        hit |= info["arm_hits_obstacle"]
    assert hit and env.eef_pos[2] > 0.025  # resting on the obstacle, not through it

    env.reset(seed=0, options={"layout": EMPTY, "start": (0.40, 0.0)})  # past the table edge (0.35)
    terminated = False
    for _ in range(10):
        _, _, terminated, _, info = env.step(np.zeros(3))
    assert terminated and info["cube_off_table"] and info["cube_off_grid"] and not info["is_success"]
    assert env.data.qpos[env._cube_qadr + 2] < TABLE_HEIGHT  # it really fell


def test_arm_random_start_goal_on_the_empty_table(env: ArmPushEnv) -> None:
    env.random_start_goal = True
    try:
        starts, goals = [], []
        for seed in range(8):
            obs, _ = env.reset(seed=seed, options={"layout": EMPTY})
            starts.append(obs["achieved_goal"])
            goals.append(obs["desired_goal"])
        starts, goals = np.array(starts), np.array(goals)
        assert np.all(np.abs(starts) <= 2 * CELL_SIZE + 1e-9)  # centre 5 × 5 cells (margin 2)
        assert np.all(np.abs(goals) <= 2.4 * CELL_SIZE + 1e-9)
        assert np.all(np.max(np.abs(starts - goals), axis=1) > 0.6 * CELL_SIZE)  # different cells
        assert len({tuple(s) for s in starts}) > 3
    finally:
        env.random_start_goal = False


def test_arm_gymnasium_registration_and_render() -> None:
    register_arm_envs()
    register_arm_envs()  # idempotent
    from gymnasium.envs.registration import registry

    assert {"hide/ArmPushTable-v0", "hide/ArmPush-simple-random-v0", "hide/ArmPush-complex-random-v0"} <= set(registry)
    env = gym.make("hide/ArmPushTable-v0", max_steps=3, render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=0)
        assert env.unwrapped.random_start_goal
        truncated = False
        for _ in range(3):
            obs, _, _, truncated, _ = env.step(env.action_space.sample())
        assert truncated
        frame = env.render()
        assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.std() > 5
    finally:
        env.close()


def test_arm_scripted_pusher_needs_only_the_controllers_inputs(env: ArmPushEnv) -> None:
    """The demonstrator decides from what the learned controller sees: its observation and the subgoal."""
    obs, _ = env.reset(seed=3, options={"layout": EMPTY, "start": (0.0, 0.05), "goal": (-0.1, -0.05)})
    policy = ScriptedPusher()
    rows = []
    for _ in range(40):
        from_env = policy.act(env)
        from_obs = policy.act_observation(obs["observation"].astype(np.float32),
                                          obs["desired_goal"] - obs["achieved_goal"])
        np.testing.assert_allclose(from_env, from_obs, atol=1e-4)
        rows.append((obs["observation"].astype(np.float32), obs["desired_goal"] - obs["achieved_goal"], from_obs))
        obs, *_ = env.step(from_env)
    # the batched front end (labels for cloning) gives each row's action
    observations, to_targets, actions = (np.stack(column) for column in zip(*rows, strict=True))
    np.testing.assert_allclose(policy.act_observations(observations, to_targets), actions, atol=1e-12)
