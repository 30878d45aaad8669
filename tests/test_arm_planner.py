"""The arm's planner (issue 19): HiDe's trainer with ``body=arm`` fine-tunes a published planner over the robosuite
table's grid on top of the frozen push controller — real robosuite, two tiny episodes. Select with ``-k arm``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hide.agents.grid import occupancy
from hide.training.hac import TrainConfig, Trainer, random_training_layout

TINY = dict(body="arm", maze="random", seed=3, episodes=2, controller_from="controller/arm@3",
            planner_init="planner/ball@6", subgoal_threshold=0.00625, goal_threshold=0.025, random_size=9,
            random_p_free=0.75, margin=1, clearance=0.025, controller_reach=0.08, episode_step_cap=60,
            planner_noise=0.00625,
            planner_updates=2, planner_batch=16, warmup_transitions=5, eval_every=2, eval_episodes=1,
            planner_buffer=2_000, controller_buffer=10)


@pytest.mark.slow
def test_arm_planner_fine_tunes_over_the_frozen_push_controller(tmp_path: Path) -> None:
    from hide.registry import Registry
    from hide.training.export import train_command

    config = TrainConfig(**TINY)
    trainer = Trainer(config, tmp_path)
    start = Registry().load_layer("planner/ball@6", kind="planner").state_dict()
    published = Registry().load_layer("controller/arm@3", kind="controller").state_dict()
    planner = trainer.planner
    # ball@6's weights and layer config, at the table's scale and the controller's threshold
    assert all(np.array_equal(w.numpy(), start[n].numpy()) for n, w in planner.state_dict().items())
    assert planner.config.cell_size == 0.05 and planner.config.subgoal_threshold == 0.00625
    assert planner.config.reach_map and not planner.config.line_of_sight and planner.config.body == "arm"
    # the planner plans on the table inside one free ring (9 + 2 cells a side); the table has no fence
    ppc = planner.config.pixels_per_cell
    assert trainer.grid.shape == (11 * ppc, 11 * ppc) and trainer.grid[:ppc].min() == 1.0
    layout = random_training_layout(config, 0)
    assert layout.n_rows == 9 and "#" not in layout.rows[0] + layout.rows[-1] and "#" in "".join(layout.rows)
    # obstacles grown by the cube's 2.5 cm (2 px of 1.25 cm), as the composed agent's adapter does
    assert trainer.grid.sum() < occupancy(layout.padded(1), ppc).sum()

    handed: list[float] = []
    act = trainer.controller.act

    def spy(obs: np.ndarray, goal: np.ndarray, **kw: object) -> np.ndarray:
        handed.append(float(np.linalg.norm(goal)))
        return act(obs, goal, **kw)

    trainer.controller.act = spy  # type: ignore[method-assign]
    assert trainer.train(progress=False, until_episode=1).episode == 1
    assert handed and max(handed) <= 0.08 + 1e-6        # the controller never sees a subgoal past its 8 cm
    k = trainer.counters
    assert k.planner_updates > 0 and k.controller_updates == 0 and len(trainer.controller_replay) == 0
    labels = trainer.planner_replay.data["reached"][: len(trainer.planner_replay)]
    assert np.isfinite(labels).sum() > 0 and set(np.unique(labels[np.isfinite(labels)])) <= {0.0, 1.0}
    assert any(not np.array_equal(w.numpy(), start[n].numpy()) for n, w in planner.state_dict().items())

    resumed = Trainer(config, tmp_path)
    assert resumed.counters.episode == 1
    assert resumed.train(progress=False).episode == 2
    assert all(np.array_equal(w.numpy(), published[n].numpy()) for n, w in resumed.controller.state_dict().items())
    assert 0.0 <= resumed.counters.history[-1]["eval_success"] <= 1.0
    assert train_command(config).startswith("hide train arm --maze random --seed 3 --episodes 2")


@pytest.mark.slow
@pytest.mark.parametrize("contact", [False, True])
def test_contact_label_marks_only_misses_that_touched_an_obstacle(tmp_path: Path, contact: bool) -> None:
    """``miss_label=contact``: a missed subgoal (−H) labels the passability unreachable only if the arm touched an
    obstacle during the attempt. The contact signal is pinned (every step touches, or none does); the rest is real."""
    config = TrainConfig(**{**TINY, "episodes": 1, "miss_label": "contact", "planner_updates": 0})
    trainer = Trainer(config, tmp_path)
    step = trainer.env.step

    def pinned(action: np.ndarray) -> tuple:
        obs, reward, terminated, truncated, info = step(action)
        return obs, reward, terminated, truncated, {**info, "arm_hits_obstacle": contact}

    trainer.env.step = pinned  # type: ignore[method-assign]
    trainer.train(progress=False)
    n = len(trainer.planner_replay)
    data = trainer.planner_replay.data
    penalties = data["reward"][:n] == -float(config.horizon)
    labels = data["reached"][:n]
    assert penalties.sum() > 0                       # the frozen pusher missed some subgoals in 60 steps
    if contact:
        assert np.array_equal(labels[penalties], np.zeros(penalties.sum()))
    else:
        assert np.isnan(labels[penalties]).all()      # an approach miss: no passability label
    assert set(np.unique(labels[~penalties & np.isfinite(labels)])) <= {1.0}


@pytest.mark.slow
@pytest.mark.parametrize("jam", [False, True])
def test_jam_test_fails_only_misses_where_the_end_effector_was_stuck(tmp_path: Path, jam: bool) -> None:
    """``miss_test=jam``: a missed subgoal fails the subgoal test (−H, labelled unreachable) only if the end
    effector was stuck against an obstacle during the attempt; any other miss leaves only its hindsight
    transitions. The jam signal is pinned (every step jams, or none does); the rest is real."""
    config = TrainConfig(**{**TINY, "episodes": 1, "miss_test": "jam", "planner_updates": 0})
    trainer = Trainer(config, tmp_path)
    step = trainer.env.step

    def pinned(action: np.ndarray) -> tuple:
        obs, reward, terminated, truncated, info = step(action)
        return obs, reward, terminated, truncated, {**info, "ee_stuck": jam, "arm_hits_obstacle": jam}

    trainer.env.step = pinned  # type: ignore[method-assign]
    episodes: list[dict[str, float]] = []
    run_episode = trainer.run_episode

    def spy(rehearsal: bool = False) -> dict[str, float]:
        episodes.append(run_episode(rehearsal))
        return episodes[-1]

    trainer.run_episode = spy  # type: ignore[method-assign]
    trainer.train(progress=False)
    n = len(trainer.planner_replay)
    data = trainer.planner_replay.data
    penalties = data["reward"][:n] == -float(config.horizon)
    assert n > 0 and episodes and episodes[0]["subgoal_reach"] < 1.0   # the frozen pusher missed subgoals
    if jam:
        assert penalties.sum() > 0 and np.array_equal(data["reached"][:n][penalties], np.zeros(penalties.sum()))
    else:
        assert penalties.sum() == 0                 # the pusher's misses in the open are no failed tests
    assert TrainConfig.from_dict(config.to_dict()).miss_test == "jam"


def test_arm_planner_config_is_checked() -> None:
    from hide.cli import app

    with pytest.raises(ValueError, match="controller_from=controller/arm"):
        TrainConfig(body="arm", maze="random")
    with pytest.raises(ValueError, match="maze=random"):
        TrainConfig(body="arm", maze="complex", controller_from="controller/arm@3")
    with pytest.raises(ValueError, match="give one of them"):
        TrainConfig(planner_init="planner/ball@6", planner_from="planner/rrt@1")
    with pytest.raises(ValueError, match="margin"):
        TrainConfig(margin=-1)
    with pytest.raises(ValueError, match="clearance"):
        TrainConfig(clearance=float("nan"))
    with pytest.raises(ValueError, match="miss_label must be one of any, contact"):
        TrainConfig(miss_label="touch")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="arm_hits_obstacle"):
        TrainConfig(miss_label="contact")  # the ball's env reports no contact
    with pytest.raises(ValueError, match="miss_test must be one of any, jam"):
        TrainConfig(miss_test="stuck")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="ee_stuck"):
        TrainConfig(miss_test="jam")  # the ball's env reports no jam
    # the CLI: `hide train arm` is the push controller, `--maze random` the planner over the table
    result = CliRunner().invoke(app, ["train", "arm", "--maze", "random", "--no-progress"])
    assert result.exit_code == 2 and "controller_from" in result.output
    result = CliRunner().invoke(app, ["train", "arm", "--set", "planner_init=planner/ball@6", "--no-progress"])
    assert result.exit_code == 2 and "planner_init" in result.output  # not a push-controller knob
