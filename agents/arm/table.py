"""The table grid: maze layouts at table scale for the robot-arm push task, and its random sets.

Geometry (the reference's fetch push task, reference notes §5.6, rebuilt for robosuite): a grid of
``GRID_CELLS × GRID_CELLS`` = 9 × 9 cells of ``CELL_SIZE`` = 5 cm, centred on the table top. The
*table frame* has its origin at the grid centre on the table top, +x away from the robot base, +y to
the robot's left, metres; layout rows follow the ``.maze`` contract (row 0 = north = largest y), so
``Layout.cell_center(row, col, CELL_SIZE)`` is a cell centre in the table frame. A ``'#'`` cell holds a
fixed box obstacle filling the cell (5 × 5 cm, 3 cm tall: lower than the 5 cm cube, so the cube cannot
be pushed over it but a raised end effector can pass above); ``'S'`` is the cube's start cell, ``'G'``
the goal cell.

Random sets have **no fence**: the table edge bounds the task, so the outer ring of the 9 × 9 grid is
always free (the reference's ``RandomMazesNoFence`` layouts, §5.9) and only the 7 × 7 interior is
random. :func:`random_table_layout` is this no-fence variant of :func:`hide.agents.generator.random_layout`
(which always fences its interior with walls); the BFS acceptance test runs on the final 9 × 9 grid,
so paths through the free ring count.

Regenerate the bundled evaluation sets with ``python -m hide.agents.arm.make_sets`` (the exact command is in
each file's header; a test checks that regenerating reproduces the files byte for byte).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hide.agents.generator import random_layout
from hide.agents.maze import FREE, GOAL, START, WALL, Layout, load_maze_file, validate, write_maze_file

CELL_SIZE = 0.05
"""Metres per table-grid cell (the reference's 0.05 m)."""

GRID_CELLS = 9
"""The table grid is 9 × 9 cells (0.45 m square), centred on the table."""

OBSTACLE_HALF_SIZE = (0.025, 0.025, 0.015)
"""Half sizes of an obstacle box: fills its 5 cm cell, 3 cm tall (reference: protrudes 3 cm)."""

DATA_DIR = Path(__file__).resolve().parent.parent / "data"


@dataclass(frozen=True)
class RandomSet:
    """The recipe of one bundled random evaluation set (enough to regenerate the file)."""

    name: str
    file: str
    count: int
    seed: int
    p_free: float
    min_distance: int

    @property
    def path(self) -> Path:
        return DATA_DIR / self.file


RANDOM_SETS = {
    # "simple": few obstacles (~10 % of the interior); "complex": cluttered (~25 %).
    "simple": RandomSet("simple", "table-simple-random.maze", 500, 3031, 0.9, 3),
    "complex": RandomSet("complex", "table-complex-random.maze", 500, 3032, 0.75, 3),
    # validation twins (same recipes, other seeds): choices are made on these, never on the test sets above
    "simple-validation": RandomSet("simple-validation", "validation/table-simple-random.maze", 200, 7031, 0.9, 3),
    "complex-validation": RandomSet("complex-validation", "validation/table-complex-random.maze", 200, 7032, 0.75, 3),
}


def empty_table_layout(size: int = GRID_CELLS) -> Layout:
    """A ``size × size`` table grid with no obstacles; S and G in opposite corners of the centre 5 × 5."""
    if size < 3:
        raise ValueError(f"table grid size must be >= 3 cells, got {size}")
    grid = [[FREE] * size for _ in range(size)]
    lo, hi = max(0, size // 2 - 2), min(size - 1, size // 2 + 2)
    grid[hi][lo], grid[lo][hi] = START, GOAL  # start south-west, goal north-east
    return validate(Layout(tuple("".join(r) for r in grid), f"empty-table{size}"))


def check_table_layout(layout: Layout, max_cells: int = GRID_CELLS) -> Layout:
    """Validate ``layout`` and check that it fits the table grid (at most ``max_cells`` per side)."""
    layout = validate(layout, source=layout.name or "<table layout>")
    if layout.n_rows > max_cells or layout.n_cols > max_cells:
        raise ValueError(f"layout {layout.name!r} is {layout.n_rows}×{layout.n_cols} cells; the table grid "
                         f"holds at most {max_cells}×{max_cells} cells of {CELL_SIZE} m")
    return layout


def obstacle_centers(layout: Layout) -> np.ndarray:
    """Table-frame ``(n, 2)`` xy of the centre of every ``'#'`` cell, in row-major order."""
    cells = layout.find(WALL)
    return np.array([layout.cell_center(i, j, CELL_SIZE) for i, j in cells], dtype=np.float64).reshape(-1, 2)


def random_table_layout(rng: np.random.Generator, size: int = GRID_CELLS, p_free: float = 0.8,
                        min_distance: int = 3, name: str = "table-random") -> Layout:
    """One random no-fence table layout drawn from ``rng``.

    The ``(size−2) × (size−2)`` interior has each cell free with probability ``p_free`` (else an
    obstacle); the outer ring is free; S and G go on two distinct free *interior* cells (so the arm
    can get behind the cube from every side); the layout is accepted if a 4-connected BFS over the
    whole grid gives distance ``moves + 1 >= min_distance`` (the reference's definition), otherwise
    everything is drawn again.
    """
    return random_layout(rng, size, p_free, min_distance, name=name, fence=FREE)


def random_table_layouts(count: int, seed: int, size: int = GRID_CELLS, p_free: float = 0.8,
                         min_distance: int = 3, prefix: str = "table-random") -> list[Layout]:
    """``count`` layouts from ``numpy.random.default_rng(seed)``; the same arguments give the same list."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    return [random_table_layout(rng, size, p_free, min_distance, name=f"{prefix}-{seed}[{k}]")
            for k in range(count)]


def _header(spec: RandomSet) -> str:
    return (f"{spec.count} random table layouts ({spec.name} random; hide.agents.arm.table.random_table_layout):\n"
            f"9x9 cells of {CELL_SIZE} m, free outer ring (no fence), 7x7 interior free with p={spec.p_free},\n"
            f"S/G on distinct free interior cells, BFS distance (moves+1) >= {spec.min_distance}, "
            f"seed {spec.seed}.\n"
            f"made by: python -m hide.agents.arm.make_sets --set {spec.name} --out agents/data/{spec.file}")


def write_random_set(name: str, out: str | Path | None = None) -> Path:
    """Generate the bundled random set ``name`` ("simple"/"complex") and write it (default: its data file)."""
    if name not in RANDOM_SETS:
        raise ValueError(f"unknown table set {name!r} (expected one of {', '.join(RANDOM_SETS)})")
    spec = RANDOM_SETS[name]
    layouts = random_table_layouts(spec.count, spec.seed, GRID_CELLS, spec.p_free, spec.min_distance,
                                   prefix=f"table-{name}-random")
    path = Path(out) if out is not None else spec.path
    write_maze_file(path, layouts, header=_header(spec))
    return path


def load_random_set(name: str) -> list[Layout]:
    """The bundled random set ``name`` ("simple"/"complex") as layouts (500 each)."""
    if name not in RANDOM_SETS:
        raise ValueError(f"unknown table set {name!r} (expected one of {', '.join(RANDOM_SETS)})")
    return load_maze_file(RANDOM_SETS[name].path)
