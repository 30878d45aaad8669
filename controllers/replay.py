"""Replay buffer: a numpy ring buffer of named fields, checkpointable to safetensors.

Fields that share a dtype are packed side by side into one ``(capacity, width)`` array, so that
sampling a batch is a single row gather per dtype (one ``np.take`` instead of one per field) and the
per-field tensors handed to the learner are column views of that gather (no further copies).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

__all__ = ["ReplayBuffer"]

FieldSpec = tuple[int, ...] | tuple[tuple[int, ...], Any] | int


@dataclass(frozen=True)
class _Field:
    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    start: int
    """First column of this field in its dtype group's packed array."""
    width: int


def _parse_spec(name: str, spec: FieldSpec) -> tuple[tuple[int, ...], np.dtype]:
    """Accept ``(d,)``, ``()``, ``d`` or ``((d,), dtype)``; default dtype float32."""
    dtype: Any = np.float32
    if isinstance(spec, int):
        shape: Any = (spec,)
    elif (isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[0], (tuple, list))):
        shape, dtype = spec
    elif isinstance(spec, (tuple, list)):
        shape = spec
    else:
        raise ValueError(f"replay field {name!r}: bad spec {spec!r}; expected a shape or (shape, dtype)")
    try:
        shape = tuple(int(s) for s in shape)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"replay field {name!r}: bad shape {shape!r}") from exc
    if any(s < 0 for s in shape):
        raise ValueError(f"replay field {name!r}: negative dimension in shape {shape}")
    if isinstance(dtype, torch.dtype):
        dtype = torch.empty((), dtype=dtype).numpy().dtype
    try:
        np_dtype = np.dtype(dtype)
    except TypeError as exc:
        raise ValueError(f"replay field {name!r}: unknown dtype {dtype!r}") from exc
    return shape, np_dtype


