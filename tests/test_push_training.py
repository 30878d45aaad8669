"""The arm's push controller: a tiny real training run on the empty table (scripted demonstrations,
then DDPG + HER), resume, export, and one episode of the ball planner composed on it (real robosuite).
Select with ``-k arm``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from hide.training.push_training import TABLE_SCALE_THRESHOLD, PushTrainConfig, PushTrainer

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(episodes=3, demo_episodes=2, subgoals_per_episode=2, horizon=8, hidden=(16, 16), batch_size=32,
            demo_batch_size=16, eval_every=3, eval_episodes=1, buffer=5_000, warmup=20)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> PushTrainer:
    trainer = PushTrainer(PushTrainConfig(seed=1, **TINY), tmp_path_factory.mktemp("arm") / "run")
    assert trainer.train(progress=False, until_episode=1).episode == 1   # a pause in the demonstrations
    trainer.train(progress=False)
    return trainer


def test_arm_push_training_demonstrates_then_explores_and_resumes(trained: PushTrainer) -> None:
    k = trained.counters
    assert k.episode == 3 and k.env_steps > 0 and k.controller_updates > 0
    assert 0 < len(trained.demos) < len(trained.replay)          # demos are a subset of all the data
    row = k.history[-1]
    assert 0.0 <= row["eval_reach"] <= 1.0 and row["eval_final_error_m"] >= 0.0
    resumed = PushTrainer(trained.config, trained.run_dir)
    assert resumed.counters.episode == 3 and len(resumed.demos) == len(trained.demos)
    for a, b in zip(trained.controller.state_dict().values(), resumed.controller.state_dict().values(),
                    strict=True):
        assert np.array_equal(a.numpy(), b.numpy())
    with pytest.raises(ValueError, match="another config"):
        PushTrainer(PushTrainConfig(seed=2, **TINY), trained.run_dir)


def test_arm_training_clones_the_pusher_on_every_stored_state(trained: PushTrainer) -> None:
    """``bc_labels="pusher"`` (default): the labels are the scripted pusher's actions for the stored rows'
    own observations and (hindsight) goals; a run recorded before the option existed reads as
    ``"demonstrations"``; an unknown value is refused."""
    from hide.agents.arm.scripted import ScriptedPusher
    from hide.training.push_training import _pusher_labels

    assert trained.config.bc_labels == "pusher" and trained._expert is _pusher_labels
    rows = trained.replay.arrays()
    labels = _pusher_labels(torch.as_tensor(rows["obs"][:50]), torch.as_tensor(rows["goal"][:50])).numpy()
    pusher = ScriptedPusher()
    expected = [pusher.act_observation(o, g) for o, g in zip(rows["obs"][:50], rows["goal"][:50], strict=True)]
    np.testing.assert_allclose(labels, np.stack(expected), atol=1e-6)
    legacy = {k: v for k, v in trained.config.to_dict().items() if k != "bc_labels"}
    assert PushTrainConfig.from_dict(legacy).bc_labels == "demonstrations"
    with pytest.raises(ValueError, match="bc_labels"):
        PushTrainConfig(bc_labels="oracle")


def test_arm_training_cloning_the_demonstrations_only_runs(tmp_path: Path) -> None:
    config = PushTrainConfig(seed=3, bc_labels="demonstrations", **{**TINY, "episodes": 2, "demo_episodes": 1})
    trainer = PushTrainer(config, tmp_path / "run")
    assert trainer._expert is None
    k = trainer.train(progress=False)
    assert k.episode == 2 and k.controller_updates > 0


def test_arm_hindsight_goals_are_relative_to_the_cube(trained: PushTrainer) -> None:
    rows = trained.replay.arrays()
    hit = np.max(np.abs(rows["next_goal"]), axis=1) <= TABLE_SCALE_THRESHOLD
    assert np.array_equal(rows["reward"] == 0, hit) and np.array_equal(rows["done"] == 1, hit)
    assert hit.any()                                            # the "final" copies always reach


@pytest.fixture(scope="module")
def arm_registry(trained: PushTrainer, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A registry holding the bundled ball planner and the tiny arm controller (nothing composed yet)."""
    from hide.registry import Registry
    from hide.training.export import export_run

    export = export_run(trained)
    assert set(export) == {"controller"}
    root = tmp_path_factory.mktemp("armreg") / "reg"
    shutil.copytree(ROOT / "models" / "planner", root / "planner")
    Registry(root).import_artifact(export["controller"], kind="controller", name="arm")
    return root


