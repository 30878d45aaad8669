"""Symmetry augmentation of controller batches: every row mapped by one whole symmetry (all five
fields by the same one, reward and done untouched), all symmetries drawn, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hide.agents.bodies import get_body
from hide.controllers.symmetry import SymmetryAugmentation


def _batch(n: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    f = lambda *shape: torch.from_numpy(rng.normal(size=shape).astype(np.float32))  # noqa: E731
    return {"obs": f(n, 27), "next_obs": f(n, 27), "goal": f(n, 2), "next_goal": f(n, 2), "action": f(n, 8),
            "reward": -torch.ones(n), "done": torch.zeros(n)}


def _apply(perm, x: torch.Tensor) -> torch.Tensor:
    index, sign = perm
    return x[list(index)] * torch.tensor(sign, dtype=x.dtype)


def test_each_row_is_one_symmetry_image_and_all_are_drawn() -> None:
    group = get_body("ant").symmetries()
    augment = SymmetryAugmentation(group)
    assert len(augment) == 8 and augment.dims() == {"obs": 27, "action": 8, "xy": 2}
    batch = _batch(400, np.random.default_rng(0))
    out = augment(batch, np.random.default_rng(1))
    seen = set()
    for i in range(400):
        matches = [s.name for s in group
                   if all(torch.equal(out[k][i], _apply(getattr(s, part), batch[k][i]))
                          for k, part in (("obs", "obs"), ("next_obs", "obs"), ("goal", "xy"),
                                          ("next_goal", "xy"), ("action", "action")))]
        assert len(matches) == 1, (i, matches)
        seen.add(matches[0])
    assert seen == {s.name for s in group}
    assert out["reward"] is batch["reward"] and out["done"] is batch["done"]
    again = augment(batch, np.random.default_rng(1))
    assert all(torch.equal(out[k], again[k]) for k in out)       # seeded: the same draw


def test_clear_errors() -> None:
    with pytest.raises(ValueError, match="declares none"):
        SymmetryAugmentation(get_body("ball").symmetries())
    batch = _batch(4, np.random.default_rng(0))
    batch["obs"] = batch["obs"][:, :10]
    with pytest.raises(ValueError, match=r"batch\['obs'\] has width 10"):
        SymmetryAugmentation(get_body("ant").symmetries())(batch, np.random.default_rng(0))


def test_training_switch(tmp_path: Path) -> None:
    """``controller_symmetry``: the ant's learner augments its batches (and still learns); the ball
    declares no symmetry, so asking for it is refused at construction."""
    from hide.training.hac import TrainConfig, Trainer

    tiny = dict(episodes=1, controller_updates=3, planner_updates=1, controller_batch=32, planner_batch=16,
                warmup_transitions=20, eval_every=1, eval_episodes=1, episode_step_cap=100, horizon=10,
                controller_buffer=2_000, planner_buffer=500, controller_symmetry=True)
    with pytest.raises(ValueError, match="declares none"):
        Trainer(TrainConfig(body="ball", maze="simple", seed=0, **tiny), tmp_path / "ball")
    trainer = Trainer(TrainConfig(body="ant", maze="arena", seed=0, **tiny), tmp_path / "ant")
    learner = trainer.controller_learner
    assert isinstance(learner.augment, SymmetryAugmentation)
    calls = []
    augment = learner.augment
    learner.augment = lambda batch, rng: (calls.append(len(batch["obs"])), augment(batch, rng))[1]
    trainer.train(progress=False)
    assert len(trainer.controller_replay) >= learner.config.warmup    # past the learner's warm-up ...
    assert learner.num_updates == 3 and calls == [32, 32, 32]         # ... every batch went through it
