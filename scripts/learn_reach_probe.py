"""Where the ball's controller really gets in H steps, by surroundings: the ground truth a learned window Σ would
describe (issue #19's window target).

From the centre of every corridor cell and every open cell (as ``scripts/learn_figures.py`` classifies them) of
the first ``--layouts`` validation layouts of ``random-8x8``, the controller is sent toward ``--directions``
far targets evenly spread in angle (``--distance`` m away, further than it gets in H steps), each from a fresh
reset, for exactly H primitive steps (a fixed-duration probe, not stopping at a subgoal). The second moment of
the H-step displacements about the start is the controller's reach covariance there. Reports the median of its
large and small eigenvalues per class and the open / corridor ratios, the numbers the window target asks of Σ
(large-eigenvalue ratio ≥ 2). Writes one JSON.

    python scripts/learn_reach_probe.py --out results/learn/round2/reach-probe.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from learn_figures import surroundings


def start_at(layout: Any, r: int, c: int) -> Any | None:
    """``layout`` with its start moved to free cell (r, c); None where no episode can start there (a free
    pocket cut off from the goal)."""
    from hide.agents.maze import Layout, MazeError, validate

    rows = [list(row.replace("S", ".")) for row in layout.rows]
    rows[r][c] = "S"
    moved = Layout(tuple("".join(row) for row in rows), name=f"{layout.name}@{r},{c}")
    try:
        validate(moved)
    except MazeError:
        return None
    return moved


def probe(env: Any, controller: Any, layout: Any, seed: int, theta: float, distance: float, horizon: int,
          reach: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """One fixed-duration probe: reset on ``layout`` with ``seed``, then drive the controller for ``horizon``
    primitive steps toward the point ``distance`` m away at angle ``theta`` (handed at most ``reach`` m of it,
    as the composed agent's adapter does, if ``reach``). The (start, end) world positions."""
    from hide.hierarchy import shorten

    obs, _ = env.reset(seed=seed, options={"layout": layout})
    start = np.asarray(obs["achieved_goal"], dtype=np.float64).copy()
    target = start + distance * np.array([math.cos(theta), math.sin(theta)])
    for _ in range(horizon):
        toward = target - np.asarray(obs["achieved_goal"], dtype=np.float64)
        if reach:
            toward = shorten(toward, reach)
        obs, _, terminated, truncated, _ = env.step(
            controller.act(np.asarray(obs["observation"], dtype=np.float32), toward.astype(np.float32)))
        if terminated or truncated:
            break
    return start, np.asarray(obs["achieved_goal"], dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", default="controller/ball@2")
    ap.add_argument("--layouts", type=int, default=50)
    ap.add_argument("--directions", type=int, default=16)
    ap.add_argument("--distance", type=float, default=12.0, help="probe target distance (m)")
    ap.add_argument("--horizon", type=int, default=40, help="H, primitive steps per probe")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import torch

    from hide.agents.eval_sets import get_set
    from hide.artifact import write_text_atomic
    from hide.hierarchy import make_env
    from hide.registry import Registry

    torch.set_num_threads(1)
    controller = Registry().load_layer(args.controller, kind="controller")
    layouts = get_set("random-8x8").layouts("validation")[: args.layouts]
    env = make_env("ball", layouts, args.horizon + 1)
    base = env.unwrapped
    moments: dict[str, list[list[float]]] = {"corridor": [], "open": []}
    for li, layout in enumerate(layouts):
        for r in range(layout.n_rows):
            for c in range(layout.n_cols):
                kind = surroundings(layout, r, c) if (r, c) != tuple(layout.goal) else None
                if kind is None:
                    continue
                probe_layout = start_at(layout, r, c)
                if probe_layout is None:
                    continue
                disp = []
                for k in range(args.directions):
                    start, end = probe(env, controller, probe_layout, li * 1000 + k,
                                       2.0 * math.pi * k / args.directions, args.distance, args.horizon)
                    disp.append(end - start)
                d = np.asarray(disp) / base.cell_size * 4.0  # metres → planner pixels (4 px per cell)
                moment = d.T @ d / len(d)
                moments[kind].append(np.linalg.eigvalsh(moment).tolist())
        print(f"layout {li + 1}/{len(layouts)}: {len(moments['corridor'])} corridor, {len(moments['open'])} open "
              "positions", file=sys.stderr, flush=True)
    large = {k: float(np.median([e[-1] for e in v])) for k, v in moments.items()}
    small = {k: float(np.median([e[0] for e in v])) for k, v in moments.items()}
    out: dict[str, Any] = {
        "command": "python " + " ".join(sys.argv), "controller": args.controller, "horizon": args.horizon,
        "directions": args.directions, "distance_m": args.distance,
        "positions": {k: len(v) for k, v in moments.items()},
        "median_large_eigenvalue_px2": large, "median_small_eigenvalue_px2": small,
        "ratio_open_over_corridor": large["open"] / large["corridor"],
        "small_ratio_open_over_corridor": small["open"] / small["corridor"],
    }
    print(json.dumps(out, indent=2))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
