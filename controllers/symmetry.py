"""Symmetry augmentation of controller batches.

A body whose physics is invariant under a group of world reflections/rotations (the ant: the 8
symmetries of the square, :meth:`hide.agents.bodies.ant.Ant.symmetries`) gives, for every stored
transition ``(s, g, a, r, s', g')``, as many equally real ones ``(σs, σg, σa, r, σs', σg')`` — same
reward and termination, since the reach test ``|g|∞ ≤ threshold`` is invariant too. Drawing a random
group element for every row of every batch teaches the controller each heading as well as the one the
training maze happens to use most, at the cost of one gather per field (no extra replay memory).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

_FIELDS = (("obs", "obs"), ("next_obs", "obs"), ("goal", "xy"), ("next_goal", "xy"), ("action", "action"))
"""Batch key → which of a symmetry's maps transforms it (reward and done are invariant)."""


class SymmetryAugmentation:
    """``augment(batch, rng)``: every row replaced by its image under a uniformly drawn symmetry
    (identity included) — ``symmetries`` as :class:`hide.agents.bodies.base.Symmetry` (``obs``, ``action``,
    ``xy`` signed permutations). The goal must be the planar relative subgoal (2 numbers)."""

    def __init__(self, symmetries: Sequence[Any]) -> None:
        if not symmetries:
            raise ValueError("symmetry augmentation needs at least one symmetry; this body declares none")
        self.names = tuple(s.name for s in symmetries)
        self._maps: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        for part in ("obs", "action", "xy"):
            index = torch.tensor([getattr(s, part)[0] for s in symmetries], dtype=torch.int64)
            sign = torch.tensor([getattr(s, part)[1] for s in symmetries], dtype=torch.float32)
            self._maps[part] = (index, sign)

    def __len__(self) -> int:
        return len(self.names)

    def dims(self) -> dict[str, int]:
        """Widths the maps expect: ``obs``, ``action`` and ``xy`` (the goal)."""
        return {part: int(index.shape[1]) for part, (index, _) in self._maps.items()}

    def __call__(self, batch: Mapping[str, torch.Tensor], rng: np.random.Generator) -> dict[str, torch.Tensor]:
        n = int(batch["obs"].shape[0])
        which = torch.from_numpy(rng.integers(0, len(self.names), size=n))
        out = dict(batch)
        for key, part in _FIELDS:
            index, sign = self._maps[part]
            x = batch[key]
            if x.shape[-1] != index.shape[1]:
                raise ValueError(f"symmetry augmentation: batch[{key!r}] has width {x.shape[-1]}, the "
                                 f"body's {part} map {index.shape[1]}")
            out[key] = torch.gather(x, 1, index[which]) * sign[which].to(x.dtype)
        return out
