"""How far and how safely a trained ant (or ball) controller goes on its own: random relative subgoals in
the open arena, no planner. Prints a table and writes JSON (subgoal reach rate, flips per 100 subgoals).

    .venv/bin/python scripts/controller_probe.py runs/ant-arena-s0 runs/ant-arenaflip-s0 --json out.json

Each RUN is a training run folder with ``export/controller`` (or a controller artifact folder). Every
episode starts at a random free point and chains ``--subgoals`` subgoals, each a random direction at a
random distance in [``--near``, ``--far``] m (redrawn until it lies inside the arena), ``H`` steps each;
an episode stops at the first flip. Same seeds for every run, so the runs are compared side by side.

``--scheme INTEGRATOR:TIMESTEP:SUBSTEPS`` (repeatable; ant only) probes the same controllers under other
integration schemes with the same 0.2 s control period, e.g. ``--scheme Euler:0.02:10 --scheme RK4:0.02:10``:

    .venv/bin/python scripts/controller_probe.py models/controller/ant/1 --scheme RK4:0.02:10 --scheme Euler:0.02:10
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def probe(controller_dir: Path, episodes: int, subgoals: int, near: float, far: float, seed: int,
          physics: str = "") -> dict:
    from hide.agents.bodies import get_body
    from hide.agents.maze_env import make_arena_env
    from hide.artifact import load_artifact
    from hide.layers import build_layer

    controller = build_layer(load_artifact(controller_dir))
    iface = controller.interface()
    horizon, threshold = int(iface.horizon), float(iface.subgoal.threshold)
    env = make_arena_env(get_body(iface.body, physics), max_steps=episodes * subgoals * horizon + 1,
                         random_start_goal=True)
    half = env.unwrapped.cell_size * (env.unwrapped.layout.n_cols - 2) / 2 - 1.0  # inside the walls
    rng = np.random.default_rng(seed)
    tries = reached = flips = steps_to_reach = 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        for _ in range(subgoals):
            xy = np.asarray(obs["achieved_goal"], dtype=np.float64)
            while True:
                angle, dist = rng.uniform(0, 2 * np.pi), rng.uniform(near, far)
                target = xy + dist * np.array([np.cos(angle), np.sin(angle)])
                if np.all(np.abs(target) <= half):
                    break
            tries += 1
            flipped = False
            for k in range(horizon):
                rel = (target - np.asarray(obs["achieved_goal"])).astype(np.float32)
                obs, _, _, _, info = env.step(controller.act(np.asarray(obs["observation"], np.float32), rel))
                if info.get("flipped", False):
                    flipped = True
                    break
                if np.max(np.abs(target - obs["achieved_goal"])) <= threshold:
                    reached += 1
                    steps_to_reach += k + 1
                    break
            if flipped:
                flips += 1
                break
    return {"controller": str(controller_dir), "episodes": episodes, "subgoals_tried": tries,
            "reach_rate": reached / tries, "flips_per_100_subgoals": 100 * flips / tries,
            "episodes_flipped": flips / episodes,
            "mean_steps_to_reach": steps_to_reach / reached if reached else None,
            "distance_m": [near, far], "horizon": horizon, "seed": seed,
            "physics": {k: getattr(env.unwrapped.body_spec, k) for k in ("integrator", "timestep", "frame_skip")},
            "wall_clock_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--subgoals", type=int, default=10, help="subgoals chained per episode")
    ap.add_argument("--near", type=float, default=1.0)
    ap.add_argument("--far", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scheme", action="append", default=None,
                    metavar="INTEGRATOR:TIMESTEP:SUBSTEPS", help="ant integration scheme (repeatable)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = []
    for run in args.runs:
        folder = run / "export" / "controller" if (run / "export" / "controller").is_dir() else run
        for scheme in args.scheme or [""]:
            rows.append(probe(folder, args.episodes, args.subgoals, args.near, args.far, args.seed, scheme))
            r = rows[-1]
            ph = r["physics"]
            label = f"{run} [{ph['integrator']} {ph['timestep']:g} s x {ph['frame_skip']}]"
            print(f"{label:60s} reach {100 * r['reach_rate']:5.1f} %  flips/100 subgoals "
                  f"{r['flips_per_100_subgoals']:5.1f}  episodes flipped {100 * r['episodes_flipped']:5.1f} %  "
                  f"steps {r['mean_steps_to_reach'] or float('nan'):5.1f}", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"command": "python scripts/controller_probe.py " + " ".join(
            str(r) for r in args.runs) + f" --episodes {args.episodes} --subgoals {args.subgoals} --near "
            f"{args.near} --far {args.far} --seed {args.seed}" + "".join(
                f" --scheme {scheme}" for scheme in args.scheme or []), "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
