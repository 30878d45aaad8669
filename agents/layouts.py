"""The paper's maze suites as :class:`~hide.agents.maze.Layout`\\ s, bundled as ``.maze`` files.

Suites (``SUITES[suite][variant]``), cell size 4 m, world origin at the maze centre, +y north:

* ``simple`` (5×5 cells, the reference's ``Maze``): ``training`` start (−4, −4), goal (−4, +4).
* ``complex`` (6×6 cells, the reference's ``Wall``): ``training`` start (−6, +6), goal (+2, +6).

Variants, all derived from ``training`` by the transforms below (the bundled files are checked
against these constructions by the tests):

* ``backward``: start and goal swapped (paper: "Maze Backward").
* ``flipped``: the paper's "mirrored training environment", as the reference code builds it —
  simple: mirrored in x (columns reversed), start/goal *not* swapped, start (+4, −4), goal (+4, +4);
  complex: mirrored in y (rows reversed) **and** start/goal swapped, start (+2, −6), goal (−6, −6).
* ``rotated``: the paper's "Maze Rotated 90°", which the reference code lacks. We rotate the
  training layout **90° clockwise** seen from above: world (x, y) → (y, −x). Simple: start (−4, +4),
  goal (+4, +4); complex: start (+6, +6), goal (+6, −2).

Orientation note: the reference lists rows with ``i = 0`` the *smallest* y (south); our text format
lists the north row first, so our rows are the reference rows reversed.

Other bundled sets: ``complex-random.maze`` (the paper's "Maze Random", 500 layouts made by
:mod:`hide.agents.generator`; see its header) and ``scaling.maze`` (:func:`scaling_series`).
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from hide.agents.maze import (
    GOAL,
    START,
    Layout,
    MazeError,
    load_maze_file,
    maze_map_layouts,
    parse_maze_text,
    read_text_file,
    validate,
    write_maze_file,
)

VARIANTS: tuple[str, ...] = ("training", "backward", "flipped", "rotated")

# The training layouts, north row first (reference rows reversed, see the module docstring).
SIMPLE_TRAINING = Layout(("#####",
                          "#G..#",
                          "###.#",
                          "#S..#",
                          "#####"), "simple-training")
COMPLEX_TRAINING = Layout(("######",
                           "#S#G.#",
                           "#.##.#",
                           "#..#.#",
                           "#....#",
                           "######"), "complex-training")

# Scaling study: nominal increase of the complex maze's size (%) -> interior side in cells.
# "Size" is the free interior floor area (the part of the maze the agent moves in), 4×4 cells in the
# complex maze. Square interiors of side 5/6/7/8 give +56/+125/+206/+300 % — the nearest squares to
# the nominal +50/+100/+200/+300 %, and the same outer sizes (7×7 … 10×10) as the reference's
# WallBig/Bigger/Biggest/Giant scaling mazes.
SCALING_INTERIOR: dict[int, int] = {50: 5, 100: 6, 200: 7, 300: 8}

_BUNDLED = ("simple", "complex", "complex-random", "scaling")


# --- transforms ---------------------------------------------------------------------------------
def swap_start_goal(layout: Layout, name: str = "") -> Layout:
    """The same walls with start and goal exchanged."""
    return layout.with_start_goal(layout.goal, layout.start, name=name or layout.name)


def mirror_x(layout: Layout, name: str = "") -> Layout:
    """Mirror in x (east ↔ west): every row reversed; world (x, y) → (−x, y)."""
    return validate(Layout(tuple(row[::-1] for row in layout.rows), name or layout.name))


def mirror_y(layout: Layout, name: str = "") -> Layout:
    """Mirror in y (north ↔ south): the row order reversed; world (x, y) → (x, −y)."""
    return validate(Layout(tuple(reversed(layout.rows)), name or layout.name))


def rotate_cw(layout: Layout, name: str = "") -> Layout:
    """Rotate 90° clockwise seen from above: world (x, y) → (y, −x); an R×C layout becomes C×R.

    New row ``i`` is old column ``i`` read from the south row up to the north row.
    """
    rows = tuple("".join(layout.rows[r][i] for r in reversed(range(layout.n_rows)))
                 for i in range(layout.n_cols))
    return validate(Layout(rows, name or layout.name))


def derive_suite(training: Layout, suite: str, flipped: str) -> dict[str, Layout]:
    """All four variants of a suite from its training layout.

    ``flipped`` is ``"x"`` (mirror in x, as the reference's simple ``MazeFlipped``) or
    ``"y+swap"`` (mirror in y and swap start/goal, as the reference's complex ``WallTestFlipped``).
    """
    if flipped == "x":
        flip = mirror_x(training, f"{suite}-flipped")
    elif flipped == "y+swap":
        flip = swap_start_goal(mirror_y(training), f"{suite}-flipped")
    else:
        raise ValueError(f"unknown flip {flipped!r} (expected 'x' or 'y+swap')")
    return {
        "training": Layout(training.rows, f"{suite}-training"),
        "backward": swap_start_goal(training, f"{suite}-backward"),
        "flipped": flip,
        "rotated": rotate_cw(training, f"{suite}-rotated"),
    }


def scaled_complex(interior: int, name: str = "") -> Layout:
    """The complex training maze grown to an ``interior × interior`` free area (plus the wall fence).

    The complex maze's obstacle is a diagonal staircase wedge running from the north wall (just
    east of S) to one cell short of the south and east walls: wall cells ``(k, k)`` for
    ``k = 1 … n−2`` and ``(k, k+1)`` for ``k = 0 … n−3`` in interior coordinates (row 0 north).
    We keep that shape at every size: S in the north-west interior corner, G in the north row just
    west of the east corridor, so the path runs down the west side, along the south corridor, up
    the east corridor and back west to G: ``3n − 2`` cell moves. ``interior = 4`` reproduces
    :data:`COMPLEX_TRAINING` exactly. The wedge is 4-connected, so there are no diagonal leaks.
    """
    n = interior
    if n < 4:
        raise ValueError(f"interior must be >= 4 cells, got {interior}")
    grid = [["." for _ in range(n)] for _ in range(n)]
    for k in range(1, n - 1):
        grid[k][k] = "#"
    for k in range(0, n - 2):
        grid[k][k + 1] = "#"
    grid[0][0] = START
    grid[0][n - 2] = GOAL
    rows = ["#" * (n + 2)] + ["#" + "".join(r) + "#" for r in grid] + ["#" * (n + 2)]
    return validate(Layout(tuple(rows), name or f"complex-{n + 2}x{n + 2}"))


def build_scaling_series() -> list[Layout]:
    """The scaling study built from :func:`scaled_complex` (what ``scaling.maze`` holds)."""
    return [scaled_complex(n, f"complex-scale+{pct}") for pct, n in SCALING_INTERIOR.items()]


def build_suites() -> dict[str, dict[str, Layout]]:
    """The suites built from the training layouts (what ``simple.maze``/``complex.maze`` hold)."""
    return {"simple": derive_suite(SIMPLE_TRAINING, "simple", flipped="x"),
            "complex": derive_suite(COMPLEX_TRAINING, "complex", flipped="y+swap")}


# --- bundled files --------------------------------------------------------------------------------
def suite_file(name: str) -> Path:
    """Path of a bundled layout file: ``simple``, ``complex``, ``complex-random`` or ``scaling``
    (``.maze`` suffix optional)."""
    stem = name[:-5] if name.endswith(".maze") else name
    if stem not in _BUNDLED:
        raise KeyError(f"unknown bundled maze file {name!r}; valid: {', '.join(_BUNDLED)}")
    resource = resources.files(__package__).joinpath("data", f"{stem}.maze")  # this package: hide.agents
    # The package is installed from a directory (not a zip), so the resource is a real file.
    path = Path(str(resource))
    if not path.is_file():
        raise FileNotFoundError(f"bundled maze file missing: {path}")
    return path


def bundled_mazes() -> dict[str, Path]:
    """Every bundled layout file by name: ``complex``, ``random-8x8``, …, and the validation twins as
    ``validation/random-8x8`` (the files of ``agents/data/``, shipped as package data)."""
    data = Path(str(resources.files(__package__).joinpath("data")))
    found = {p.stem: p for p in sorted(data.glob("*.maze"))}
    found.update({f"validation/{p.stem}": p for p in sorted((data / "validation").glob("*.maze"))})
    return found


def maze_file(name: str | Path) -> Path:
    """``name`` itself if it is a file, else the bundled layout file of that name (``.maze`` optional):
    ``maze_file("complex")`` is the bundled ``complex.maze`` from any directory. :class:`FileNotFoundError`
    naming the bundled names otherwise."""
    path = Path(name)
    if path.is_file():
        return path
    stem = str(name)[:-5] if str(name).endswith(".maze") else str(name)
    bundled = bundled_mazes()
    if stem in bundled and not path.exists():
        return bundled[stem]
    raise FileNotFoundError(f"{name}: no such file; bundled mazes by name: {', '.join(bundled)}")


def load_bundled(name: str) -> list[Layout]:
    """All layouts of a bundled file (see :func:`suite_file`)."""
    return load_maze_file(suite_file(name))


def _load_suite(suite: str) -> dict[str, Layout]:
    layouts = load_bundled(suite)
    if len(layouts) != len(VARIANTS):
        raise MazeError(f"expected {len(VARIANTS)} layouts ({', '.join(VARIANTS)}), found {len(layouts)}",
                        source=str(suite_file(suite)))
    return dict(zip(VARIANTS, layouts, strict=True))


SUITES: dict[str, dict[str, Layout]] = {suite: _load_suite(suite) for suite in ("simple", "complex")}


def get_layout(suite: str, variant: str) -> Layout:
    """One layout of the paper's suite, e.g. ``get_layout("complex", "flipped")``."""
    if suite not in SUITES:
        raise KeyError(f"unknown maze suite {suite!r}; valid: {', '.join(SUITES)}")
    if variant not in SUITES[suite]:
        raise KeyError(f"unknown variant {variant!r} of suite {suite!r}; valid: {', '.join(SUITES[suite])}")
    return SUITES[suite][variant]


@lru_cache(maxsize=1)
def _random_set() -> tuple[Layout, ...]:
    return tuple(load_bundled("complex-random"))


def complex_random() -> list[Layout]:
    """The paper's "Maze Random": the bundled 500 generated 6×6 layouts (``complex-random.maze``)."""
    return list(_random_set())


def scaling_series() -> list[Layout]:
    """The scaling study: the complex maze at +50, +100, +200, +300 % size (``scaling.maze``).

    See :data:`SCALING_INTERIOR` and :func:`scaled_complex` for the construction.
    """
    return load_bundled("scaling")


# --- reading any layout file ---------------------------------------------------------------------
def read_layouts(path: str | Path, map_cell: float = 1.0) -> list[Layout]:
    """Read a ``.maze`` file, or a Gymnasium-Robotics ``maze_map`` JSON file (``.json``).

    The JSON may hold one map (a list of rows), a list of maps, or an object with a ``"maze_map"``
    key (one map) or ``"maze_maps"`` (several); a map with several goal candidates (the
    ``*_DIVERSE_G``/``_GR`` maps) gives one layout per goal (:func:`hide.agents.maze.maze_map_layouts`).
    Outside maps (:mod:`hide.agents.external_maps`): a ROS ``map_server`` YAML (``.yaml``/``.yml``) or an
    ``OccupancyGrid`` JSON (an object with ``data`` and ``info``) becomes one layout of ``map_cell``
    map metres per cell (:func:`hide.agents.external_maps.map_layout`).
    Raises :class:`MazeError` on any bad content.
    """
    from hide.agents.external_maps import is_occupancy_grid, map_layout, occupancy_grid_from_dict, read_map_layouts

    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        return read_map_layouts(path, map_cell)
    if path.suffix.lower() != ".json":
        return load_maze_file(path)
    text = read_text_file(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MazeError(f"invalid JSON: {exc.msg}", source=str(path), line=exc.lineno,
                        column=exc.colno) from exc
    if is_occupancy_grid(data):
        return [map_layout(occupancy_grid_from_dict(data, path.stem, str(path)), map_cell)]
    if isinstance(data, dict):
        if "maze_map" in data:
            maps = [data["maze_map"]]
        elif "maze_maps" in data:
            maps = data["maze_maps"]
        else:
            raise MazeError(f"JSON object needs a 'maze_map' or 'maze_maps' key, has {sorted(data)}",
                            source=str(path))
    elif isinstance(data, list) and data and all(isinstance(r, list) for r in data) \
            and all(r and all(isinstance(c, list) for c in r) for r in data):
        maps = data  # a list of maps (each a list of rows)
    else:
        maps = [data]
    if not isinstance(maps, list) or not maps:
        raise MazeError("no maze_map found", source=str(path))
    out = []
    for k, m in enumerate(maps):
        name = path.stem if len(maps) == 1 else f"{path.stem}[{k}]"
        try:
            out.extend(maze_map_layouts(m, name=name))
        except MazeError as exc:
            # Re-raise with the file and map index in front (maze_map_layouts only knows the name).
            raise MazeError(exc.message, source=str(path), layout=k,
                            line=exc.line, column=exc.column) from exc
    return out


def write_bundled_files(folder: str | Path) -> list[Path]:
    """(Re)write ``simple.maze``, ``complex.maze`` and ``scaling.maze`` from the constructions above.

    Maintenance helper: the shipped files are what this writes (checked by the tests). The random
    set is written by ``hide maze random`` (command in its header).
    """
    folder = Path(folder)
    header = {
        "simple": "HiDe simple maze (5x5 cells, 4 m each). Variants: training, backward,\n"
                  "flipped (mirrored in x), rotated (90 deg clockwise). North row first.\n"
                  "Written by hide.agents.layouts.write_bundled_files().",
        "complex": "HiDe complex maze (6x6 cells, 4 m each). Variants: training, backward,\n"
                   "flipped (mirrored in y and start/goal swapped, as the reference code does),\n"
                   "rotated (90 deg clockwise). North row first.\n"
                   "Written by hide.agents.layouts.write_bundled_files().",
        "scaling": "Scaling study: the complex maze with its 4x4 interior grown to 5x5, 6x6, 7x7, 8x8\n"
                   "(+56/+125/+206/+300 % floor area; nominal +50/+100/+200/+300 %), same diagonal\n"
                   "wedge, S in the north-west corner, G in the north row west of the east corridor.\n"
                   "Written by hide.agents.layouts.write_bundled_files().",
    }
    suites = build_suites()
    written = []
    for stem, layouts in (("simple", list(suites["simple"].values())),
                          ("complex", list(suites["complex"].values())),
                          ("scaling", build_scaling_series())):
        path = folder / f"{stem}.maze"
        write_maze_file(path, layouts, header=header[stem], names=True)
        written.append(path)
    return written


def parse_layout(text: str, name: str = "<text>") -> Layout:
    """Parse exactly one layout from ``.maze`` text."""
    layouts = parse_maze_text(text, source=name)
    if len(layouts) != 1:
        raise MazeError(f"expected one layout, found {len(layouts)}", source=name)
    return layouts[0]
