"""Baseline for the arm table: the bundled ball planner on the hand-written ScriptedPusher instead of a
learned controller. The pusher reads only the controller's own inputs (its observation vector and the
relative subgoal), so it is a hand-written controller layer, not an oracle.

    .venv/bin/python scripts/arm_scripted_baseline.py --episodes 100 --out results/arm-scripted-baseline.json

The adapter of agent/ball-arm (scale 80, obstacles grown by the cube's half size 2.5 cm unless
--clearance says otherwise, one free cell of table around the grid unless --margin says otherwise), but
no subgoal cut unless --reach gives one (agent/ball-arm@3 cuts at 0.08 m: the learned controller's
training range; the pusher reads a far subgoal's direction only); same episodes (layout i, seed i), same
step cap. What it measures: how much of the table task the planner + adapter allow with the pusher the
learned controller imitates.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


class ScriptedController:
    """The controller seat filled by :class:`hide.agents.arm.scripted.ScriptedPusher`."""

    def __init__(self, horizon: int = 40, threshold: float = 0.00625) -> None:
        from hide.agents.arm.scripted import ScriptedPusher
        from hide.interface import InterfaceSpec, SubgoalSpec

        self.pusher = ScriptedPusher()
        self._iface = InterfaceSpec(kind="controller", body="arm", horizon=horizon,
                                    subgoal=SubgoalSpec(dims=("x", "y"), frame="relative", units="m",
                                                        bounds=((-0.1, 0.1), (-0.1, 0.1)), threshold=threshold))

    def interface(self) -> Any:
        return self._iface

    def act(self, obs: np.ndarray, relative: np.ndarray) -> np.ndarray:
        return self.pusher.act_observation(obs, relative)


def main() -> None:
    from hide.agents.arm.push_env import ArmPushEnv
    from hide.agents.arm.table import RANDOM_SETS, load_random_set
    from hide.composer import Adapter
    from hide.hierarchy import HierarchicalAgent, evaluate
    from hide.registry import Registry

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--max-steps", type=int, default=500)
    parser.add_argument("--clearance", type=float, default=0.025)
    parser.add_argument("--margin", type=int, default=1)
    parser.add_argument("--reach", type=float, default=0.0, help="Adapter reach (m; 0: no cut).")
    parser.add_argument("--sets", nargs="+", choices=sorted(RANDOM_SETS), default=["simple", "complex"],
                        help="bundled table sets (the *-validation ones for choices)")
    parser.add_argument("--planner", default="planner/ball", help="the planner above the pusher (a 4 m-cell "
                        "ball planner, scaled by 80; or one trained on the table, --scale 1)")
    parser.add_argument("--scale", type=float, default=80.0, help="adapter scale (planner metres per table metre)")
    parser.add_argument("--out", type=Path, default=Path("results/arm-scripted-baseline.json"))
    args = parser.parse_args()
    planner = Registry().load_layer(args.planner, kind="planner")
    options = " ".join(f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}"
                       for k, v in vars(args).items())
    out: dict[str, Any] = {"command": f"python scripts/arm_scripted_baseline.py {options}", "sets": {}}
    for suite in args.sets:
        layouts = load_random_set(suite)[: args.episodes]
        env = ArmPushEnv(layouts=layouts, max_steps=args.max_steps)
        adapter = Adapter(args.scale, clearance=args.clearance, margin=args.margin, reach=args.reach)
        agent = HierarchicalAgent(planner, ScriptedController(), adapter=adapter)
        t0 = time.perf_counter()
        result = evaluate(agent, "arm", layouts, seed=0, max_steps=args.max_steps, env=env)
        out["sets"][f"table-{suite}-random"] = {**result.to_dict(), "wall_clock_s": round(time.perf_counter() - t0, 1)}
        print(suite, f"{result.success_rate:.3f}", result.causes, flush=True)
        env.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
