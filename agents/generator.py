"""Seeded random mazes: the paper's "Maze Random" (500 layouts with random start and goal).

Construction, following the reference generator (reference notes §5.9), with ``size`` counting the
wall fence: the ``(size−2) × (size−2)`` interior has each cell free with probability ``p_free``
(else wall); start and goal go on two distinct free interior cells drawn uniformly; the layout is
accepted if a 4-connected BFS reaches the goal with *distance* ``= moves + 1 ≥ min_distance``
(the reference's definition), otherwise everything is drawn again; a one-cell wall fence surrounds
the interior. The bundled evaluation set ``agents/data/complex-random.maze`` was made with
``hide maze random`` (the exact command is in the file's header).
"""

from __future__ import annotations

import numpy as np

from hide.agents.maze import FREE, GOAL, START, WALL, Layout, validate

MAX_TRIES = 10_000


def _check_args(size: int, p_free: float, min_distance: int) -> None:
    if not isinstance(size, int | np.integer) or size < 4:
        raise ValueError(f"size must be an integer >= 4 (fence included), got {size!r}")
    if not 0.0 < p_free <= 1.0:
        raise ValueError(f"p_free must be in (0, 1], got {p_free!r}")
    interior = (size - 2) ** 2
    if not 1 <= min_distance <= interior:
        # moves + 1 can never exceed the number of interior cells.
        raise ValueError(f"min_distance must be in [1, {interior}] for size {size}, got {min_distance!r}")


def random_layout(rng: np.random.Generator, size: int = 6, p_free: float = 0.8,
                  min_distance: int = 3, name: str = "random", fence: str = WALL) -> Layout:
    """One random ``size × size`` layout (fence included) drawn from ``rng``.

    ``fence`` is the symbol of the outer ring: walls for mazes; ``FREE`` for a table top, where the
    arm must be able to get behind the cube from every side (``hide.agents.arm.table``).

    Raises ``ValueError`` for impossible arguments, or ``RuntimeError`` if no acceptable layout
    turns up within :data:`MAX_TRIES` draws (e.g. a tiny ``p_free`` with a large ``min_distance``).
    """
    _check_args(size, p_free, min_distance)
    n = size - 2
    for _ in range(MAX_TRIES):
        free = rng.random((n, n)) < p_free
        cells = np.argwhere(free)
        if len(cells) < 2:
            continue
        s_idx, g_idx = rng.choice(len(cells), size=2, replace=False)
        grid = [[fence] * size] + [[fence] + [FREE if f else WALL for f in row] + [fence] for row in free] \
            + [[fence] * size]
        (si, sj), (gi, gj) = cells[s_idx] + 1, cells[g_idx] + 1  # +1: the fence
        grid[si][sj], grid[gi][gj] = START, GOAL
        layout = Layout(tuple("".join(r) for r in grid), name)
        moves = layout.path_length()
        if moves is not None and moves + 1 >= min_distance:
            return validate(layout, source=name)
    raise RuntimeError(f"no layout with size={size}, p_free={p_free}, min_distance={min_distance} "
                       f"found in {MAX_TRIES} draws")


def random_layouts(count: int, seed: int, size: int = 6, p_free: float = 0.8,
                   min_distance: int = 3) -> list[Layout]:
    """``count`` layouts from ``numpy.random.default_rng(seed)``; the same arguments give the same list."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    return [random_layout(rng, size, p_free, min_distance, name=f"random-{seed}[{k}]") for k in range(count)]


def random_header(count: int, seed: int, size: int, p_free: float, min_distance: int, out_name: str) -> str:
    """The header ``hide maze random`` writes: the command that reproduces the file."""
    n = size - 2
    return (f"{count} random mazes (hide.agents.generator): interior {n}x{n} cells free with p={p_free},\n"
            f"wall fence, S/G on distinct free cells, BFS distance (moves+1) >= {min_distance}.\n"
            f"made by: hide maze random --count {count} --seed {seed} --size {size} --p-free {p_free} "
            f"--min-distance {min_distance} --out {out_name}")
