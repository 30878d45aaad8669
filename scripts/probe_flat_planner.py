#!/usr/bin/env python
"""How does a flat top level (HAC's, HIRO's) answer as one proprioceptive input changes? A sensitivity probe.

For each planner, the greedy subgoal offset from each ``--position`` toward ``--goal`` while the observation is
zero but for ``--field`` (default ``rot``, the ball's unlimited hinge angle, which grows with the distance rolled)
set to each of ``--values``. Prints a table and writes JSON. Used in docs/baselines-hrl.md for HIRO's top level.
``--rollout MAZE`` also runs each planner with the controller of the same name and version for one greedy episode
(seed 0) on that suite's training layout, and records ``--field`` and the position after every segment.

    python scripts/probe_flat_planner.py planner/hiro-ball-simple@4 planner/hiro-ball-simple@6 \\
        --out results/baselines/hiro/probe-top-rot.json
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np


def field_index(observation: tuple[tuple[str, int], ...], name: str) -> int:
    """The offset of the observation field ``name`` in the flat observation."""
    at = 0
    for field, size in observation:
        if field == name:
            return at
        at += size
    raise SystemExit(f"the planner's observation has no field {name!r}: {[f for f, _ in observation]}")


def probe(planner: Any, positions: list[list[float]], goal: list[float], field: str,
          values: list[float]) -> list[dict[str, Any]]:
    c = planner.config
    if not c.obs_dim:
        raise SystemExit(f"{c.body}'s planner does not observe proprioception: nothing to vary")
    at = field_index(tuple(c.observation), field)
    rows = []
    for value in values:
        obs = np.zeros(c.obs_dim, np.float32)
        obs[at] = value
        for xy in positions:
            offset = planner.offset(np.asarray(xy, np.float32), np.asarray(goal, np.float32), obs)
            rows.append({field: value, "position": xy, "offset_m": [round(float(v), 3) for v in offset]})
    return rows


def rollout(planner: Any, controller: Any, maze: str, field: str, segments: int = 12) -> list[dict[str, Any]]:
    """One greedy episode of the pair on ``maze``'s training layout: each segment's offset, and ``field`` and xy
    after it."""
    from hide.agents.bodies import get_body
    from hide.agents.maze_env import MazeEnv
    from hide.training.hac import _training_layout

    at = field_index(tuple(planner.config.observation), field)
    horizon = controller.config.horizon
    env = MazeEnv(body=get_body(planner.config.body), layouts=_training_layout(maze), max_steps=segments * horizon)
    obs, _ = env.reset(seed=0)
    goal, rows, done = obs["desired_goal"], [], False
    for _ in range(segments):
        xy = np.asarray(obs["achieved_goal"], np.float32)
        offset = planner.offset(xy, goal, obs["observation"])
        target = xy + offset
        for _ in range(horizon):
            p = np.asarray(obs["achieved_goal"], np.float32)
            obs, _, terminated, truncated, info = env.step(controller.act(obs["observation"], target - p, position=p))
            done = terminated or truncated
            if done:
                break
        rows.append({"offset_m": [round(float(v), 2) for v in offset], field: round(float(obs["observation"][at]), 2),
                     "position": [round(float(v), 2) for v in obs["achieved_goal"]],
                     "success": bool(info.get("is_success", False))})
        if done:
            break
    env.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("planners", nargs="+", help="planner/NAME@V of a flat planner (hide.planner.hac)")
    ap.add_argument("--position", action="append", default=None, help="x,y (m); repeatable")
    ap.add_argument("--goal", default="-4,4", help="x,y (m): the simple maze's training goal")
    ap.add_argument("--field", default="rot")
    ap.add_argument("--values", default="0,5,20,80")
    ap.add_argument("--rollout", choices=("simple", "complex"), default=None,
                    help="also one greedy episode of planner + controller of the same NAME@V on this maze")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    from hide.registry import Registry

    pair = lambda text: [float(v) for v in text.split(",")]  # noqa: E731
    positions = [pair(p) for p in (args.position or ["-4,-4", "3.5,-3.4", "5.5,5.5"])]
    values = pair(args.values)
    registry = Registry()
    out: dict[str, Any] = {"command": shlex.join(["python", *sys.argv]), "goal": pair(args.goal),
                           "field": args.field, "planners": {}}
    for ref in args.planners:
        planner = registry.load_layer(ref, kind="planner")
        rows = probe(planner, positions, pair(args.goal), args.field, values)
        out["planners"][ref] = rows
        print(ref)
        for row in rows:
            print(f"  {args.field} {row[args.field]:7.1f}  from {row['position']}  offset {row['offset_m']}")
        if args.rollout:
            controller = registry.load_layer(ref.replace("planner/", "controller/", 1), kind="controller")
            episode = rollout(planner, controller, args.rollout, args.field)
            out.setdefault("rollouts", {})[ref] = episode
            print(f"  greedy episode on {args.rollout}/training, after each segment: "
                  + ", ".join(f"{r['offset_m']} → {r[args.field]} at {r['position']}" for r in episode)
                  + ("  (reached the goal)" if episode and episode[-1]["success"] else ""))
    if args.out is not None:
        from hide.artifact import write_text_atomic

        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
