"""The HAC baseline (paper Table I): its map-blind planner layer, the controller that sees its position, the
trainer on the shared loop, and the published-agent path (export → import → compose → ``hide eval``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from hide.agents.grid import GridFrame, occupancy
from hide.agents.maze import parse_maze_text as parse_maze
from hide.artifact import load_artifact, save_artifact
from hide.cli import app
from hide.controllers.configs import ControllerConfig
from hide.controllers.hindsight import add_hindsight_segment, controller_replay
from hide.controllers.networks import Controller
from hide.hierarchy import HierarchicalAgent
from hide.layers import build_layer, export_layer
from hide.planners.flat import FlatPlanner, FlatPlannerConfig
from hide.planners.planner import PlanResult
from hide.registry import Registry
from hide.training.flat_hrl import FlatTrainConfig, FlatTrainer

REPO = Path(__file__).resolve().parents[1]
BALL_OBS = (("rot", 1), ("vx", 1), ("vy", 1), ("omega", 1))
TINY = dict(body="ball", maze="complex", episodes=4, controller_updates=4, planner_updates=4, controller_batch=64,
            planner_batch=32, warmup_transitions=50, eval_every=2, eval_episodes=1, episode_step_cap=150,
            horizon=8, controller_buffer=20_000, planner_buffer=5_000)
CORRIDOR = "#######\n#S...G#\n#######\n"


def _ball_flat_planner(seed: int = 0) -> FlatPlanner:
    return FlatPlanner(FlatPlannerConfig(obs_dim=4, observation=BALL_OBS, world_bounds=((-12, 12), (-12, 12)),
                                         maze="complex-training"), seed=seed)


def _position_controller(frame: str = "absolute", seed: int = 0) -> Controller:
    return Controller(ControllerConfig(obs_dim=4, action_dim=2, observation=BALL_OBS, observes_position=True,
                                       goal_frame=frame, goal_bounds=((-12, 12), (-12, 12)), cell_size=4.0,
                                       horizon=8), seed=seed)


def _grid(text: str = CORRIDOR) -> tuple[np.ndarray, GridFrame]:
    layout = parse_maze(text)[0]
    return occupancy(layout, 4), GridFrame.for_layout(layout, 4.0, 4)


# ------------------------------------------------------------------------------------ the planner layer
def test_the_flat_planner_round_trips_through_an_artifact_and_says_what_it_sees(tmp_path: Path) -> None:
    planner = _ball_flat_planner(seed=3)
    tensors, manifest = export_layer(planner, name="hac-ball")
    save_artifact(tmp_path / "planner", tensors, manifest)
    loaded = build_layer(load_artifact(tmp_path / "planner"))
    assert type(loaded) is FlatPlanner and loaded.config == planner.config
    occ, frame = _grid()
    rng = np.random.default_rng(0)
    for _ in range(5):
        pos, goal, proprio = rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 2), rng.normal(size=4)
        a = planner.plan(occ, frame, pos, goal, observation=proprio)
        b = loaded.plan(occ, frame, pos, goal, observation=proprio)
        assert isinstance(a, PlanResult) and a.frame == "absolute"
        assert np.array_equal(a.absolute, b.absolute) and a.pixel == b.pixel
        assert np.all(np.abs(a.absolute - pos) <= planner.config.subgoal_bound + 1e-6)
    # it never reads the map: walls anywhere give the same subgoal
    walls = np.zeros_like(occ)
    same = planner.plan(walls, frame, np.zeros(2), np.ones(2), observation=np.zeros(4))
    assert np.array_equal(same.absolute, planner.plan(occ, frame, np.zeros(2), np.ones(2),
                                                      observation=np.zeros(4)).absolute)
    # ... but it does read the proprioception it declares
    moved = planner.plan(occ, frame, np.zeros(2), np.ones(2), observation=np.full(4, 5.0))
    assert not np.array_equal(same.absolute, moved.absolute)
    with pytest.raises(ValueError, match="observes the body's proprioception"):
        planner.plan(occ, frame, np.zeros(2), np.ones(2))
    iface = manifest["interface"]
    assert manifest["layer_type"] == "hide.planner.hac"
    assert iface["extra"]["reads_grid"] is False
    assert iface["extra"]["observes"] == ["position", "proprioception", "goal"]
    assert "grid" not in [t["name"] for t in iface["inputs"]] and iface["subgoal"]["frame"] == "absolute"
    xy_only = FlatPlanner(FlatPlannerConfig(obs_dim=0)).interface()
    assert xy_only.extra["observes"] == ["position", "goal"]


# ------------------------------------------------------------------------------------ the controller option
class _Spy(Controller):
    """A real controller that records what it was handed."""

    def act(self, obs, goal, position=None):  # type: ignore[override]
        self.seen = {"obs": np.array(obs), "goal": np.array(goal), "position": None if position is None
                     else np.array(position)}
        return super().act(obs, goal, position)


class _FixedPlanner(FlatPlanner):
    """The flat planner with its decision pinned to one world point (to check what the controller gets)."""

    def plan(self, occupancy, frame, pos_xy, goal_xy, *, observation=None, value_map=None):  # type: ignore[override]
        self.observation = observation
        target = np.array([2.0, -1.0])
        return PlanResult(subgoal=target, frame="absolute", relative=target - pos_xy, absolute=target,
                          pixel=(0, 0), covariance=np.zeros((2, 2)), covariance_px=np.zeros((2, 2)),
                          value_map=np.zeros(occupancy.shape, np.float32), mask=np.zeros(occupancy.shape, np.float32),
                          q=0.0)


@pytest.mark.parametrize("frame", ["absolute", "relative"])
def test_the_hierarchy_feeds_a_position_observing_controller_its_xy_and_the_subgoal_in_its_frame(frame: str) -> None:
    spy = _Spy(_position_controller(frame).config, seed=1)
    planner = _FixedPlanner(_ball_flat_planner().config)
    agent = HierarchicalAgent(planner, spy, horizon=8)
    agent.reset(parse_maze(CORRIDOR)[0], 4.0)
    xy, proprio = np.array([-7.5, 0.25]), np.array([0.1, 0.2, 0.3, 0.4])
    action = agent.act({"observation": proprio, "achieved_goal": xy, "desired_goal": np.array([8.0, 0.0])})
    assert np.array_equal(planner.observation, proprio.astype(np.float32))   # the planner saw the proprioception
    assert np.allclose(spy.seen["position"], xy) and np.allclose(spy.seen["obs"], proprio)
    expected_goal = np.array([2.0, -1.0]) if frame == "absolute" else np.array([2.0, -1.0]) - xy
    assert np.allclose(spy.seen["goal"], expected_goal)
    # the position really is an input of the network
    assert np.array_equal(action, spy.act(proprio, expected_goal, position=xy))
    assert not np.array_equal(action, spy.act(proprio, expected_goal, position=xy + 3.0))
    with pytest.raises(ValueError, match="observes its position"):
        spy.act(proprio, expected_goal)


def test_controllers_without_the_option_are_as_before() -> None:
    old = Controller(ControllerConfig(obs_dim=4, action_dim=2, observation=BALL_OBS), seed=0)
    assert "observes_position" not in old.config.to_dict() and "observes" not in old.interface().extra
    assert [t.name for t in old.interface().inputs] == ["observation", "goal"]
    with pytest.raises(ValueError, match="does not observe its position"):
        old.act(np.zeros(4), np.zeros(2), position=np.zeros(2))
    new = _position_controller()
    assert new.config.to_dict()["observes_position"] is True
    assert ControllerConfig.from_dict(new.config.to_dict()) == new.config
    assert new.net.layers[0].in_features == 2 + 4 + 2
    # every published DDPG controller's config serialises back to its manifest's (older manifests lack some
    # later fields, at their defaults); only those published with the option (the flat baselines) carry it
    manifests = sorted(REPO.glob("models/controller/*/*/manifest.json"))
    assert manifests
    without = 0
    for path in manifests:
        manifest = json.loads(path.read_text())
        if manifest["layer_type"] == "hide.controller.ddpg":
            again = ControllerConfig.from_dict(manifest["config"]).to_dict()
            assert ("observes_position" in again) == bool(manifest["config"].get("observes_position")), path
            assert {k: again[k] for k in manifest["config"]} == manifest["config"], path
            without += "observes_position" not in again
    assert without >= 10  # the controllers published before the option existed


def test_hindsight_of_absolute_goals_keeps_the_target() -> None:
    replay = controller_replay(obs_dim=6, action_dim=2, capacity=100)
    xy = np.array([[0.0, 0.0], [0.4, 0.0], [1.0, 0.0]])
    obs = np.concatenate([xy, np.zeros((3, 4))], axis=1).astype(np.float32)
    n = add_hindsight_segment(replay, obs, xy, np.zeros((2, 2), np.float32), np.array([1.0, 0.0]), 0.5,
                              np.random.default_rng(0), goal_frame="absolute")
    assert n == len(replay) == 6
    batch = replay.sample(200, np.random.default_rng(1))
    # every goal is a world point the segment asked for or reached, identical before and after the step
    assert torch.equal(batch["goal"], batch["next_goal"])
    reached = (batch["next_obs"][:, :2] - batch["goal"]).abs().amax(1) <= 0.5
    assert torch.equal(batch["reward"] == 0, reached) and torch.equal(batch["done"] == 1, reached)


# ------------------------------------------------------------------------------------ training
def test_a_tiny_hac_run_pauses_resumes_like_an_unbroken_one_and_exports(tmp_path: Path) -> None:
    config = FlatTrainConfig(seed=2, **TINY)
    broken = FlatTrainer(config, tmp_path / "broken")
    assert broken.train(progress=False, until_episode=2).episode == 2
    assert json.loads((tmp_path / "broken" / "checkpoint.json").read_text())["counters"]["episode"] == 2
    resumed = FlatTrainer(config, tmp_path / "broken")             # a new process would do the same
    assert resumed.counters.episode == 2 and len(resumed.planner_replay) == len(broken.planner_replay)
    counters = resumed.train(progress=False)
    assert counters.episode == 4 and counters.controller_updates > 0 and counters.planner_updates > 0
    unbroken = FlatTrainer(config, tmp_path / "unbroken")
    unbroken.train(progress=False)
    for layer in ("planner", "controller"):
        for (name, a), b in zip(getattr(unbroken, layer).state_dict().items(),
                                getattr(resumed, layer).state_dict().values(), strict=True):
            assert torch.equal(a, b), f"{layer}.{name}"
    with pytest.raises(ValueError, match="another config"):
        FlatTrainer(FlatTrainConfig(seed=3, **TINY), tmp_path / "broken")


def test_subgoal_testing_penalises_missed_tests_and_a_flip_ends_the_episode(tmp_path: Path) -> None:
    config = FlatTrainConfig(seed=5, subgoal_test_prob=1.0, flip_ends_episode=True, **TINY)
    trainer = FlatTrainer(config, tmp_path)
    stats = trainer.run_episode()                  # every attempt a test: the untrained controller misses most
    rows = trainer.planner_replay.arrays()
    penalties = int((rows["reward"] == -config.horizon).sum())
    assert stats["tests"] > 0 and penalties >= 1
    assert np.all(rows["done"][rows["reward"] == -config.horizon] == 1.0)
    # the penalty's action is the offset the top level chose, within its box
    assert np.all(np.abs(rows["action"]) <= config.subgoal_bound + 1e-6)
    # subgoals (the controller's absolute goals) stay on the maze, as in evaluation
    goals = trainer.controller_replay.arrays()["goal"]
    assert np.all(np.abs(goals) <= np.array(trainer.frame.half_extent) + 1e-6)
    step, calls = trainer.env.step, []

    def step_that_flips_on_the_fifth_call(action):
        obs, reward, terminated, truncated, info = step(action)
        calls.append(1)
        return obs, reward, terminated, truncated, {**info, "flipped": len(calls) == 5}

    trainer.env.step = step_that_flips_on_the_fifth_call
    before = int((trainer.controller_replay.arrays()["reward"] == -config.horizon).sum())
    assert trainer.run_episode()["steps"] == 5
    after = int((trainer.controller_replay.arrays()["reward"] == -config.horizon).sum())
    assert after - before == 3                     # the flip step, in each of its three hindsight copies


def test_the_train_command_round_trips() -> None:
    from hide.cli.train import parse_overrides

    config = FlatTrainConfig(seed=4, planner_learner={"lr_actor": 3e-4}, **{**TINY, "body": "ant", "maze": "simple"})
    command = config.train_command()
    assert command.startswith("hide train ant --method hac --maze simple --seed 4 --episodes 4 ")
    sets = [part.split(" ", 1)[1] for part in command.split(" --")[1:] if part.startswith("set ")]
    parsed = parse_overrides(sets, FlatTrainConfig)
    assert FlatTrainConfig(method="hac", body="ant", maze="simple", seed=4, episodes=4, **parsed) == config
    with pytest.raises(ValueError, match="flat HRL trains on"):
        FlatTrainConfig(maze="arena")


def test_hide_train_method_hac_exports_layers_that_compose_and_evaluate(tmp_path: Path) -> None:
    run_dir, reg = tmp_path / "run", Registry(tmp_path / "models")
    sets = [f"--set={k}={v}" for k, v in TINY.items() if k not in ("body", "maze", "episodes")]
    args = ["train", "ball", "--method", "hac", "--maze", "complex", "--seed", "1", "--episodes", "3",
            "--run-dir", str(run_dir), "--no-progress", *sets]
    trained = CliRunner().invoke(app, args)
    assert trained.exit_code == 0, trained.output
    export = json.loads(trained.output[trained.output.index("{"):])["export"]
    manifest = json.loads((Path(export["planner"]) / "manifest.json").read_text())
    assert manifest["training"]["command"].startswith("hide train ball --method hac --maze complex --seed 1")
    again = CliRunner().invoke(app, args)                                   # a finished run: nothing more to do
    assert again.exit_code == 0 and "resuming" in again.output

    def hide(*more: str) -> str:
        result = CliRunner().invoke(app, [*more, "--registry", str(reg.root)])
        assert result.exit_code == 0, result.output
        return result.output

    hide("import", export["planner"], "--kind", "planner", "--name", "hac-ball")
    hide("import", export["controller"], "--kind", "controller", "--name", "hac-ball")
    composed = hide("compose", "--planner", "planner/hac-ball", "--controller", "controller/hac-ball",
                    "--name", "hac-ball")
    assert "agent/hac-ball" in composed
    hide("verify", "agent/hac-ball")
    mazes = tmp_path / "corridor.maze"
    mazes.write_text(CORRIDOR)
    record_path = tmp_path / "eval.json"
    hide("eval", "agent/hac-ball", "--mazes", str(mazes), "--episodes", "2", "--max-steps", "60",
         "--json", str(record_path))
    record = json.loads(record_path.read_text())
    assert record["episodes"] == 2 and record["body"] == "ball" and len(record["records"]) == 2
    assert 0.0 <= record["success_rate"] <= 1.0 and record["resolved"][0]["ref"] == "agent/hac-ball@1"
    layer_types = {json.loads((reg.root / kind / "hac-ball" / "1" / "manifest.json").read_text())["layer_type"]
                   for kind in ("planner", "controller")}
    assert layer_types == {"hide.planner.hac", "hide.controller.ddpg"}
    # hide report runs it as a row like any other (a run folder's export)
    report = CliRunner().invoke(app, ["report", str(run_dir), "--label", "HAC", "--out", str(tmp_path / "table"),
                                      "--sets", "simple", "--episodes", "1"])
    assert report.exit_code == 0, report.output
    table = json.loads((tmp_path / "table.json").read_text())
    assert "HAC" in json.dumps(table) and (tmp_path / "table.md").exists()


# ------------------------------------------------------------------------------------ the REST server
def test_the_server_acts_with_a_hac_agent_and_says_why_its_planner_cannot_answer_a_subgoal_call(
        tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from hide.composer import compose
    from hide.server.app import ServerConfig, create_app

    reg = Registry(tmp_path / "registry")
    for kind, layer in (("planner", _ball_flat_planner(seed=5)), ("controller", _position_controller(seed=6))):
        tensors, manifest = export_layer(layer, name="hac")
        reg.publish(kind, "hac", tensors, manifest)
    assert compose(reg, "planner/hac", "controller/hac", name="hac").ok
    grid = CORRIDOR.strip().splitlines()
    start, goal = [-7.5, 0.25], [8.0, 0.0]
    with TestClient(create_app(ServerConfig(registry=reg.root))) as client:
        refused = client.post("/v1/subgoal", json={"planner": "planner/hac", "grid": grid, "pose": start,
                                                   "goal": goal})
        assert refused.status_code == 422 and refused.json()["error"]["code"] == "planner_needs_state", refused.text
        session = client.post("/v1/sessions", json={"agent": "agent/hac", "grid": grid, "cell_size": 4.0})
        assert session.status_code == 201, session.text
        agent = reg.load_agent("agent/hac")
        agent.reset(parse_maze(CORRIDOR)[0], 4.0)
        for k in range(3):
            obs = [0.1 * k, 0.0, 0.2, 0.0]
            out = client.post("/v1/act", json={"session": session.json()["session"], "observation": obs,
                                               "position": start, "goal": goal})
            assert out.status_code == 200, out.text
            want = agent.act({"observation": np.array(obs), "achieved_goal": np.array(start),
                              "desired_goal": np.array(goal)})
            np.testing.assert_allclose(out.json()["action"], want, rtol=1e-5, atol=1e-6)
