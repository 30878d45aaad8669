"""The named evaluation sets, each with a **test** split and a **validation** twin.

Choices (seeds to publish, knobs, budgets) are made on validation; the test split runs once per published
result (``docs/results/baselines.md``). Two kinds of set:

* **fixed layouts** (the paper's suites: ``simple/training`` … ``complex/rotated``): 100 episodes on the one
  layout, differing by the body's reset noise; test episodes use seeds 0…99, validation seeds
  :data:`VALIDATION_SEED`…+99 — the same layout, other starts;
* **random layouts** (``complex/random`` and the harder sets): one episode per layout; the validation twin is
  another file from the same generator with another seed (``agents/data/validation/``), the command in each
  file's header.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hide.agents.maze import Layout, load_maze_file

Split = Literal["test", "validation"]
SPLITS: tuple[str, ...] = ("test", "validation")
DATA = Path(__file__).resolve().parent / "data"
VALIDATION_SEED = 2000
"""First episode seed of the fixed layouts' validation episodes (the test episodes start at 0)."""
FIXED_EPISODES = 100
"""Episodes per fixed layout: one episode is one point."""


@dataclass(frozen=True)
class EvalSet:
    """A named set: where its layouts come from, its step cap, and its episodes.

    ``source`` is ``suite:<suite>:<variant>`` (a layout of the paper's suites), ``file:<name>`` (every layout of
    ``agents/data/<name>``; its validation twin ``agents/data/validation/<name>``) or ``file:<name>#<layout>``
    (one named layout of a bundled file, e.g. a step of the scaling series).
    """

    name: str
    source: str
    max_steps: int
    description: str

    @property
    def fixed(self) -> bool:
        """One layout, run :data:`FIXED_EPISODES` times (test and validation differ by episode seeds)."""
        return self.source.startswith("suite:") or "#" in self.source

    def layouts(self, split: Split = "test") -> list[Layout]:
        """The set's layouts for ``split`` (a fixed set: its one layout, for both splits)."""
        _check_split(split)
        kind, _, rest = self.source.partition(":")
        if kind == "suite":
            from hide.agents.layouts import SUITES

            suite, variant = rest.split(":")
            return [SUITES[suite][variant]]
        name, _, layout = rest.partition("#")
        if layout:
            found = [x for x in load_maze_file(DATA / name) if x.name == layout]
            if len(found) != 1:
                raise ValueError(f"{self.name}: layout {layout!r} not found once in {name}")
            return found
        return load_maze_file(DATA / name if split == "test" else DATA / "validation" / name)

    def episodes(self, split: Split = "test") -> int:
        return FIXED_EPISODES if self.fixed else len(self.layouts(split))

    def seed(self, split: Split = "test") -> int:
        """First episode seed (episode k uses ``seed + k``)."""
        _check_split(split)
        return 0 if split == "test" else VALIDATION_SEED


def _suite(suite: str, variant: str, cap: int) -> EvalSet:
    return EvalSet(f"{suite}/{variant}", f"suite:{suite}:{variant}", cap, f"the paper's {suite} maze, {variant}")


def _scaling(percent: int, cap: int) -> EvalSet:
    return EvalSet(f"scaling/+{percent}", f"file:scaling.maze#complex-scale+{percent}", cap,
                   f"the complex maze grown by {percent} % (nominal floor area)")


EVAL_SETS: dict[str, EvalSet] = {s.name: s for s in (
    *(_suite("simple", v, 500) for v in ("training", "backward", "flipped", "rotated")),
    *(_suite("complex", v, 1000) for v in ("training", "backward", "flipped", "rotated")),
    EvalSet("simple/random", "file:simple-random.maze", 500,
            "the paper's Simple Random: 500 random 6x6 layouts (4x4 interior, 10 % walls)"),
    EvalSet("complex/random", "file:complex-random.maze", 500,
            "the paper's Maze Random: 500 random 6x6 layouts (4x4 interior, 20 % walls)"),
    EvalSet("random-8x8", "file:random-8x8.maze", 1000,
            "500 random 8x8 layouts (6x6 interior, 20 % walls, path >= 5 moves)"),
    EvalSet("random-10x10", "file:random-10x10.maze", 1000,
            "500 random 10x10 layouts (8x8 interior, 20 % walls, path >= 7 moves)"),
    EvalSet("dense-6x6", "file:dense-6x6.maze", 500, "500 random 6x6 layouts, 30 % walls, path >= 5 moves"),
    EvalSet("table/simple-random", "file:table-simple-random.maze", 500,
            "500 random 9x9 table layouts of 5 cm cells for the arm, ~10 % obstacles"),
    EvalSet("table/complex-random", "file:table-complex-random.maze", 500,
            "500 random 9x9 table layouts of 5 cm cells for the arm, ~25 % obstacles"),
    _scaling(50, 1250), _scaling(100, 1500), _scaling(200, 1750), _scaling(300, 2000),
)}
SUITE_SETS: dict[str, list[str]] = {
    "simple": ["simple/training", "simple/backward", "simple/flipped", "simple/rotated"],
    "complex": ["complex/training", "complex/backward", "complex/flipped", "complex/rotated", "complex/random"],
    "harder": ["random-8x8", "random-10x10", "dense-6x6"],
    "table": ["table/simple-random", "table/complex-random"],
    "random": ["simple/random", "complex/random"],
    "scaling": ["complex/training", "scaling/+50", "scaling/+100", "scaling/+200", "scaling/+300"],
}
"""Groups of sets, for ``--sets simple,harder`` and the like."""


def expand_sets(text: str) -> list[str]:
    """``"complex,random-8x8"`` → set names; a group name (:data:`SUITE_SETS`) stands for its sets."""
    names: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        for name in SUITE_SETS.get(part, [part]):
            get_set(name)
            if name not in names:
                names.append(name)
    if not names:
        raise ValueError("no evaluation sets given")
    return names


def get_set(name: str) -> EvalSet:
    if name not in EVAL_SETS:
        raise ValueError(f"unknown evaluation set {name!r}; known: {', '.join(EVAL_SETS)}")
    return EVAL_SETS[name]


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"split must be 'test' or 'validation', got {split!r}")


def line_of_sight_share(layouts: list[Layout], pixels_per_cell: int = 4, clearance: float = 0.45) -> float:
    """Share of ``layouts`` whose goal cell centre is in straight line of sight from the start cell centre
    (:mod:`hide.planners.visibility`, the planners' own test): where it is, no planning is needed."""
    from hide.agents.grid import occupancy
    from hide.planners.visibility import visible_from

    seen = 0
    for layout in layouts:
        grid = occupancy(layout, pixels_per_cell)
        half = pixels_per_cell // 2
        (sr, sc), (gr, gc) = layout.start, layout.goal
        visible = visible_from(grid, (sr * pixels_per_cell + half, sc * pixels_per_cell + half), clearance)
        seen += bool(visible[gr * pixels_per_cell + half, gc * pixels_per_cell + half])
    return seen / len(layouts)
