"""`hide maze …`: check layout files, generate random layouts, draw a layout."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from hide.agents.maze import Layout, MazeError, write_maze_file

maze_app = typer.Typer(help="Maze layouts: validate .maze / maze_map JSON files, generate random sets, draw.",
                       no_args_is_help=True)


def _fail(message: str, as_json: bool) -> None:
    """Report an error (JSON on stdout with --json, text on stderr otherwise) and exit 1."""
    if as_json:
        typer.echo(json.dumps({"ok": False, "error": message, "layouts": 0}))
    else:
        Console(stderr=True).print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1)


def _read(path: Path, as_json: bool = False) -> list[Layout]:
    # Imported here so `hide --help` does not load the bundled suites.
    from hide.agents.layouts import maze_file, read_layouts

    try:
        path = maze_file(path)
    except FileNotFoundError as exc:
        _fail(str(exc), as_json)
    try:
        return read_layouts(path)
    except MazeError as exc:
        _fail(str(exc), as_json)
    except (OSError, UnicodeDecodeError) as exc:
        _fail(f"{path}: cannot read: {exc}", as_json)
    raise AssertionError("unreachable")


def _describe(index: int, layout: Layout, cell_size: float) -> dict:
    return {
        "index": index,
        "name": layout.name,
        "rows": layout.n_rows,
        "cols": layout.n_cols,
        "start": list(layout.start),
        "goal": list(layout.goal),
        "start_xy": list(layout.cell_center(*layout.start, cell_size)),
        "goal_xy": list(layout.cell_center(*layout.goal, cell_size)),
        "path_length": layout.path_length(),
        "free_cells": len(layout.free_cells()),
    }


@maze_app.command("check")
def check(
    file: Annotated[Path, typer.Argument(help=".maze file, or Gymnasium-Robotics maze_map JSON (.json)")],
    as_json: Annotated[bool, typer.Option("--json", help="print a JSON summary instead of a table")] = False,
    cell_size: Annotated[float, typer.Option(help="cell size in metres for the world positions")] = 4.0,
) -> None:
    """Validate a layout file and list its layouts (size, start, goal, shortest path)."""
    layouts = _read(file, as_json)
    items = [_describe(i, lay, cell_size) for i, lay in enumerate(layouts)]
    lengths = [it["path_length"] for it in items]
    if as_json:
        typer.echo(json.dumps({"ok": True, "file": str(file), "layouts": len(layouts), "cell_size": cell_size,
                               "path_length": {"min": min(lengths), "max": max(lengths),
                                               "mean": sum(lengths) / len(lengths)},
                               "items": items}))
        return
    from rich import box

    table = Table(title=f"{file} — {len(layouts)} layout(s) OK; start → goal as cells (row, col) and as world "
                        f"xy (m, {cell_size:g} m cells); path in moves", title_justify="left", box=box.SIMPLE_HEAD,
                  pad_edge=False)
    table.add_column("index", justify="right")
    table.add_column("name", overflow="fold", min_width=max([4, *(len(it["name"]) for it in items)]))
    for col in ("size", "cells", "xy (m)", "path"):
        table.add_column(col, justify="right", no_wrap=True)
    for it in items:
        table.add_row(str(it["index"]), it["name"], f"{it['rows']}×{it['cols']}",
                      "({}, {}) → ".format(*it["start"]) + "({}, {})".format(*it["goal"]),
                      "({:+g}, {:+g}) → ".format(*it["start_xy"]) + "({:+g}, {:+g})".format(*it["goal_xy"]),
                      str(it["path_length"]))
    Console().print(table)


@maze_app.command("random")
def random_cmd(
    count: Annotated[int, typer.Option("--count", min=1, help="number of layouts")],
    seed: Annotated[int, typer.Option("--seed", help="seed of numpy.random.default_rng")],
    out: Annotated[Path, typer.Option("--out", help="the .maze file to write (atomically)")],
    size: Annotated[int, typer.Option("--size", help="side in cells, wall fence included")] = 6,
    p_free: Annotated[float, typer.Option("--p-free", help="chance that an interior cell is free")] = 0.8,
    min_distance: Annotated[int, typer.Option("--min-distance", help="minimum BFS distance (moves + 1)")] = 3,
) -> None:
    """Generate seeded random layouts (the paper's "Maze Random") into a .maze file."""
    from hide.agents.generator import random_header, random_layouts

    try:
        layouts = random_layouts(count, seed, size=size, p_free=p_free, min_distance=min_distance)
    except (ValueError, RuntimeError) as exc:
        _fail(str(exc), False)
    if not out.parent.is_dir():
        _fail(f"{out.parent}: no such folder", False)
    write_maze_file(out, layouts, header=random_header(count, seed, size, p_free, min_distance, out.name))
    lengths = [lay.path_length() for lay in layouts]
    typer.echo(f"wrote {count} layouts to {out} (path length {min(lengths)}–{max(lengths)} moves, "
               f"mean {sum(lengths) / len(lengths):.2f})")


@maze_app.command("show")
def show(
    file: Annotated[Path, typer.Argument(help=".maze or maze_map JSON file")],
    out: Annotated[Path, typer.Option("--out", help="image to write (.png, .svg, .pdf)")],
    index: Annotated[int, typer.Option("--index", help="which layout of the file")] = 0,
    cell_size: Annotated[float, typer.Option(help="cell size in metres (axis units)")] = 4.0,
    path: Annotated[bool, typer.Option(help="draw the shortest start→goal cell path")] = True,
) -> None:
    """Draw one layout top-down in world coordinates (north up) with start, goal and shortest path."""
    layouts = _read(file)
    if not 0 <= index < len(layouts):
        _fail(f"--index {index} out of range: {file} has {len(layouts)} layout(s)", False)
    layout = layouts[index]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hide.agents.grid import occupancy

    hx, hy = layout.extent(cell_size)
    fig, ax = plt.subplots(figsize=(max(3.0, layout.n_cols * 0.6), max(3.0, layout.n_rows * 0.6)))
    # Image row 0 is north; extent maps it onto the world frame so the axes read metres.
    ax.imshow(occupancy(layout, 1), cmap="gray", vmin=0, vmax=1, extent=(-hx, hx, -hy, hy),
              interpolation="nearest")
    if path:
        cells = _shortest_path(layout)
        xy = [layout.cell_center(i, j, cell_size) for i, j in cells]
        ax.plot([p[0] for p in xy], [p[1] for p in xy], "-", color="tab:blue", lw=2, alpha=0.7)
    for cell, color, label in ((layout.start, "tab:green", "start"), (layout.goal, "tab:red", "goal")):
        x, y = layout.cell_center(*cell, cell_size)
        ax.plot(x, y, "o", color=color, ms=10, label=f"{label} ({x:+g}, {y:+g})")
    ax.set_title(layout.name)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize="small")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    typer.echo(f"wrote {out}")


