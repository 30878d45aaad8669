"""Pictures and a video of 3-D planning on one reacher task (``docs/img/reacher3d-*``).

    python scripts/reacher3d_pictures.py [--task 1] [--registry DIR]

For validation task ``--task`` (index into ``agents/data/validation/reacher3d.json``): the value map of the
trained ``agent/reacher3d`` (its 3-D MVProp planner and learned controller), of ``planner/reacher3d-init`` (the
3-D MVProp at initialisation) and of ``planner/shortest-path-3d`` (negated, normalised geodesic distance) in
slices along q3 with each planner's subgoal chain; the chains of all of them and of ``planner/direct-3d`` in
joint space; GIFs of the trained agent's and the shortest-path agent's episodes with the elbow and tip targets.
The baselines' chains are the subgoals each issued under ``controller/reacher3d-pd``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", type=int, default=1)
    ap.add_argument("--registry", type=Path, default=None)
    args = ap.parse_args(argv)

    from hide.agents.reacher3d.env import Reacher3DEnv
    from hide.agents.reacher3d.tasks import VALIDATION_FILE, load_tasks
    from hide.agents.render import save_video
    from hide.composer import load_agent
    from hide.hierarchy import run_episode
    from hide.planners.plots3d import plot_chain_3d, plot_value_slices
    from hide.registry import Registry

    task = load_tasks(VALIDATION_FILE)[args.task]
    reg = Registry(args.registry)
    env = Reacher3DEnv(render_mode="rgb_array")
    occ, frame = None, None
    chains, summary = {}, {}
    gifs = {"reacher3d": "reacher3d-episode.gif", "shortest-path-3d-pd": "reacher3d-episode-shortest-path.gif"}
    for name in ("reacher3d", "reacher3d-init-pd", "shortest-path-3d-pd", "direct-3d-pd"):
        agent = load_agent(reg, f"agent/{name}")
        frames: list[np.ndarray] = []
        grab = (lambda e, frames=frames: frames.append(e.render())) if name in gifs else None
        record = run_episode(env, agent, task, seed=0, max_steps=300, keep_trajectory=True, on_step=grab)
        occ, frame = env.planning_grid()
        chains[name] = [p.subgoal for p in agent.plans]
        summary[name] = {"success": record.success, "cause": record.cause, "steps": record.steps,
                         "subgoals": len(agent.plans)}
        if name == "direct-3d-pd":  # no value map: the straight line plans nothing
            continue
        res = agent.planner.plan(occ, frame, np.asarray(task.start), np.asarray(task.target))
        if frames:
            save_video(frames[::2], IMG / gifs[name], fps=25)
        plot_value_slices(res.value_map, occ, frame, IMG / f"reacher3d-value-{name.removesuffix('-pd')}.png",
                          chain=chains[name], start=task.start, goal=task.target,
                          title=f"{name}: 1 + V on task {task.name} (slices along q3); subgoals ○, start ■, "
                                f"target ★ — {record.cause} in {record.steps} steps")
    plot_chain_3d(occ, frame, chains, IMG / "reacher3d-subgoal-chain.png", task.start, task.target,
                  title=f"subgoal chains on {task.name} (grey: occupied voxels)")
    (IMG / "reacher3d-pictures.json").write_text(json.dumps({"task": task.to_dict(), "episodes": summary,
                                                             "command": "python scripts/reacher3d_pictures.py "
                                                                        f"--task {args.task}"}, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
