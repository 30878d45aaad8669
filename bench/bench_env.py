"""Environment speed: our ball, ant and humanoid vs gymnasium's ``Ant-v5`` and ``Humanoid-v5``, side by side.

Every env gets the same number of random actions (pre-drawn from a seeded generator, resets on
episode end included), interleaved over a few repeats; the table reports the median steps/s, both
through ``gymnasium.make`` (the wrappers a user gets) and on the unwrapped env, and the ratios to
``Ant-v5`` and to each body's gymnasium counterpart (``Humanoid-v5`` for the humanoid). Targets: our ant
≥ 0.8× ``Ant-v5``; the ball ≥ 30,000 steps/s. The gymnasium envs end an episode when the body falls (then
reset); ours never do (a fallen body keeps being simulated until the episode's step limit), so under random
actions ours spend most steps with a body on the floor — what a training loop on each pays.

``--ant-integrators`` adds a table of the ant's integration schemes: for the reference's RK4
(0.02 s × 10, ours) and alternatives with the same 0.2 s control period it reports speed and what the
ant does under uniformly random actions (planar speed, torso height, episodes with a flip, peak
joint speed, MuJoCo warnings). Random actions do not tell the schemes apart; a trained gait does —
``scripts/controller_probe.py --scheme`` counts its flips per scheme.

    .venv/bin/python bench/bench_env.py [--steps 2000] [--repeats 7] [--ant-integrators]

Writes ``results/bench/env.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import hide.agents  # noqa: F401  (registers the hide/* ids)
from hide.agents.bodies.ant import Ant
from hide.agents.maze_env import MazeEnv, arena_layout

ENVS = (("ball (complex maze)", "hide/BallMaze-complex-v0"),
        ("ant (complex maze)", "hide/AntMaze-complex-v0"),
        ("gymnasium Ant-v5", "Ant-v5"),
        ("humanoid (complex maze)", "hide/HumanoidMaze-complex-v0"),
        ("humanoid (open arena)", "hide/HumanoidArena-v0"),
        ("gymnasium Humanoid-v5", "Humanoid-v5"))
COUNTERPART = {"hide/HumanoidMaze-complex-v0": "Humanoid-v5", "hide/HumanoidArena-v0": "Humanoid-v5",
               "Humanoid-v5": "Humanoid-v5"}
"""Each env's gymnasium counterpart for the ``÷ gym`` column (``Ant-v5`` where not listed)."""


def _rate(env: Any, actions: np.ndarray) -> float:
    """Steps per second over ``actions`` (resetting on episode end, as a training loop would)."""
    step, reset = env.step, env.reset
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = step(a)
        if terminated or truncated:
            reset()
    return len(actions) / (time.perf_counter() - t0)