def _shortest_path(layout: Layout) -> list[tuple[int, int]]:
    """Cells of one shortest 4-connected start→goal path (walk back down the BFS distances)."""
    dist = layout.cell_distances(layout.start)
    cell = layout.goal
    cells = [cell]
    while cell != layout.start:
        i, j = cell
        cell = next(n for n in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1))
                    if dist.get(n) == dist[cell] - 1)
        cells.append(cell)
    return cells[::-1]


@maze_app.command("sets")
def sets_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
) -> None:
    """The named evaluation sets (``hide report --sets``): source, step cap, episodes per split, and the share of
    layouts whose goal is in straight line of sight from the start (where no planning is needed)."""
    from hide.agents.eval_sets import EVAL_SETS, SPLITS, line_of_sight_share

    rows = []
    for name, eval_set in EVAL_SETS.items():
        row = {"set": name, "source": eval_set.source, "max_steps": eval_set.max_steps,
               "description": eval_set.description}
        for split in SPLITS:
            layouts = eval_set.layouts(split)  # type: ignore[arg-type]
            row[split] = {"layouts": len(layouts), "episodes": eval_set.episodes(split),  # type: ignore[arg-type]
                          "first_seed": eval_set.seed(split),  # type: ignore[arg-type]
                          "line_of_sight": round(line_of_sight_share(layouts), 3)}
        rows.append(row)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table(title="evaluation sets (test | validation)")
    for col in ("set", "episodes", "goal in sight of the start", "step cap", "what"):
        table.add_column(col)
    for r in rows:
        t, v = r["test"], r["validation"]
        table.add_row(r["set"], f"{t['episodes']} | {v['episodes']}",
                      f"{100 * t['line_of_sight']:.1f} % | {100 * v['line_of_sight']:.1f} %", str(r["max_steps"]),
                      r["description"])
    Console().print(table)


def register(app: typer.Typer) -> None:
    """Add the ``maze`` command group to the app."""
    app.add_typer(maze_app, name="maze")
