"""How low does an arm push controller travel when it is away from the cube? (Empty table, random subgoals.)

An obstacle-blind controller trained on the empty table may learn to sweep round the cube at table height:
harmless there, a collision among the 3 cm obstacles. This counts, over the controller's own episodes
(random start cells, 4 subgoals each within ±8 cm, 40 steps per subgoal, fixed seeds), the steps where the
end effector is more than ``--far`` from the cube centre and how many of those are below ``--low``.

    .venv/bin/python scripts/arm_travel_height.py --controller scripted \
        --controller runs/arm-table-s1/export/controller --out results/arm-travel-height.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def profile(act: Any, episodes: int, far: float, low: float, seed: int) -> dict[str, Any]:
    from hide.agents.arm.push_env import ArmPushEnv

    env = ArmPushEnv(random_start_goal=True, max_steps=10**9)
    rng = np.random.default_rng(seed)
    n_far, n_low, heights = 0, 0, []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        for _ in range(4):
            subgoal = np.clip(env.cube_xy + rng.uniform(-0.08, 0.08, 2), -0.15, 0.15)
            for _ in range(40):
                rel = (subgoal - obs["achieved_goal"]).astype(np.float32)
                obs, *_ = env.step(act(obs["observation"].astype(np.float32), rel))
                eef = env.eef_pos
                if np.linalg.norm(eef[0:2] - env.cube_xy) > far:
                    n_far += 1
                    n_low += bool(eef[2] < low)
                    heights.append(float(eef[2]))
                if np.max(np.abs(subgoal - env.cube_xy)) <= 0.00625:
                    break
    env.close()
    return {"steps_far": n_far, "steps_far_and_low": n_low, "low_fraction": n_low / n_far if n_far else None,
            "median_height_far_m": float(np.median(heights)) if heights else None}


def main() -> None:
    from hide.agents.arm.scripted import ScriptedPusher
    from hide.artifact import load_artifact
    from hide.layers import build_layer
    from hide.registry import Registry

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", action="append", required=True,
                        help="'scripted', a controller ref in --registry, or an artifact directory (repeatable)")
    parser.add_argument("--registry", type=Path, default=Path("models"))
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--far", type=float, default=0.06, help="metres from the cube centre")
    parser.add_argument("--low", type=float, default=0.04, help="metres above the table")
    parser.add_argument("--seed", type=int, default=500)
    parser.add_argument("--out", type=Path, default=Path("results/arm-travel-height.json"))
    args = parser.parse_args()
    out: dict[str, Any] = {"command": "python scripts/arm_travel_height.py " + " ".join(
        f"--controller {c}" for c in args.controller) + f" --registry {args.registry} --episodes {args.episodes}"
        f" --far {args.far} --low {args.low} --seed {args.seed} --out {args.out}", "controllers": {}}
    for ref in args.controller:
        if ref == "scripted":
            act = ScriptedPusher().act_observation
        elif Path(ref).is_dir():
            act = build_layer(load_artifact(ref)).act  # e.g. a run's export/controller
        else:
            act = Registry(args.registry).load_layer(ref).act
        row = profile(act, args.episodes, args.far, args.low, args.seed)
        out["controllers"][ref] = row
        print(ref, row, flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
