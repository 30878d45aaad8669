"""Maze layouts: the ``.maze`` text format (contract) and Gymnasium-Robotics ``maze_map`` lists.

Text format (for users: ``docs/usage.md``): one character per cell, ``#`` wall, ``.`` free, ``S`` start,
``G`` goal. The **first line is the north row** (largest y), x grows to the right, the world origin is
the maze centre. Several layouts in one file are separated by blank lines; lines starting with ``;``
are comments (a comment ``; name: NAME`` directly before a layout names it). A layout has exactly one
``S`` and one ``G`` and the goal must be reachable from the start through free cells (4-connected
moves between cell centres).
"""

from __future__ import annotations

import os
import re
import secrets
from collections import deque
from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

WALL, FREE, START, GOAL = "#", ".", "S", "G"
_NAME_COMMENT = re.compile(r"^;\s*name:\s*(\S.*)$")
SYMBOLS = frozenset(WALL + FREE + START + GOAL)
MAX_SIDE = 44
"""The most cells a layout may have per side (wall fence included): the largest the maze environments run at
their 4 m cells — MuJoCo refuses a top camera whose view (44 × 4 m, 2 % margin) passes 180 m. Checked first
by :func:`validate`, so an oversized file fails at once, naming it, instead of in the environment."""


class MazeError(ValueError):
    """A layout that cannot be used; the message names the layout, line and column."""

    def __init__(self, message: str, *, source: str = "<maze>", layout: int | None = None,
                 line: int | None = None, column: int | None = None) -> None:
        where = [source]
        if layout is not None:
            where.append(f"layout {layout}")
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(f"{', '.join(where)}: {message}")
        self.message = message  # without the location prefix
        self.source, self.layout, self.line, self.column = source, layout, line, column


