"""How far ahead a composed agent's planner sends its controller: the distance |subgoal − position|
(Euclidean, controller metres) handed to the controller at every step, as percentiles, plus the
episodes' outcomes. Used to choose an adapter ``reach`` (README, transfer section):

    .venv/bin/python scripts/subgoal_distances.py agent/ant-ant@1 agent/ball-ant@1 --mazes agents/data/simple.maze
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def distances(ref: str, mazes: Path, episodes: int, max_steps: int, seed: int) -> dict:
    from hide.agents.layouts import read_layouts
    from hide.composer import open_agent
    from hide.hierarchy import evaluate
    from hide.registry import Registry

    agent, resolved, _ = open_agent(Registry(), ref)
    seen: list[float] = []
    act = agent.controller.act

    def recording_act(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        seen.append(float(np.linalg.norm(goal)))
        return act(obs, goal)

    agent.controller.act = recording_act
    body = agent.controller.interface().body
    result = evaluate(agent, body, read_layouts(mazes), episodes=episodes, seed=seed, max_steps=max_steps)
    d = np.array(seen)
    return {"agent": str(resolved.ref), "mazes": str(mazes), "episodes": episodes, "seed": seed,
            "steps": len(d), "percentiles_m": {str(q): round(float(np.percentile(d, q)), 2) for q in (50, 90, 99)},
            "max_m": round(float(d.max()), 2), "success_rate": result.success_rate, "causes": result.causes}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("agents", nargs="+")
    ap.add_argument("--mazes", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--max-steps", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = [distances(ref, args.mazes, args.episodes, args.max_steps, args.seed) for ref in args.agents]
    for r in rows:
        p = r["percentiles_m"]
        print(f"{r['agent']:20s} subgoal distance p50 {p['50']:5.2f}  p90 {p['90']:5.2f}  p99 {p['99']:5.2f}  "
              f"max {r['max_m']:5.2f} m   success {100 * r['success_rate']:.1f} % {r['causes']}")
    if args.json:
        args.json.write_text(json.dumps({"command": "python scripts/subgoal_distances.py " + " ".join(args.agents)
                                         + f" --mazes {args.mazes} --episodes {args.episodes} --max-steps "
                                         f"{args.max_steps} --seed {args.seed}", "agents": rows}, indent=2))


if __name__ == "__main__":
    main()