class ReplayBuffer:
    """Fixed-capacity ring buffer of named fields.

    ``fields`` maps a name to its per-row shape (``(d,)``, ``()`` for scalars) or to ``(shape, dtype)``
    (default dtype ``float32``), e.g. ``{"obs": (4,), "goal": (2,), "reward": (), "done": ()}``.
    Once full, new rows overwrite the oldest ones.
    """

    def __init__(self, fields: Mapping[str, FieldSpec], capacity: int) -> None:
        if int(capacity) <= 0:
            raise ValueError(f"replay capacity must be positive, got {capacity!r}")
        if not fields:
            raise ValueError("replay buffer needs at least one field")
        self.capacity = int(capacity)
        self._fields: dict[str, _Field] = {}
        widths: dict[np.dtype, int] = {}
        for name, spec in fields.items():
            shape, dtype = _parse_spec(name, spec)
            width = int(np.prod(shape, dtype=np.int64))
            start = widths.get(dtype, 0)
            self._fields[name] = _Field(name, shape, dtype, start, width)
            widths[dtype] = start + width
        self._groups: dict[np.dtype, np.ndarray] = {
            dt: np.zeros((self.capacity, w), dtype=dt) for dt, w in widths.items()}
        self._ptr = 0
        self._size = 0

    # ------------------------------------------------------------------ basics
    @property
    def fields(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Name → (shape, dtype) of every field, in declaration order."""
        return {f.name: (f.shape, f.dtype) for f in self._fields.values()}

    def __len__(self) -> int:
        return self._size

    def __repr__(self) -> str:
        return f"ReplayBuffer(size={self._size}, capacity={self.capacity}, fields={list(self._fields)})"

    def _check_keys(self, given: Mapping[str, Any]) -> None:
        missing = [k for k in self._fields if k not in given]
        extra = [k for k in given if k not in self._fields]
        if missing or extra:
            raise KeyError(f"replay row fields mismatch: missing {missing}, unexpected {extra}; "
                           f"expected {list(self._fields)}")

    def _column(self, f: _Field) -> np.ndarray:
        return self._groups[f.dtype][:, f.start:f.start + f.width]

    # ------------------------------------------------------------------ writing
    def add(self, **row: Any) -> None:
        """Append one row; every field must be given, each with the field's shape."""
        self._check_keys(row)
        arrays = {k: np.asarray(v) for k, v in row.items()}
        for name, arr in arrays.items():   # validate everything first: a bad field must not half-write a row
            f = self._fields[name]
            if arr.size != f.width:
                raise ValueError(f"replay field {name!r}: expected shape {f.shape}, got {arr.shape}")
        i = self._ptr
        for name, arr in arrays.items():
            f = self._fields[name]
            self._groups[f.dtype][i, f.start:f.start + f.width] = arr.reshape(-1)
        self._ptr = (i + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def add_batch(self, **rows: Any) -> None:
        """Append ``n`` rows at once: every field given with a leading dimension ``n``."""
        self._check_keys(rows)
        arrays = {k: np.asarray(v) for k, v in rows.items()}
        lengths = {k: (a.shape[0] if a.ndim else -1) for k, a in arrays.items()}
        n = next(iter(lengths.values()))
        if any(v != n for v in lengths.values()) or n < 0:
            raise ValueError(f"replay add_batch: fields have different leading lengths {lengths}")
        if n == 0:
            return
        skip = max(0, n - self.capacity)   # only the newest `capacity` rows can survive
        idx = (self._ptr + np.arange(skip, n)) % self.capacity
        for name, a in arrays.items():
            f = self._fields[name]
            if int(np.prod(a.shape[1:], dtype=np.int64)) != f.width:
                raise ValueError(f"replay field {name!r}: rows must have shape {f.shape}, got {a.shape[1:]}")
        for name, a in arrays.items():
            f = self._fields[name]
            self._groups[f.dtype][idx, f.start:f.start + f.width] = a[skip:].reshape(n - skip, f.width)
        self._ptr = int((self._ptr + n) % self.capacity)
        self._size = min(self._size + n, self.capacity)

    def clear(self) -> None:
        self._ptr = 0
        self._size = 0

    # ------------------------------------------------------------------ reading
    def sample(self, n: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """``n`` rows drawn uniformly with replacement, as CPU tensors (views of one gather per dtype)."""
        if self._size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self._size, size=int(n))
        return self.gather(idx)

    def gather(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        """Rows at storage indices ``idx`` (each in ``[0, len)``), as tensors."""
        idx = np.asarray(idx, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self._size):
            raise IndexError(f"replay index out of range [0, {self._size}): {idx.min()}..{idx.max()}")
        n = idx.shape[0]
        packed = {dt: torch.from_numpy(np.take(arr, idx, axis=0)) for dt, arr in self._groups.items()}
        out: dict[str, torch.Tensor] = {}
        for f in self._fields.values():
            cols = packed[f.dtype][:, f.start:f.start + f.width]
            out[f.name] = cols.reshape(n, *f.shape) if f.shape != (f.width,) else cols
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled rows of every field in storage order (copies), shaped ``(len, *shape)``."""
        return {f.name: self._column(f)[:self._size].reshape(self._size, *f.shape).copy()
                for f in self._fields.values()}

    # ------------------------------------------------------------------ checkpoints
    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Flat safetensors-ready state: the filled rows per field (storage order) + ring pointer."""
        out = {f"field/{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in self.arrays().items()}
        out["meta/ptr"] = torch.tensor(self._ptr, dtype=torch.int64)
        out["meta/size"] = torch.tensor(self._size, dtype=torch.int64)
        out["meta/capacity"] = torch.tensor(self.capacity, dtype=torch.int64)
        return out

    def load_state_tensors(self, tensors: Mapping[str, torch.Tensor]) -> None:
        """Restore :meth:`state_tensors` output. With the same capacity the ring is restored exactly
        (so seeded sampling continues identically); otherwise rows are re-linearised oldest-first and
        only the newest ``capacity`` are kept."""
        expected = {f"field/{k}" for k in self._fields} | {"meta/ptr", "meta/size", "meta/capacity"}
        if set(tensors) != expected:
            raise KeyError(f"replay state keys mismatch: missing {sorted(expected - set(tensors))}, "
                           f"unexpected {sorted(set(tensors) - expected)}")
        size, ptr = int(tensors["meta/size"]), int(tensors["meta/ptr"])
        old_cap = int(tensors["meta/capacity"])
        data: dict[str, np.ndarray] = {}
        for f in self._fields.values():
            arr = tensors[f"field/{f.name}"].numpy()
            if arr.shape != (size, *f.shape) or arr.dtype != f.dtype:
                raise ValueError(f"replay field {f.name!r}: checkpoint has {arr.dtype}{list(arr.shape)}, "
                                 f"buffer expects {f.dtype}{[size, *f.shape]}")
            data[f.name] = arr.reshape(size, f.width)
        if old_cap == self.capacity:
            for f in self._fields.values():
                self._column(f)[:size] = data[f.name]
            self._size, self._ptr = size, ptr % self.capacity
            return
        # different capacity: chronological order is [ptr:size] + [0:ptr] when the old ring had wrapped
        wrapped = size == old_cap
        order = np.concatenate([np.arange(ptr, size), np.arange(0, ptr)]) if wrapped else np.arange(size)
        order = order[-self.capacity:]
        for f in self._fields.values():
            self._column(f)[:len(order)] = data[f.name][order]
        self._size = len(order)
        self._ptr = self._size % self.capacity