def bench_speed(steps: int, repeats: int, seed: int) -> list[dict[str, Any]]:
    made = []
    for label, env_id in ENVS:
        env = gym.make(env_id)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        rng = np.random.default_rng(seed)
        shape = env.action_space.shape
        acts = rng.uniform(env.action_space.low, env.action_space.high,
                           size=(steps, *shape)).astype(env.action_space.dtype)
        _rate(env, acts[: min(200, steps)])  # warm-up: first-step checks, caches
        made.append((label, env_id, env, acts))
    rates: dict[str, dict[str, list[float]]] = {eid: {"wrapped": [], "unwrapped": []} for _, eid in ENVS}
    for _ in range(repeats):  # interleave so load changes on the shared machine hit every env alike
        for _, env_id, env, acts in made:
            env.reset(seed=seed)
            rates[env_id]["wrapped"].append(_rate(env, acts))
            env.unwrapped.reset(seed=seed)
            rates[env_id]["unwrapped"].append(_rate(env.unwrapped, acts))
    ref = {k: statistics.median(rates["Ant-v5"][k]) for k in ("wrapped", "unwrapped")}
    rows = []
    for label, env_id, env, _ in made:
        u = env.unwrapped
        period = float(u.dt) if hasattr(u, "dt") else float(u.control_period)
        med = {k: statistics.median(rates[env_id][k]) for k in ("wrapped", "unwrapped")}
        counterpart = COUNTERPART.get(env_id, "Ant-v5")
        rows.append({"env": label, "id": env_id, "control_period_s": period,
                     "counterpart": counterpart,
                     "ratio_to_counterpart": med["wrapped"] / statistics.median(rates[counterpart]["wrapped"]),
                     "substeps": int(u.frame_skip),
                     "integrator": mujoco.mjtIntegrator(u.model.opt.integrator).name.removeprefix("mjINT_"),
                     "timestep": float(u.model.opt.timestep),
                     "steps_per_s": med["wrapped"], "steps_per_s_unwrapped": med["unwrapped"],
                     "best_steps_per_s": max(rates[env_id]["wrapped"]),
                     "best_ratio_to_ant_v5": max(rates[env_id]["wrapped"]) / max(rates["Ant-v5"]["wrapped"]),
                     "ratio_to_ant_v5": med["wrapped"] / ref["wrapped"],
                     "ratio_to_ant_v5_unwrapped": med["unwrapped"] / ref["unwrapped"],
                     "sim_seconds_per_wall_second": med["wrapped"] * period,
                     "all_steps_per_s": rates[env_id]})
        env.close()
    return rows


SCHEMES = (("RK4 0.02 s × 10 (reference, ours)", 0.02, 10, "RK4"),
           ("Euler 0.02 s × 10 (ours until 2026-12-14)", 0.02, 10, "Euler"),
           ("implicitfast 0.02 s × 10", 0.02, 10, "implicitfast"),
           ("Euler 0.01 s × 20", 0.01, 20, "Euler"),
           ("RK4 0.01 s × 20", 0.01, 20, "RK4"))


def _trot(t: int, period: int = 6) -> np.ndarray:
    """Open-loop trot in actuator order (hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3)."""
    ph = 2 * np.pi * t / period
    a, b = (np.sin(ph), np.cos(ph)), (np.sin(ph + np.pi), np.cos(ph + np.pi))
    return np.array([*a, *b, *a, *b])


