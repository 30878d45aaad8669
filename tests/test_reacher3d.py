"""The 3-DoF reacher: MJCF, configuration-space voxels, tasks and their files, the env, composed agents."""

from __future__ import annotations

import json

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from hide.agents.bodies.reacher3 import GRID_SHAPE, Obstacle, forward_kinematics, reacher_xml
from hide.agents.reacher3d.cspace import CollisionChecker, joint_frame, occupancy_grid
from hide.agents.reacher3d.tasks import TEST_FILE, VALIDATION_FILE, ReacherTask, generate_tasks, load_tasks, save_tasks
from hide.composer import check_compatibility, compose, load_agent
from hide.hierarchy import HierarchicalAgent, evaluate_tasks
from hide.reacher3d_layers import baseline_layers, publish
from hide.registry import Registry

BOX = Obstacle((0.6, 0.0, 0.6), (0.1, 0.1, 0.1))


def test_forward_kinematics_matches_mujoco():
    model = mujoco.MjModel.from_xml_string(reacher_xml([BOX]))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        elbow, tip = forward_kinematics(q)
        np.testing.assert_allclose(data.site("elbow").xpos, elbow, atol=1e-9)
        np.testing.assert_allclose(data.site("tip").xpos, tip, atol=1e-9)


def test_cspace_voxels_are_occupied_exactly_where_mujoco_finds_contacts():
    grid = occupancy_grid([BOX])
    assert grid.shape == GRID_SHAPE and grid.dtype == np.float32 and not grid.flags.writeable
    assert occupancy_grid([BOX]) is grid  # cached per obstacle set
    frame = joint_frame()
    exact = CollisionChecker([BOX], margin=0.0)
    centres = frame.voxel_center(np.argwhere(np.ones(GRID_SHAPE, bool)))
    hits = exact.collides(centres).reshape(GRID_SHAPE)
    assert not (hits & (grid > 0.5)).any()  # every voxel whose centre collides is occupied
    empty = occupancy_grid([])
    assert (grid <= empty).all() and grid.sum() < empty.sum()  # the box only adds occupied voxels
    # the arm held straight out at q = 0 runs through the box: that voxel is occupied
    assert grid[tuple(frame.voxel_index(np.zeros(3)))] == 0.0


def test_tasks_are_seeded_valid_and_round_trip_through_a_file(tmp_path):
    tasks = generate_tasks(6, seed=3)
    assert [t.to_dict() for t in tasks] == [t.to_dict() for t in generate_tasks(6, seed=3)]
    frame = joint_frame()
    for task in tasks:
        grid = occupancy_grid(task.obstacles)
        exact = CollisionChecker(task.obstacles, margin=0.0)
        assert not exact.collides(np.array([task.start, task.target])).any()
        assert grid[tuple(frame.voxel_index(np.array(task.start)))] == 1.0
        assert np.abs(frame.voxel_index(np.array(task.start)) - frame.voxel_index(np.array(task.target))).max() >= 4
        if int(task.name.rsplit("-t", 1)[1]) % 2:  # odd tasks of a set: the straight segment collides
            line = np.array(task.start) + np.linspace(0, 1, 41)[:, None] * (np.array(task.target) - task.start)
            assert exact.collides(line).any()
    path = tmp_path / "t.json"
    save_tasks(path, tasks, {"command": "test"})
    assert [t.to_dict() for t in load_tasks(path)] == [t.to_dict() for t in tasks]
    data = json.loads(path.read_text())
    data["tasks"][0]["start"] = [9.0, 0.0, 0.0]
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="joint ranges"):
        load_tasks(path)


def test_bundled_task_sets_have_500_tasks_from_different_seeds():
    test, validation = load_tasks(TEST_FILE), load_tasks(VALIDATION_FILE)
    assert len(test) == len(validation) == 500
    header = json.loads(TEST_FILE.read_text())["header"]
    assert header["command"].startswith("python -m hide.agents.reacher3d.tasks")
    assert header["seed"] != json.loads(VALIDATION_FILE.read_text())["header"]["seed"]
    assert not {t.to_dict()["start"][0] for t in test} & {t.to_dict()["start"][0] for t in validation}


def test_env_is_a_goal_env_that_ends_on_success_or_collision():
    env = gym.make("hide/Reacher3D-v0")
    base = env.unwrapped
    task = ReacherTask("t", (BOX,), (1.5, 0.3, 0.0), (1.6, 0.3, 0.05))
    obs, info = env.reset(seed=0, options={"task": task})
    assert obs["observation"].shape == (6,) and obs["achieved_goal"].shape == (3,)
    np.testing.assert_allclose(obs["achieved_goal"], task.start)
    assert base.compute_reward(obs["achieved_goal"], obs["desired_goal"]) == -1.0
    occ, frame = base.planning_grid()
    assert occ.shape == GRID_SHAPE and frame == joint_frame()
    pd = baseline_layers()[("controller", "reacher3d-pd")]
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(pd.act(obs["observation"],
                                                                    obs["desired_goal"] - obs["achieved_goal"]))
        if terminated:
            break
    assert info["is_success"] and reward == 0.0 and info["tip_distance"] < 0.15
    # driving the arm into the box at q1 = 0 ends the episode as a collision
    obs, _ = env.reset(seed=0, options={"task": ReacherTask("c", (BOX,), (0.8, 0.0, 0.0), (-0.8, 0.0, 0.0))})
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(np.array([-1.0, 0.0, 0.0]))
        if terminated:
            break
    assert info["collision"] and not info["is_success"]


def test_baselines_compose_with_the_pd_controller_and_a_2d_controller_is_refused(tmp_path):
    from hide.controllers.ddpg import Controller, ControllerConfig
    from hide.layers import export_layer

    reg = Registry(tmp_path / "reg")
    for (kind, name), layer in baseline_layers().items():
        publish(reg, kind, name, layer)
    result = compose(reg, "planner/shortest-path-3d", "controller/reacher3d-pd", name="sp3d-pd")
    assert result.ok, [m.to_dict() for m in result.mismatches]
    ball = Controller(ControllerConfig(obs_dim=4, action_dim=2, observation=(("rot", 1), ("vx", 1), ("vy", 1),
                                                                             ("omega", 1))))
    reg.publish("controller", "ball", *export_layer(ball, name="ball"))
    refused = compose(reg, "planner/reacher3d-init", "controller/ball")
    assert not refused.ok
    mismatch = refused.mismatches[0]
    assert mismatch.field == "grid.rank" and (mismatch.planner_value, mismatch.controller_value) == (3, 2)
    assert "3-D planner" in mismatch.why and "rad" in mismatch.why
    planner3d = baseline_layers()[("planner", "direct-3d")]
    assert check_compatibility(planner3d.interface(), ball.interface())[0].field == "grid.rank"
    # the composed agent loads and reaches a target around an obstacle
    agent = load_agent(reg, "agent/sp3d-pd")
    tasks = generate_tasks(2, seed=5)
    result = evaluate_tasks(agent, tasks, seed=0)
    assert result.episodes == 2 and result.successes == 2
    record = result.to_dict(with_records=True)
    assert record["success_ci95"] and record["records"][0]["layout"] == tasks[0].name


def test_an_agent_on_a_voxel_grid_refuses_maze_adapters():
    layers = baseline_layers()
    from hide.composer import Adapter

    agent = HierarchicalAgent(layers[("planner", "direct-3d")], layers[("controller", "reacher3d-pd")],
                              adapter=Adapter(scale=2.0, offset=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="as it is"):
        agent.reset_grid(occupancy_grid([]), joint_frame())
