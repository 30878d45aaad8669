"""Goal-env conventions of the bodies: vectorised reward/termination, TimeLimit registration, check_env,
exact seeding across episodes, and Stable-Baselines3's HerReplayBuffer on the ball."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hide.agents
from hide.agents.maze import Layout, validate
from hide.agents.maze_env import MazeEnv

ROOM = validate(Layout(("######", "#S...#", "#....#", "#...G#", "######"), "room"))


@pytest.mark.parametrize("body", ["ball", "ant"])
def test_compute_reward_and_terminated_match_step(body: str) -> None:
    env = MazeEnv(body, ROOM, max_steps=60)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    achieved, desired, rewards, terminated = [], [], [], []
    for k in range(40):
        if k == 20:  # put the goal under the body for a few steps: both outcomes occur
            env.set_goal(env.xy + np.array([0.5, -0.5]))
        obs, reward, term, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
        terminated.append(term)
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
        assert env.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info) is term
        if term:
            break
    a, d = np.array(achieved), np.array(desired)
    assert np.array_equal(env.compute_reward(a, d, [{}] * len(a)), np.array(rewards))
    assert np.array_equal(env.compute_terminated(a, d, None), np.array(terminated))
    assert set(rewards) == {-1.0, 0.0}
    batch = np.stack([a, a])  # any leading shape
    assert env.compute_reward(batch, batch[:, ::-1], None).shape == (2, len(a))
    assert env.compute_truncated(a, d, None).shape == (len(a),) and not env.compute_truncated(a, d, None).any()
    assert env.compute_truncated(a[0], d[0], {}) is False


def test_registered_ids_have_a_time_limit() -> None:
    spec = gym.spec("hide/BallMaze-simple-v0")
    assert spec.max_episode_steps == hide.agents.EPISODE_STEPS == 1000
    env = gym.make("hide/BallArena-v0", max_episode_steps=7)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, np.float32))[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]
    assert env.unwrapped.max_steps is None  # the TimeLimit truncates, not the env
    long_env = gym.make("hide/BallArena-v0", max_episode_steps=1500)
    long_env.reset(seed=0)
    assert not any(long_env.step(np.zeros(2, np.float32))[3] for _ in range(1200))  # past the old 1000
    assert gym.make("hide/BallArena-v0", max_steps=5).unwrapped.max_steps == 5


# Bounds of positions and velocities are infinite on purpose (layouts change per episode); gymnasium
# warns about any infinite Box bound. Every other warning is a failure.
_INFINITE_BOUNDS = ("observation space minimum value is -infinity", "observation space maximum value is infinity")


@pytest.mark.parametrize("env_id", ["hide/BallMaze-complex-v0", "hide/AntMaze-simple-v0", "hide/AntArena-v0"])
def test_check_env_without_warnings_that_matter(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    others = [str(w.message) for w in caught if not any(s in str(w.message) for s in _INFINITE_BOUNDS)]
    assert others == []
    env.close()


def test_ant_episode_is_fixed_by_its_seed_whatever_ran_before() -> None:
    """The ant's solver warm start used to carry over between episodes (check_env's 'not equal although
    similar'): now a seed gives bit-identical steps after any previous episode."""
    env = MazeEnv("ant", ROOM, max_steps=100)
    actions = np.random.default_rng(1).uniform(-1, 1, (15, 8)).astype(np.float32)

    def run() -> np.ndarray:
        env.reset(seed=11)
        return np.stack([env.step(a)[0]["observation"] for a in actions])

    first = run()
    env.reset(seed=5)
    for a in actions[::-1]:  # a different episode in between
        env.step(a)
    assert np.array_equal(run(), first)


def test_sb3_her_replay_buffer_trains_on_the_ball() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

    env = gym.make("hide/BallArena-v0", max_episode_steps=25)
    model = sb3.SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                    learning_starts=60, batch_size=32, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [32, 32]})
    model.learn(total_timesteps=120)
    buffer = model.replay_buffer
    assert buffer.size() >= 100
    samples = buffer.sample(64)
    # Relabelled rewards come from env.compute_reward: 0 exactly where the stored goals say "reached".
    reached = np.max(np.abs(samples.next_observations["achieved_goal"].numpy()
                            - samples.observations["desired_goal"].numpy()), axis=-1) <= 1.0
    assert np.array_equal(samples.rewards.numpy().ravel(), reached.astype(np.float64) - 1.0)
    assert reached.any()  # the "future" strategy yields reached goals
