"""ReplayBuffer: ring semantics, sampling, dtypes, safetensors checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from hide.controllers.replay import ReplayBuffer

FIELDS = {"obs": (3,), "goal": (2,), "reward": (), "done": ((), np.bool_), "step": ((), "int64")}


def _row(i: int) -> dict:
    # every field encodes the row number, so sampled rows can be checked for integrity across fields
    return {"obs": [i, i + 0.5, -i], "goal": [2 * i, 3 * i], "reward": -float(i), "done": i % 2 == 0, "step": i}


def test_add_len_and_wraparound_keeps_newest() -> None:
    buf = ReplayBuffer(FIELDS, capacity=5)
    assert len(buf) == 0
    for i in range(7):
        buf.add(**_row(i))
    assert len(buf) == 5
    arr = buf.arrays()
    # storage order after wrap: slots 0,1 hold rows 5,6; slots 2..4 hold rows 2..4
    assert arr["step"].tolist() == [5, 6, 2, 3, 4]
    assert arr["obs"][:, 0].tolist() == [5, 6, 2, 3, 4]
    assert arr["done"].dtype == np.bool_ and arr["done"].tolist() == [False, True, True, False, True]


def test_add_batch_wraps_and_truncates_to_capacity() -> None:
    buf = ReplayBuffer(FIELDS, capacity=4)
    buf.add(**_row(0))
    rows = [_row(i) for i in range(1, 4)]
    buf.add_batch(**{k: np.array([r[k] for r in rows]) for k in FIELDS})
    assert len(buf) == 4 and buf.arrays()["step"].tolist() == [0, 1, 2, 3]
    rows = [_row(i) for i in range(10, 16)]   # 6 rows into capacity 4: only the newest 4 survive
    buf.add_batch(**{k: np.array([r[k] for r in rows]) for k in FIELDS})
    assert len(buf) == 4
    assert sorted(buf.arrays()["step"].tolist()) == [12, 13, 14, 15]
    # the next single add overwrites the oldest survivor (12)
    buf.add(**_row(99))
    assert sorted(buf.arrays()["step"].tolist()) == [13, 14, 15, 99]


def test_sample_shapes_dtypes_integrity_and_determinism() -> None:
    buf = ReplayBuffer(FIELDS, capacity=100)
    for i in range(50):
        buf.add(**_row(i))
    batch = buf.sample(256, np.random.default_rng(3))
    assert batch["obs"].shape == (256, 3) and batch["obs"].dtype == torch.float32
    assert batch["reward"].shape == (256,) and batch["done"].dtype == torch.bool
    assert batch["step"].dtype == torch.int64
    i = batch["step"].numpy()
    assert np.all((i >= 0) & (i < 50))
    np.testing.assert_array_equal(batch["obs"][:, 0].numpy(), i)
    np.testing.assert_array_equal(batch["goal"][:, 1].numpy(), 3 * i)
    np.testing.assert_array_equal(batch["reward"].numpy(), -i)
    np.testing.assert_array_equal(batch["done"].numpy(), i % 2 == 0)
    again = buf.sample(256, np.random.default_rng(3))
    assert all(torch.equal(batch[k], again[k]) for k in FIELDS)
    # uniform with replacement: 20000 draws over 50 rows → every row seen, counts near 400
    counts = np.bincount(buf.sample(20000, np.random.default_rng(0))["step"].numpy(), minlength=50)
    assert counts.min() > 300 and counts.max() < 500


def test_sample_only_from_filled_part() -> None:
    buf = ReplayBuffer({"x": (1,)}, capacity=1000)
    for i in range(3):
        buf.add(x=[i + 1])
    assert set(buf.sample(500, np.random.default_rng(0))["x"].flatten().tolist()) == {1.0, 2.0, 3.0}


def test_state_tensors_round_trip_exact(tmp_path) -> None:
    buf = ReplayBuffer(FIELDS, capacity=8)
    for i in range(11):          # wrapped ring, pointer at 3
        buf.add(**_row(i))
    path = tmp_path / "replay.safetensors"
    save_file(buf.state_tensors(), str(path))
    state = load_file(str(path))
    assert state["field/obs"].shape == (8, 3)
    restored = ReplayBuffer(FIELDS, capacity=8)
    restored.load_state_tensors(state)
    assert len(restored) == 8
    a, b = buf.sample(64, np.random.default_rng(5)), restored.sample(64, np.random.default_rng(5))
    assert all(torch.equal(a[k], b[k]) for k in FIELDS)
    buf.add(**_row(50))
    restored.add(**_row(50))  # pointer restored: both overwrite the same slot
    assert buf.arrays()["step"].tolist() == restored.arrays()["step"].tolist()


def test_state_tensors_only_filled_part_and_other_capacity() -> None:
    buf = ReplayBuffer(FIELDS, capacity=1000)
    for i in range(5):
        buf.add(**_row(i))
    state = buf.state_tensors()
    assert state["field/goal"].shape == (5, 2)   # not the full capacity
    small = ReplayBuffer(FIELDS, capacity=3)
    small.load_state_tensors(state)
    assert small.arrays()["step"].tolist() == [2, 3, 4]  # the newest 3, oldest first

    wrapped = ReplayBuffer(FIELDS, capacity=4)
    for i in range(6):
        wrapped.add(**_row(i))                      # storage [4, 5, 2, 3]
    big = ReplayBuffer(FIELDS, capacity=10)
    big.load_state_tensors(wrapped.state_tensors())
    assert big.arrays()["step"].tolist() == [2, 3, 4, 5]


def test_errors_name_the_problem() -> None:
    buf = ReplayBuffer(FIELDS, capacity=4)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1, np.random.default_rng(0))
    with pytest.raises(KeyError, match="missing \\['step'\\]"):
        buf.add(obs=[0, 0, 0], goal=[0, 0], reward=0, done=False)
    with pytest.raises(ValueError, match="'goal'"):
        buf.add(**{**_row(0), "goal": [1, 2, 3]})
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(FIELDS, capacity=0)
    with pytest.raises(ValueError, match="'bad'"):
        ReplayBuffer({"bad": "x"}, capacity=2)
    with pytest.raises(ValueError, match="leading lengths"):
        buf.add_batch(obs=np.zeros((2, 3)), goal=np.zeros((3, 2)), reward=np.zeros(2),
                      done=np.zeros(2, bool), step=np.zeros(2, np.int64))
    other = ReplayBuffer({"obs": (4,)}, capacity=4)
    other.add(obs=[1, 2, 3, 4])
    with pytest.raises(KeyError, match="field/goal"):
        buf.load_state_tensors(other.state_tensors())