def bench_ant_integrators(episodes: int, length: int, seed: int) -> list[dict[str, Any]]:
    """Behaviour of the ant under random actions for each integration scheme (open arena)."""
    rows = []
    layout = arena_layout(10)
    for label, dt, skip, integrator in SCHEMES:
        env = MazeEnv(body=Ant(dt, skip, integrator), layouts=layout, max_steps=length + 1)
        rng = np.random.default_rng(seed)
        speeds, heights, flips, peak, steps, elapsed = [], [], 0, 0.0, 0, 0.0
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed + ep, options={"start": (0.0, 0.0), "goal": (100.0, 100.0)})
            acts = rng.uniform(-1, 1, size=(length, 8))
            start = obs["achieved_goal"]
            flipped = False
            t0 = time.perf_counter()
            for a in acts:
                obs, _, _, _, info = env.step(a)
                heights.append(obs["observation"][0])
                peak = max(peak, float(np.max(np.abs(obs["observation"][19:]))))
                flipped |= info["flipped"]
            elapsed += time.perf_counter() - t0
            steps += length
            speeds.append(float(np.linalg.norm(obs["achieved_goal"] - start)) / (length * env.control_period))
            flips += flipped
        # An open-loop trot (diagonal legs in antiphase, 6 actions = 1.2 s per cycle): does the ant
        # still walk, and about as fast as with RK4?
        gait, gait_flips = [], 0
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed + ep, options={"start": (0.0, 0.0), "goal": (100.0, 100.0)})
            start = obs["achieved_goal"]
            flipped = False
            for t in range(length):
                obs, _, _, _, info = env.step(_trot(t))
                flipped |= info["flipped"]
            gait_flips += flipped
            gait.append(float(np.linalg.norm(obs["achieved_goal"] - start)) / (length * env.control_period))
        warnings = int(sum(w.number for w in env.data.warning))
        rows.append({"scheme": label, "timestep": dt, "substeps": skip, "integrator": integrator,
                     "steps_per_s": steps / elapsed, "net_speed_m_per_s": float(np.mean(speeds)),
                     "torso_z_mean": float(np.mean(heights)), "torso_z_p5": float(np.percentile(heights, 5)),
                     "torso_z_p95": float(np.percentile(heights, 95)),
                     "episodes_with_flip": flips / episodes, "peak_joint_speed": peak,
                     "trot_speed_m_per_s": float(np.mean(gait)), "trot_speed_std": float(np.std(gait)),
                     "trot_episodes_with_flip": gait_flips / episodes,
                     "mujoco_warnings": warnings})
        env.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=2000, help="random actions per env per repeat")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ant-integrators", action="store_true", help="also compare ant integration schemes")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per scheme (--ant-integrators)")
    ap.add_argument("--length", type=int, default=200, help="actions per episode (--ant-integrators)")
    ap.add_argument("--out", default="results/bench/env.json")
    args = ap.parse_args()

    rows = bench_speed(args.steps, args.repeats, args.seed)
    print(f"env speed, {args.steps} random actions × {args.repeats} interleaved repeats "
          "(median; best = fastest repeat); steps/s and ratios through gymnasium.make")
    print(f"{'env':<22}{'ctrl period':>12}{'substeps':>9}{'integrator':>13}{'steps/s':>9}"
          f"{'unwrapped':>10}{'÷ Ant-v5':>9}{'÷ gym':>8}{'best':>8}{'best ÷':>8}{'sim s/s':>8}")
    for r in rows:
        print(f"{r['env']:<22}{r['control_period_s']:>11.3f}s{r['substeps']:>9}{r['integrator']:>13}"
              f"{r['steps_per_s']:>9.0f}{r['steps_per_s_unwrapped']:>10.0f}{r['ratio_to_ant_v5']:>8.2f}×"
              f"{r['ratio_to_counterpart']:>7.2f}×"
              f"{r['best_steps_per_s']:>8.0f}{r['best_ratio_to_ant_v5']:>7.2f}×"
              f"{r['sim_seconds_per_wall_second']:>8.0f}")
    out: dict[str, Any] = {"steps": args.steps, "repeats": args.repeats, "seed": args.seed,
                           "machine": platform.processor() or platform.machine(),
                           "mujoco": mujoco.__version__, "gymnasium": gym.__version__, "speed": rows}
    if args.ant_integrators:
        irows = bench_ant_integrators(args.episodes, args.length, args.seed)
        print(f"\nant integration schemes, {args.episodes} episodes × {args.length} actions (0.2 s each) "
              "from rest in an open arena: uniform random actions, then an open-loop trot")
        print(f"{'scheme':<32}{'steps/s':>9}{'net m/s':>9}{'z mean':>8}{'z p5':>7}{'z p95':>7}"
              f"{'flip eps':>9}{'peak |qd|':>10}{'warn':>6}{'trot m/s':>14}")
        for r in irows:
            print(f"{r['scheme']:<32}{r['steps_per_s']:>9.0f}{r['net_speed_m_per_s']:>9.3f}"
                  f"{r['torso_z_mean']:>8.3f}{r['torso_z_p5']:>7.3f}{r['torso_z_p95']:>7.3f}"
                  f"{r['episodes_with_flip']:>9.2f}{r['peak_joint_speed']:>10.2f}{r['mujoco_warnings']:>6}"
                  f"{r['trot_speed_m_per_s']:>8.3f}±{r['trot_speed_std']:.3f}")
        out["ant_integrators"] = {"episodes": args.episodes, "length": args.length, "rows": irows}
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
