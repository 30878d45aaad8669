"""Train the example controller with SB3's SAC + HER on hide's ball body and export it for ``hide import``.

    python -m hide_sb3_example.train --steps 3000 --out runs/sb3-ball      # a few minutes' CPU at most
    hide import runs/sb3-ball --kind controller --name sb3-ball
    hide compose --planner ball --controller sb3-ball --name ball-sb3
    hide eval agent/ball-sb3 --mazes simple.maze

The task is HiDe's controller task: reach a goal a few metres away (``--goal-range``, the subgoal range the
controller declares), within the reach threshold it declares (``--threshold``), in ``--episode-steps``
actions (its horizon H), in hide's open arena (``hide/BallArena-v0``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import hide.agents  # noqa: F401 - registers the hide/... gymnasium ids
from hide.byo import ForeignLayerConfig, SB3Policy, controller_interface


class NearGoals(gym.Wrapper):
    """Goals within ``±goal_range`` m of the start (inside the arena), reached at ``|goal − xy|∞ ≤ threshold``.

    Keeps the goal-env methods (``compute_reward``/``compute_terminated``, vectorised) in step with the
    reward of :meth:`step`, so HER's relabelled rewards mean the same as the environment's.
    """

    def __init__(self, env: gym.Env, goal_range: float, threshold: float) -> None:
        super().__init__(env)
        self.goal_range, self.threshold = float(goal_range), float(threshold)

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        half = base.layout.extent(base.cell_size)[0] - base.cell_size - 0.5  # inside the wall ring
        offset = base.np_random.uniform(-self.goal_range, self.goal_range, size=2)
        goal = np.clip(obs["achieved_goal"] + offset, -half, half)
        base.set_goal(goal)
        obs = dict(obs, desired_goal=base.goal)
        info["is_success"] = bool(self.compute_terminated(obs["achieved_goal"], obs["desired_goal"]))
        return obs, info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        obs, _, _, truncated, info = self.env.step(action)
        done = bool(self.compute_terminated(obs["achieved_goal"], obs["desired_goal"]))
        info["is_success"] = done
        return obs, 0.0 if done else -1.0, done, truncated, info

    def compute_terminated(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> Any:
        diff = np.abs(np.asarray(desired_goal, np.float64) - np.asarray(achieved_goal, np.float64))
        return np.max(diff, axis=-1) <= self.threshold

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> Any:
        return self.compute_terminated(achieved_goal, desired_goal).astype(np.float64) - 1.0


def make_env(goal_range: float, threshold: float, episode_steps: int) -> gym.Env:
    return NearGoals(gym.make("hide/BallArena-v0", max_episode_steps=episode_steps), goal_range, threshold)


def reach_rate(policy: Any, env: gym.Env, episodes: int, seed: int) -> float:
    """Share of greedy episodes of ``policy.act(obs, goal_rel)`` that reach their goal (seeded)."""
    wins = 0
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        done = info["is_success"]
        while not done:
            rel = obs["desired_goal"] - obs["achieved_goal"]
            obs, _, terminated, truncated, info = env.step(policy.act(obs["observation"], rel))
            done = terminated or truncated
        wins += bool(info["is_success"])
    return wins / episodes


def train(steps: int, seed: int, goal_range: float, threshold: float, episode_steps: int,
          net_arch: list[int], eval_episodes: int, train_freq: int = 1) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """Train SAC + HER; the wrapped controller, its training record and its measured reach rate."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

    from hide_sb3_example.layers import RelativeGoalExtractor, SACBallController

    torch.manual_seed(seed)
    torch.set_num_threads(1)  # small networks: one thread is fastest, and CI machines are shared
    env = make_env(goal_range, threshold, episode_steps)
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                learning_starts=min(500, steps // 4), batch_size=128, train_freq=train_freq,
                gamma=0.95, learning_rate=1e-3, seed=seed, device="cpu",
                policy_kwargs={"net_arch": net_arch, "features_extractor_class": RelativeGoalExtractor})
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    spec = controller_interface("ball", subgoal_bounds=((-goal_range, goal_range),) * 2, threshold=threshold,
                                horizon=episode_steps, cell_size=4.0,
                                extra={"policy": "SB3 SAC actor on [obs, desired_goal - achieved_goal]",
                                       "trained_goal_range": goal_range})
    options = {"algorithm": "SAC", "obs_dim": spec.observation_dim, "action_dim": spec.action.dim,
               "net_arch": list(net_arch)}
    controller = SACBallController(ForeignLayerConfig(spec.to_dict(), options), policy=SB3Policy.from_model(model))
    training = {"algorithm": "SAC + HER (stable-baselines3, future, k=4)", "env": "hide/BallArena-v0 + NearGoals",
                "env_steps": steps, "seed": seed, "wall_clock_s": round(wall, 1), "goal_range": goal_range,
                "threshold": threshold, "episode_steps": episode_steps, "net_arch": list(net_arch),
                "train_freq": train_freq,
                "command": " ".join(["python -m hide_sb3_example.train", *sys.argv[1:]])}
    rate = reach_rate(controller, make_env(goal_range, threshold, episode_steps), eval_episodes, seed=10_000)
    results = {"arena_reach_rate": rate, "arena_reach_episodes": eval_episodes}
    return controller, training, results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hide_sb3_example.train", description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="artifact directory to write (must not exist)")
    parser.add_argument("--steps", type=int, default=3000, help="environment steps of SAC (default 3000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--goal-range", type=float, default=6.0, help="goals within ±this many metres")
    parser.add_argument("--threshold", type=float, default=0.5, help="reach test |goal − xy|∞ ≤ this (m)")
    parser.add_argument("--episode-steps", type=int, default=40, help="actions per goal (the horizon H)")
    parser.add_argument("--net-arch", type=int, nargs="+", default=[64, 64])
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--train-freq", type=int, default=1, help="environment steps per gradient step")
    parser.add_argument("--name", default="sb3-ball", help="name written into the manifest")
    args = parser.parse_args(argv)
    if args.out.exists():
        parser.error(f"--out {args.out} already exists; artifacts are immutable")
    if args.steps < 100:
        parser.error("--steps must be >= 100")

    from hide.artifact import save_artifact
    from hide.layers import export_layer

    controller, training, results = train(args.steps, args.seed, args.goal_range, args.threshold,
                                          args.episode_steps, args.net_arch, args.eval_episodes,
                                          args.train_freq)
    tensors, manifest = export_layer(controller, name=args.name, training=training, results=results)
    save_artifact(args.out, tensors, manifest)
    print(f"trained {args.steps} steps in {training['wall_clock_s']} s; arena reach rate "
          f"{results['arena_reach_rate']:.2f} over {args.eval_episodes} episodes; wrote {args.out}")
    print(f"next: hide import {args.out} --kind controller --name {args.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