@dataclass(frozen=True)
class Layout:
    """A rectangular maze: ``rows[0]`` is the north row, ``rows[i][j]`` the cell in row i, column j."""

    rows: tuple[str, ...]
    name: str = ""

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    @property
    def n_cols(self) -> int:
        return len(self.rows[0])

    @property
    def shape(self) -> tuple[int, int]:
        return self.n_rows, self.n_cols

    def find(self, symbol: str) -> list[tuple[int, int]]:
        """All (row, col) cells holding ``symbol``."""
        return [(i, j) for i, row in enumerate(self.rows) for j, c in enumerate(row) if c == symbol]

    @property
    def start(self) -> tuple[int, int]:
        return self.find(START)[0]

    @property
    def goal(self) -> tuple[int, int]:
        return self.find(GOAL)[0]

    def is_free(self, row: int, col: int) -> bool:
        """True for any non-wall cell inside the layout (start and goal are free)."""
        return 0 <= row < self.n_rows and 0 <= col < self.n_cols and self.rows[row][col] != WALL

    def free_cells(self) -> list[tuple[int, int]]:
        return [(i, j) for i in range(self.n_rows) for j in range(self.n_cols) if self.is_free(i, j)]

    def cell_distances(self, source: tuple[int, int]) -> dict[tuple[int, int], int]:
        """4-connected BFS distance (in cell moves) from ``source`` to every reachable free cell."""
        dist = {source: 0}
        queue = deque([source])
        while queue:
            i, j = queue.popleft()
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                nxt = (i + di, j + dj)
                if nxt not in dist and self.is_free(*nxt):
                    dist[nxt] = dist[(i, j)] + 1
                    queue.append(nxt)
        return dist

    def path_length(self) -> int | None:
        """Shortest start→goal path in cell moves, or None if the goal is unreachable."""
        return self.cell_distances(self.start).get(self.goal)

    def with_start_goal(self, start: tuple[int, int], goal: tuple[int, int], name: str = "") -> Layout:
        """The same walls with start and goal moved (both must be free cells)."""
        grid = [[FREE if c in (START, GOAL) else c for c in row] for row in self.rows]
        for (i, j), sym in ((start, START), (goal, GOAL)):
            if grid[i][j] == WALL:
                raise MazeError(f"cell ({i}, {j}) is a wall, cannot hold {sym!r}", source=name or self.name)
            grid[i][j] = sym
        return validate(Layout(tuple("".join(r) for r in grid), name or self.name))

    def padded(self, cells: int) -> Layout:
        """The same layout inside a ring of ``cells`` free cells on every side (start and goal kept), e.g.
        the free table around the arm's grid; the centre, and so every cell's world position, is unchanged."""
        if int(cells) != cells or cells < 0:
            raise ValueError(f"padding must be a whole number of cells >= 0, got {cells!r}")
        k = int(cells)
        if k == 0:
            return self
        ring = FREE * (self.n_cols + 2 * k)
        rows = [ring] * k + [FREE * k + row + FREE * k for row in self.rows] + [ring] * k
        return Layout(tuple(rows), self.name)

    def to_text(self) -> str:
        """The layout in the ``.maze`` text format (no trailing blank line)."""
        return "\n".join(self.rows)

    # --- world geometry: origin at the maze centre, +y north, +x east -------------------------
    def cell_center(self, row: int, col: int, cell_size: float) -> tuple[float, float]:
        """World (x, y) in metres of the centre of cell (row, col)."""
        x = (col + 0.5) * cell_size - self.n_cols * cell_size / 2
        y = self.n_rows * cell_size / 2 - (row + 0.5) * cell_size
        return x, y

    def world_to_cell(self, x: float, y: float, cell_size: float) -> tuple[int, int]:
        """(row, col) of the cell containing world point (x, y); may lie outside the layout."""
        col = int((x + self.n_cols * cell_size / 2) // cell_size)
        row = int((self.n_rows * cell_size / 2 - y) // cell_size)
        return row, col

    def extent(self, cell_size: float) -> tuple[float, float]:
        """Half width and half height of the maze in metres."""
        return self.n_cols * cell_size / 2, self.n_rows * cell_size / 2


def grid_problem(rows: Sequence[str]) -> tuple[int, int, str] | None:
    """The first reason ``rows`` are not a rectangular grid of known symbols, as (row, column, message)
    (0-based), or None. The one grid check: :func:`validate` and the REST server (``hide.server.models``) use it."""
    width = len(rows[0]) if rows else 0
    for i, row in enumerate(rows):
        if len(row) != width:
            return i, min(len(row), width), f"ragged row: {len(row)} cells, the first row has {width}"
        for j, c in enumerate(row):
            if c not in SYMBOLS:
                return i, j, f"unknown symbol {c!r} (expected one of '#', '.', 'S', 'G')"
    return None


def validate(layout: Layout, *, source: str = "<maze>", index: int | None = None,
             first_line: int = 1, line_numbers: Sequence[int] | None = None) -> Layout:
    """Check a layout and return it; raise :class:`MazeError` naming line and column otherwise.

    ``line_numbers[i]`` is the file line of row ``i`` (needed when comment lines sit inside a
    layout); without it, row ``i`` is taken to be on line ``first_line + i``.
    """
    if not layout.rows:
        raise MazeError("empty layout", source=source, layout=index)
    rows, cols = len(layout.rows), max(len(r) for r in layout.rows)
    if max(rows, cols) > MAX_SIDE:
        raise MazeError(f"the layout is {rows}×{cols} cells; at most {MAX_SIDE}×{MAX_SIDE} are supported (the maze "
                        f"environments' limit at 4 m cells)", source=source, layout=index,
                        line=line_numbers[0] if line_numbers else first_line, column=1)

    def line_of(i: int) -> int:
        return line_numbers[i] if line_numbers is not None else first_line + i

    problem = grid_problem(layout.rows)
    if problem is not None:
        i, j, message = problem
        raise MazeError(message, source=source, layout=index, line=line_of(i), column=j + 1)
    for sym, label in ((START, "start"), (GOAL, "goal")):
        cells = layout.find(sym)
        if not cells:
            # Nothing to point at: name the layout's first line so the user finds the block.
            raise MazeError(f"no {label} ({sym!r}) in the layout", source=source, layout=index,
                            line=line_of(0), column=1)
        if len(cells) > 1:
            (i, j) = cells[1]
            raise MazeError(f"more than one {label} ({sym!r}): {len(cells)} found", source=source,
                            layout=index, line=line_of(i), column=j + 1)
    if layout.path_length() is None:
        gi, gj = layout.goal
        raise MazeError("the goal is unreachable from the start", source=source, layout=index,
                        line=line_of(gi), column=gj + 1)
    return layout


def parse_maze_text(text: str, source: str = "<maze>") -> list[Layout]:
    """Parse every layout of a ``.maze`` text; raise :class:`MazeError` on the first bad one."""
    layouts: list[Layout] = []
    block: list[str] = []
    block_lines: list[int] = []
    pending_name: str | None = None

    def flush() -> None:
        nonlocal pending_name
        if block:
            index = len(layouts)
            name = pending_name or f"{Path(source).stem}[{index}]"
            layouts.append(validate(Layout(tuple(block), name), source=source, index=index,
                                    first_line=block_lines[0], line_numbers=list(block_lines)))
            block.clear()
            block_lines.clear()
            pending_name = None

    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip("\r\n").rstrip()
        if line.startswith(";"):
            # Optional convention: "; name: <name>" just before a layout names it.
            named = _NAME_COMMENT.match(line)
            if named and not block:
                pending_name = named.group(1).strip()
            continue
        if not line:
            flush()
            continue
        block.append(line)
        block_lines.append(lineno)
    flush()
    if not layouts:
        raise MazeError("no layout found", source=source)
    return layouts


def load_maze_file(path: str | Path) -> list[Layout]:
    """Read a ``.maze`` file."""
    path = Path(path)
    return parse_maze_text(read_text_file(path), source=str(path))


def read_text_file(path: str | Path) -> str:
    """A layout file's text; :class:`MazeError` naming the file if it is not UTF-8 text (a binary file)."""
    path = Path(path)
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise MazeError(f"not a text file (byte {exc.start} is not UTF-8): expected a .maze text or maze_map "
                        "JSON", source=str(path), line=line) from None
    if "\x00" in text:
        raise MazeError("not a text file (it holds NUL bytes): expected a .maze text or maze_map JSON",
                        source=str(path), line=text.count("\n", 0, text.index("\x00")) + 1)
    return text


def write_maze_file(path: str | Path, layouts: Iterable[Layout], header: str = "",
                    names: bool = False) -> None:
    """Write layouts to a ``.maze`` file atomically (temp file + rename).

    With ``names=True`` each layout is preceded by a ``; name: ...`` comment so that reading the
    file back restores the names.
    """
    path = Path(path)
    lines = [f"; {h}" if h else ";" for h in header.splitlines()] if header else []
    blocks = [(f"; name: {layout.name}\n" if names and layout.name else "") + layout.to_text()
              for layout in layouts]
    text = "\n".join(lines) + ("\n" if lines else "") + "\n\n".join(blocks) + "\n"
    # A unique temp file in the target folder: concurrent writers never share it, and the final
    # rename stays on one file system (atomic). os.open with 0o666 keeps the user's umask (mkstemp
    # would make the file private, 0o600).
    tmp_name = str(path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"))
    fd = os.open(tmp_name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def _maze_map_rows(maze_map: Sequence[Sequence[object]], name: str) -> list[str]:
    """A Gymnasium-Robotics ``maze_map`` as rows of ``#``, ``.``, ``S`` (``"r"``), ``G`` (``"g"``), ``c``."""
    symbols = {1: WALL, 0: FREE, "r": START, "g": GOAL, "c": "c", "1": WALL, "0": FREE}
    if hasattr(maze_map, "tolist"):  # a numpy array
        maze_map = maze_map.tolist()
    if isinstance(maze_map, str | bytes) or not isinstance(maze_map, Sequence) or not maze_map:
        raise MazeError("maze_map must be a non-empty list of rows", source=name)
    rows = []
    for i, row in enumerate(maze_map):
        if isinstance(row, str | bytes) or not isinstance(row, Sequence):
            raise MazeError(f"maze_map row must be a list, got {row!r}", source=name, line=i + 1)
        out = []
        for j, cell in enumerate(row):
            if isinstance(cell, bool) or not isinstance(cell, Hashable) or cell not in symbols:
                raise MazeError(f"unknown maze_map entry {cell!r} (expected 1, 0, 'r', 'g' or 'c')",
                                source=name, line=i + 1, column=j + 1)
            out.append(symbols[cell])
        rows.append("".join(out))
    return rows


def from_maze_map(maze_map: Sequence[Sequence[object]], name: str = "maze_map") -> Layout:
    """Convert a Gymnasium-Robotics ``maze_map`` (1 wall, 0 free, "r" reset, "g" goal, "c" either).

    Gymnasium-Robotics lists its rows north first, like our text format. Errors name the map row as
    ``line`` and the entry as ``column`` (both from 1). This gives the map's *first* episode (a layout has
    one start and one goal): the first reset candidate (``"r"``, else ``"c"``, else the first free cell) and
    the first goal candidate other than it (``"g"``, else ``"c"``, else the last free cell).
    :func:`maze_map_layouts` gives one layout per goal candidate (the ``*_DIVERSE_G``/``_GR`` maps).
    """
    return maze_map_layouts(maze_map, name, limit=1)[0]


def maze_map_layouts(maze_map: Sequence[Sequence[object]], name: str = "maze_map",
                     limit: int | None = None) -> list[Layout]:
    """Every goal of a Gymnasium-Robotics ``maze_map``: one layout per goal candidate (``"g"`` cells, or
    ``"c"`` cells when there are none), in row-major order, each starting from the first reset candidate
    (``"r"``, else ``"c"``) that is not that goal. Maps without candidates take the first free cell as the
    start and the last as the goal. Names: ``name`` for a single layout, ``name[k]`` for several."""
    rows = _maze_map_rows(maze_map, name)
    cells = [(i, j, c) for i, r in enumerate(rows) for j, c in enumerate(r)]
    free = [(i, j) for i, j, c in cells if c != WALL]
    if len(free) < 2:
        raise MazeError("maze_map has fewer than two free cells", source=name)
    resets = [(i, j) for i, j, c in cells if c == START] or [(i, j) for i, j, c in cells if c == "c"] or free[:1]
    goals = [(i, j) for i, j, c in cells if c == GOAL] or [(i, j) for i, j, c in cells if c == "c"] or free[-1:]
    walls = [[WALL if c == WALL else FREE for c in r] for r in rows]
    pairs = []
    for goal in goals:
        start = next((s for s in resets if s != goal), None)
        if start is not None:
            pairs.append((start, goal))
    if not pairs:
        raise MazeError("maze_map has no reset cell apart from its goal cell", source=name)
    pairs = pairs[:limit] if limit is not None else pairs
    out = []
    for k, ((si, sj), (gi, gj)) in enumerate(pairs):
        grid = [list(r) for r in walls]
        grid[si][sj], grid[gi][gj] = START, GOAL
        label = name if len(pairs) == 1 else f"{name}[{k}]"
        out.append(validate(Layout(tuple("".join(r) for r in grid), label), source=label))
    return out
