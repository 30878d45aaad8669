"""The window and the value maps of ball planners, measured and drawn (research/learning.md).

* ``sigma`` — Σ (and, for a planner with a learned reachability map, the second moment of that map) at every
  free cell centre of the first ``--layouts`` validation layouts of ``random-8x8``, goal = the layout's goal,
  split by surroundings: **corridor** (a cell with walls on two opposite sides and free cells on the other two)
  and **open** (all 8 neighbouring cells free). Reports the median of Σ's large eigenvalue per class and their
  ratio (open / corridor; issue #19's window target: >= 2), and the same for the small eigenvalue (across a
  corridor).
* ``--field K`` — every planner's Σ (an ellipse of half-axes ½σ) at every free cell of one validation layout,
  side by side.
* pictures — value map, window and subgoal (``hide.planners.plots.plot_plan``) at a position next to a wall, for each
  planner given (with and without the mask: the published planner both ways, the learned one).

    python scripts/learn_figures.py --planner "published=planner/ball@2" \
        --planner "published, no mask=planner/ball@2?line_of_sight=false" \
        --planner "learned reach (s0)=run:runs/learn-reach-s0" --out results/learn/figures
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np


def load_planner(spec: str) -> Any:
    """``planner/NAME@V`` (registry) or ``run:PATH`` (a run's exported planner), either followed by
    ``?FIELD=VALUE&…`` (a ``PlannerConfig`` field that leaves the weights' shapes alone, e.g.
    ``line_of_sight=false`` or ``value_gate=none``: the same weights, that option changed)."""
    from hide.configs import parse_field_value
    from hide.planners.planner import HiDePlanner, PlannerConfig
    from hide.registry import Registry

    ref, _, query = spec.partition("?")
    if ref.startswith("run:"):
        from hide.comparison import load_run_agent

        planner = load_run_agent(Path(ref[4:]))[0].planner
    else:
        planner = Registry().load_layer(ref, kind="planner")
    if query:
        changes: dict[str, Any] = {}
        for item in query.split("&"):
            key, _, value = item.partition("=")
            try:
                changes[key] = parse_field_value(PlannerConfig, key, value)
            except ValueError as err:
                raise SystemExit(f"{spec}: {err}") from None
        other = HiDePlanner(dataclasses.replace(planner.config, **changes))
        other.load_state_dict(planner.state_dict())  # strict: a change of the weights' shapes fails here
        planner = other
    planner.eval()
    return planner


def surroundings(layout: Any, r: int, c: int) -> str | None:
    """``corridor``, ``open`` or None for free cell (r, c) of ``layout``."""
    def free(i: int, j: int) -> bool:
        return 0 <= i < layout.n_rows and 0 <= j < layout.n_cols and layout.rows[i][j] != "#"

    n, s, w, e = free(r - 1, c), free(r + 1, c), free(r, c - 1), free(r, c + 1)
    if (n and s and not w and not e) or (w and e and not n and not s):
        return "corridor"
    if all(free(r + dr, c + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)):
        return "open"
    return None


def reach_covariance(planner: Any, grid: np.ndarray, pos_rc: np.ndarray) -> np.ndarray:
    """(2, 2) px² second moment, about the position, of the learned reachability map over free pixels: the
    spread of where the planner believes the controller gets from here (planners with ``reach_map`` only)."""
    import torch

    g = torch.from_numpy(grid)[None]
    with torch.no_grad():
        r = planner.reachability.map(g, torch.from_numpy(pos_rc).float()[None], half=planner.reach_half)[0].numpy()
    w = r * (grid > 0.5)
    rr, cc = np.mgrid[0:grid.shape[0], 0:grid.shape[1]]
    d = np.stack([rr + 0.5 - pos_rc[0], cc + 0.5 - pos_rc[1]], -1)
    return np.einsum("hw,hwi,hwj->ij", w, d, d) / max(float(w.sum()), 1e-9)


def sigma_stats(planner: Any, layouts: list[Any]) -> dict[str, Any]:
    from hide.agents.grid import GridFrame, occupancy

    cfg = planner.config
    big: dict[str, list[np.ndarray]] = {"corridor": [], "open": []}
    reach_big: dict[str, list[np.ndarray]] = {"corridor": [], "open": []}
    for layout in layouts:
        grid, frame = occupancy(layout, cfg.pixels_per_cell), GridFrame.for_layout(layout, cfg.cell_size,
                                                                                     cfg.pixels_per_cell)
        goal = layout.cell_center(*layout.goal, cfg.cell_size)
        for r in range(layout.n_rows):
            for c in range(layout.n_cols):
                kind = surroundings(layout, r, c) if (r, c) != tuple(layout.goal) else None
                if kind is None:
                    continue
                pos = np.asarray(layout.cell_center(r, c, cfg.cell_size))
                res = planner.plan(grid, frame, pos, goal)
                big[kind].append(np.linalg.eigvalsh(res.covariance_px))
                if cfg.reach_map:
                    cov = reach_covariance(planner, grid, frame.world_to_pixel(pos))
                    reach_big[kind].append(np.linalg.eigvalsh(cov))

    def summary(values: dict[str, list[np.ndarray]]) -> dict[str, Any]:
        large = {k: float(np.median([e[-1] for e in v])) if v else float("nan") for k, v in values.items()}
        small = {k: float(np.median([e[0] for e in v])) if v else float("nan") for k, v in values.items()}
        return {"positions": {k: len(v) for k, v in values.items()}, "median_large_eigenvalue_px2": large,
                "ratio_open_over_corridor": large["open"] / large["corridor"] if large["corridor"] else float("nan"),
                "median_small_eigenvalue_px2": small,
                "small_ratio_open_over_corridor":
                    small["open"] / small["corridor"] if small["corridor"] else float("nan")}

    out = {"window": summary(big)}
    if cfg.reach_map:
        out["reachability_map"] = summary(reach_big)
    return out


def picture(planner: Any, label: str, path: Path) -> Path:
    from hide.agents.grid import GridFrame, occupancy
    from hide.agents.layouts import SUITES
    from hide.planners.plots import plot_plan

    cfg = planner.config
    layout = SUITES["complex"]["training"]
    grid, frame = occupancy(layout, cfg.pixels_per_cell), GridFrame.for_layout(layout, cfg.cell_size,
                                                                                 cfg.pixels_per_cell)
    pos, goal = layout.cell_center(*layout.start, cfg.cell_size), layout.cell_center(*layout.goal, cfg.cell_size)
    res = planner.plan(grid, frame, pos, goal)
    return plot_plan(grid, res, path, frame.world_to_pixel(pos), frame.world_to_pixel(goal), title=label)


def sigma_field(planners: list[tuple[str, Any]], layout: Any, path: Path) -> Path:
    """One panel per planner: the layout and Σ's ellipse (half-axes ½σ) at every free cell centre (goal = the layout's),
    on the same scale, so that windows of different planners, or fitted for different bodies, compare by eye."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    from hide.agents.grid import GridFrame, occupancy

    fig, axes = plt.subplots(1, len(planners), figsize=(4.2 * len(planners), 4.4), squeeze=False)
    for ax, (label, planner) in zip(axes[0], planners, strict=True):
        cfg = planner.config
        grid = occupancy(layout, cfg.pixels_per_cell)
        frame = GridFrame.for_layout(layout, cfg.cell_size, cfg.pixels_per_cell)
        goal = layout.cell_center(*layout.goal, cfg.cell_size)
        ax.imshow(grid, cmap="gray", vmin=0, vmax=1, extent=(0, grid.shape[1], grid.shape[0], 0))
        for r in range(layout.n_rows):
            for c in range(layout.n_cols):
                if layout.rows[r][c] == "#" or (r, c) == tuple(layout.goal):
                    continue
                pos = np.asarray(layout.cell_center(r, c, cfg.cell_size))
                cov = planner.plan(grid, frame, pos, goal).covariance_px  # (row, col) px²
                vals, vecs = np.linalg.eigh(cov)
                angle = float(np.degrees(np.arctan2(vecs[0, 1], vecs[1, 1])))  # the large axis, x = col, y = row
                rc = frame.world_to_pixel(pos)
                kind = surroundings(layout, r, c)
                colour = {"corridor": "tab:red", "open": "tab:blue"}.get(kind or "", "tab:gray")
                ax.add_patch(Ellipse((rc[1], rc[0]), np.sqrt(vals[1]), np.sqrt(vals[0]), angle=angle,
                                     fill=False, lw=1.4, color=colour))  # half-axes ½σ: less overlap
        g = frame.world_to_pixel(np.asarray(goal))
        ax.plot(g[1], g[0], "*", color="gold", ms=14, mec="k")
        ax.set_xlim(0, grid.shape[1])
        ax.set_ylim(grid.shape[0], 0)
        ax.set_title(label, fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("Σ at each free cell, drawn at ½σ: red corridor, blue open room, grey other; ★ goal",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--planner", action="append", required=True, help="LABEL=SPEC (repeatable)")
    ap.add_argument("--layouts", type=int, default=50)
    ap.add_argument("--out", type=Path, required=True, help="output stem (.json and -N.png)")
    ap.add_argument("--field", type=int, default=None, metavar="K",
                    help="also draw every planner's Σ at every free cell of validation layout K of random-8x8 "
                         "side by side (STEM-field.png)")
    args = ap.parse_args()
    import torch

    from hide.agents.eval_sets import get_set
    from hide.artifact import write_text_atomic

    torch.set_num_threads(1)
    layouts = get_set("random-8x8").layouts("validation")[: args.layouts]
    out: dict[str, Any] = {"layouts": f"random-8x8 validation, first {len(layouts)}", "planners": {}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    loaded = []
    for i, item in enumerate(args.planner):
        label, _, spec = item.partition("=")
        planner = load_planner(spec)
        loaded.append((label, planner))
        entry = {"spec": spec, "window": planner.config.window,
                 "picture": str(picture(planner, label, args.out.with_name(f"{args.out.name}-{i}.png")))}
        if planner.config.window == "learned":
            entry["sigma"] = sigma_stats(planner, layouts)
        out["planners"][label] = entry
        print(label, json.dumps(entry), flush=True)
    if args.field is not None:
        field_layout = get_set("random-8x8").layouts("validation")[args.field]
        field_png = sigma_field(loaded, field_layout, args.out.with_name(f"{args.out.name}-field.png"))
        out["field"] = {"layout": field_layout.name, "picture": str(field_png)}
    write_text_atomic(args.out.with_suffix(".json"), json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