def test_ball_planner_composes_on_the_arm_controller_and_runs_an_episode(arm_registry: Path) -> None:
    """planner/ball (4 m cells) + controller/arm (5 cm cells): the composer proposes the recorded
    80× adapter, the thresholds check (0.5 m / 80 = 6.25 mm), and one episode runs in the table task."""
    from hide.agents.arm.table import load_random_set
    from hide.composer import compose, open_agent
    from hide.hierarchy import evaluate
    from hide.refs import parse_ref
    from hide.registry import Registry

    registry = Registry(arm_registry)
    manifest = json.loads(registry.resolve("controller/arm", "controller").path.joinpath("manifest.json").read_text())
    assert manifest["training"]["command"].startswith("hide train arm --seed 1 --episodes 3")
    assert manifest["interface"]["extra"]["cell_size"] == 0.05
    refused = compose(registry, "planner/ball", "controller/arm")          # no adapter: scales differ
    assert not refused.ok and "grid.cell_size" in {m.field for m in refused.mismatches}
    result = compose(registry, "planner/ball", "controller/arm", adapter="auto")
    assert result.ok and result.adapter.scale == pytest.approx(80.0)
    assert result.adapter.clearance == pytest.approx(0.025)          # the cube's half size, from the interface
    agent, _, _ = open_agent(registry, parse_ref("agent/ball-arm", "agent"))
    layout = load_random_set("simple")[0]
    agent.reset(layout, 0.05)
    from hide.agents.grid import occupancy

    assert result.adapter.margin == 1                                  # from the table's declared free floor
    free = occupancy(layout.padded(agent.margin), 4)
    assert agent._grid.sum() < free.sum() and not (agent._grid > free).any()  # obstacles grown by 2 px
    off_grid = agent.replan(np.array([0.4, 0.0]), np.array([0.0, 0.0]))      # a cube pushed off the grid
    assert np.all(np.abs(off_grid) <= 0.225 + 0.05 * agent.margin)          # ... is planned for on the grid
    out = evaluate(agent, "arm", [layout], episodes=1, seed=0, max_steps=30, keep_trajectories=True)
    record = out.records[0]
    assert record.steps >= 1 and record.cause in {"success", "timeout", "stuck", "ee_stuck", "cube_off_table"}
    assert len(record.subgoals) >= 1
    subgoal = np.array(record.subgoals[0])
    assert np.max(np.abs(subgoal - np.array(record.trajectory[0]))) < 0.25  # table-scale metres, not maze metres


@pytest.mark.slow
def test_arm_agent_served_over_http_drives_the_robosuite_task(arm_registry: Path, tmp_path: Path) -> None:
    """A real ``hide serve`` on loopback: a /v1/sessions + /v1/act loop drives the arm in the table task
    and returns exactly the in-process agent's actions."""
    import httpx

    from hide.agents.arm.push_env import ArmPushEnv
    from hide.agents.arm.table import load_random_set
    from hide.registry import Registry
    from hide.server.testing import ServerProcess

    layout = load_random_set("simple")[1]
    registry = Registry(arm_registry)
    if not (arm_registry / "agent" / "ball-arm").exists():
        from hide.composer import compose

        assert compose(registry, "planner/ball", "controller/arm", adapter="auto").ok
    local = registry.load_agent("agent/ball-arm")
    env = ArmPushEnv(layouts=layout, max_steps=12)
    obs, _ = env.reset(seed=3)
    local.reset(layout, env.cell_size)
    with ServerProcess(arm_registry, log=tmp_path / "server.log") as srv, \
            httpx.Client(base_url=srv.url, timeout=30) as client:
        created = client.post("/v1/sessions", json={"agent": "agent/ball-arm", "grid": list(layout.rows),
                                                   "cell_size": env.cell_size})
        assert created.status_code == 201, created.text
        session = created.json()
        assert session["observation_dim"] == 40 and session["action_dim"] == 3
        steps = 0
        for _ in range(12):
            resp = client.post("/v1/act", json={"session": session["session"],
                                                "observation": obs["observation"].tolist(),
                                                "position": obs["achieved_goal"].tolist(),
                                                "goal": obs["desired_goal"].tolist()})
            assert resp.status_code == 200, resp.text
            action = np.array(resp.json()["action"])
            np.testing.assert_allclose(action, local.act(obs), rtol=1e-5, atol=1e-6)
            obs, _, terminated, truncated, _ = env.step(action)
            steps += 1
            if terminated or truncated:
                break
    assert steps >= 1
    env.close()
