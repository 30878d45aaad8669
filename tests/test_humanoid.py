"""The humanoid body: parity with gymnasium's Humanoid-v5, the observation split, falls, the footprint."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import hide.agents  # noqa: F401  (registers the hide/* ids)
from hide.agents.bodies import get_body
from hide.agents.bodies.humanoid import FALL_HEIGHT, FOOTPRINT_RADIUS, JOINT_NAMES
from hide.agents.eval_sets import get_set
from hide.agents.layouts import get_layout
from hide.agents.maze_env import MazeEnv, arena_layout


@pytest.fixture(scope="module")
def env() -> MazeEnv:
    return MazeEnv("humanoid", arena_layout(), max_steps=None)


@pytest.fixture(scope="module")
def gym_model() -> mujoco.MjModel:
    return gym.make("Humanoid-v5").unwrapped.model


def _joint(model: mujoco.MjModel, name: str) -> tuple[np.ndarray, np.ndarray]:
    j = model.joint(name)
    return np.asarray(j.range, dtype=float), np.asarray(model.jnt_axis[j.id], dtype=float)


def test_masses_gears_and_joint_ranges_match_gymnasium(env: MazeEnv, gym_model: mujoco.MjModel) -> None:
    ours = env.model
    assert (ours.nq, ours.nv, ours.nu) == (24, 23, 17) == (gym_model.nq, gym_model.nv, gym_model.nu)
    torso, gym_torso = ours.body("torso").id, gym_model.body("torso").id
    assert ours.body_subtreemass[torso] == pytest.approx(gym_model.body_subtreemass[gym_torso], rel=1e-9)
    for k in range(17):  # same motor order, same joints, same gears and control range
        name = mujoco.mj_id2name(ours, mujoco.mjtObj.mjOBJ_ACTUATOR, k)
        assert name == mujoco.mj_id2name(gym_model, mujoco.mjtObj.mjOBJ_ACTUATOR, k)
        assert ours.actuator_gear[k, 0] == gym_model.actuator_gear[k, 0]
        np.testing.assert_allclose(ours.actuator_ctrlrange[k], gym_model.actuator_ctrlrange[k])
    for name in JOINT_NAMES:
        (lo, hi), axis = _joint(ours, name)
        (glo, ghi), gaxis = _joint(gym_model, name)
        # One hinge written two ways: the same axis and range, or both negated (gymnasium's left side).
        same = np.allclose(axis, gaxis, atol=1e-6) and np.allclose((lo, hi), (glo, ghi))
        flipped = np.allclose(axis, -gaxis, atol=1e-6) and np.allclose((lo, hi), (-ghi, -glo))
        assert same or flipped, name


def test_observation_is_proprioception_only(env: MazeEnv) -> None:
    obs, _ = env.reset(seed=0, options={"start": (0.0, 0.0)})
    moved, _ = env.reset(seed=0, options={"start": (8.0, -4.0)})
    assert obs["observation"].shape == (45,)
    np.testing.assert_array_equal(obs["observation"], moved["observation"])
    np.testing.assert_allclose(moved["achieved_goal"], (8.0, -4.0), atol=0.02)


def test_a_fall_is_reported_as_a_flip_and_does_not_end_the_episode(env: MazeEnv) -> None:
    env.reset(seed=1)
    flags = []
    for _ in range(120):  # 1.8 s without torque: the humanoid collapses
        _, _, terminated, truncated, info = env.step(np.zeros(17, dtype=np.float32))
        flags.append(info["flipped"])
        assert not (terminated or truncated)
    assert not flags[0] and flags[-1]
    assert env.data.qpos[2] < FALL_HEIGHT


def test_footprint_covers_the_standing_body(env: MazeEnv) -> None:
    env.reset(seed=0)
    m, d = env.model, env.data
    mujoco.mj_forward(m, d)
    centre = d.xpos[m.body("torso").id, :2]
    reach = 0.0
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0:
            continue
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
            ends = (d.geom_xpos[g] + axis, d.geom_xpos[g] - axis)
        else:
            ends = (d.geom_xpos[g],)
        reach = max(reach, max(np.linalg.norm(e[:2] - centre) for e in ends) + m.geom_size[g][0])
    assert FOOTPRINT_RADIUS - 0.05 <= reach <= FOOTPRINT_RADIUS


def test_gymnasium_ids_and_a_maze_with_walls() -> None:
    env = gym.make("hide/HumanoidMaze-simple-v0")
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (45,)
    assert env.action_space.shape == (17,) and env.action_space.high[0] == pytest.approx(0.4)
    assert env.unwrapped.layout == get_layout("simple", "training")
    env.close()
    assert get_body("humanoid").spec.control_period == pytest.approx(0.015)


def test_simple_random_set_has_less_clutter_than_complex_random() -> None:
    def wall_share(name: str) -> float:
        layouts = get_set(name).layouts("test")
        inner = [row[1:-1] for lay in layouts for row in lay.rows[1:-1]]
        return sum(r.count("#") for r in inner) / sum(len(r) for r in inner)

    assert len(get_set("simple/random").layouts("test")) == 500
    assert len(get_set("simple/random").layouts("validation")) == 200
    assert wall_share("simple/random") < wall_share("complex/random")
