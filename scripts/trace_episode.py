"""Trace one greedy episode of a training run's layers: where the body is, the subgoal it is sent to,
its action and (the ant) its torso height and joint angles, every ``--every`` steps. For finding dead ends.

    .venv/bin/python scripts/trace_episode.py runs/ant-simple-s0 simple backward --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    from hide.agents.layouts import get_layout
    from hide.comparison import load_run_agent
    from hide.hierarchy import make_env

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="training run folder (with export/)")
    ap.add_argument("suite")
    ap.add_argument("variant")
    ap.add_argument("--seed", type=int, default=0, help="episode seed (hide report's first episode: 0)")
    ap.add_argument("--max-steps", type=int, default=500)
    ap.add_argument("--every", type=int, default=25)
    args = ap.parse_args()
    agent, _ = load_run_agent(args.run)
    layout = get_layout(args.suite, args.variant)
    body = agent.controller.interface().body
    env = make_env(body, [layout], args.max_steps)
    obs, _ = env.reset(seed=args.seed, options={"layout": layout})
    agent.reset(layout, env.unwrapped.cell_size)
    for t in range(args.max_steps):
        action = agent.act(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if t % args.every == 0 or terminated or truncated:
            xy, sub = obs["achieved_goal"], agent.subgoal
            line = (f"step {t:4d}  xy ({xy[0]:6.2f}, {xy[1]:6.2f})  subgoal ({sub[0]:6.2f}, {sub[1]:6.2f}) "
                    f"{np.linalg.norm(sub - xy):5.2f} m away  action {np.round(action, 2)}")
            if body == "ant":
                o = obs["observation"]
                line += f"  z {o[0]:.2f}  joints {np.degrees(o[5:13]).round(0)}"
            print(line + ("  flipped" if info.get("flipped") else ""))
        if terminated or truncated:
            print("success" if info.get("is_success") else "ended")
            break


if __name__ == "__main__":
    main()
