"""Benchmark: training throughput of a legged body's arena controller, the engine against today's trainer, the
physics and the learner's limits, and Stable-Baselines3 on the same task — env steps per second end to end, and
where each row's time goes.

Rows (each runs ``--seconds`` of wall clock, one after another in one process, with one BLAS/torch thread):

* ``mj_step`` — raw physics of one env: ``mj_step(nstep=frame_skip)`` under random actions, reset on a fall;
* ``arena xN, T threads`` — the engine's collector (:class:`~hide.agents.vec_arena.VecArena`): N envs stepped on T
  threads under random actions, reset on a fall (the physics ceiling of the engine);
* ``today: TD3 locomotion`` — ``hide train BODY --method locomotion`` as it was run (hidden 128×128, batch 256,
  one update per env step, a 16-goal probe every 50 episodes), after its random warm-up;
* ``engine: PPO`` — ``hide train BODY --method ppo`` with its defaults (64 envs on 2 threads);
* ``limit: TD3 update`` / ``limit: PPO update`` — the learner's FLOP limit: only the matrix products of one update
  (forward and backward of actor and critics at the same shapes), as env steps/s at the trainer's update ratio;
* ``SB3 TD3`` / ``SB3 SAC`` / ``SB3 PPO`` — Stable-Baselines3 (``hide[sb3]``) on the same task as a gymnasium env
  (:class:`ArenaTask`: the same reward, falls and goals), the same network sizes;
  PPO on 8 envs (DummyVecEnv) × 512 steps, minibatch 1024, 10 epochs: the engine's 4,096-step batch.

    .venv/bin/python bench/bench_training.py --body humanoid --seconds 30 --json results/bench/training.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: one BLAS thread, as the trainers run

import numpy as np  # noqa: E402
import torch  # noqa: E402

from hide.training.locomotion import step_reward  # noqa: E402

BODIES = ("humanoid", "ant")


# --- the task as a gymnasium env (for SB3) -------------------------------------------------------------------
def arena_task(body: str, horizon: int = 200, bound: float = 2.0, cap: int = 1000, seed: int = 0) -> Any:
    """The locomotion task as one gymnasium env: observation ``[proprioception, target − xy]``, the dense reward
    of :func:`~hide.training.locomotion.step_reward`, a fall terminal, a new goal every ``horizon`` steps."""
    import gymnasium as gym

    from hide.agents.vec_arena import VecArena

    class ArenaTask(gym.Env):
        def __init__(self) -> None:
            self.arena = VecArena(body, 1)
            spec = self.arena.spec
            self.spec_ = spec
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (spec.obs_dim + 2,), np.float32)
            self.action_space = gym.spaces.Box(spec.action_low, spec.action_high, (spec.action_dim,), np.float32)
            self.rng = np.random.default_rng(seed)

        def _obs(self) -> np.ndarray:
            proprio, xy, fell = self.arena.observe()
            self.xy, self.fell = xy[0], bool(fell[0])
            return np.concatenate([proprio[0], (self.target - self.xy).astype(np.float32)])

        def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
            self.arena.reset([0], self.rng)
            _, xy, _ = self.arena.observe()
            self.target = xy[0] + self.rng.uniform(-bound, bound, 2)
            self.t = 0
            return self._obs(), {}

        def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
            xy = self.xy
            self.arena.step(np.asarray(action)[None])
            obs = self._obs()
            r = float(step_reward(xy, self.xy, self.target, action, control_period=self.spec_.control_period,
                                  progress_weight=1.25, alive_bonus=5.0, ctrl_cost=0.1))
            self.t += 1
            if self.t % horizon == 0:
                self.target = self.xy + self.rng.uniform(-bound, bound, 2)
                obs = self._obs()
            return obs, r, self.fell, self.t >= cap, {}

    return ArenaTask()


# --- rows ----------------------------------------------------------------------------------------------------
def row_mj_step(body: str, seconds: float) -> dict[str, Any]:
    from hide.agents.vec_arena import VecArena

    arena = VecArena(body, 1)
    rng = np.random.default_rng(0)
    arena.reset([0], rng)
    import mujoco

    d, m, skip = arena.datas[0], arena.model, arena.spec.frame_skip
    lo, hi = arena.spec.action_low, arena.spec.action_high
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        d.ctrl[:] = rng.uniform(lo, hi, arena.spec.action_dim)
        mujoco.mj_step(m, d, nstep=skip)
        steps += 1
        if arena.bindings[0].extra_info().get("flipped"):
            arena.reset([0], rng)
    return {"env_steps_per_s": steps / (time.perf_counter() - t0), "split": {"physics": 1.0}}


def row_arena(body: str, seconds: float, n: int, threads: int) -> dict[str, Any]:
    from hide.agents.vec_arena import VecArena

    arena = VecArena(body, n, threads=threads)
    rng = np.random.default_rng(0)
    arena.reset(range(n), rng)
    lo, hi, dim = arena.spec.action_low, arena.spec.action_high, arena.spec.action_dim
    steps, t_step, t0 = 0, 0.0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a = rng.uniform(lo, hi, (n, dim))
        t1 = time.perf_counter()
        arena.step(a)
        t_step += time.perf_counter() - t1
        _, _, fell = arena.observe()
        if fell.any():
            arena.reset(np.flatnonzero(fell), rng)
        steps += n
    total = time.perf_counter() - t0
    arena.close()
    return {"env_steps_per_s": steps / total, "split": {"physics": t_step / total, "rest": 1 - t_step / total}}


def row_td3_today(body: str, seconds: float, run_dir: Path) -> dict[str, Any]:
    from hide.training.locomotion import LocomotionTrainConfig, LocomotionTrainer

    trainer = LocomotionTrainer(LocomotionTrainConfig(body=body, hidden=(128, 128), random_steps=2_000,
                                                      checkpoint_every_s=1e9), run_dir)
    while trainer.counters.env_steps < trainer.config.random_steps + 1:  # past the warm-up: the steady state
        trainer.train_episode()
    times = {"env": 0.0, "update": 0.0, "probe": 0.0}
    env_step, updates, probe = trainer.env.step, trainer.controller_learner.updates, trainer.greedy_probe

    def timed(name: str, fn: Any) -> Any:
        def wrapper(*a: Any, **kw: Any) -> Any:
            t = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                times[name] += time.perf_counter() - t
        return wrapper

    trainer.env.step = timed("env", env_step)
    trainer.controller_learner.updates = timed("update", updates)
    trainer.greedy_probe = timed("probe", probe)
    steps0, t0 = trainer.counters.env_steps, time.perf_counter()
    trainer.train(progress=False, stop_after_s=seconds)
    total = time.perf_counter() - t0
    split = {k: v / total for k, v in times.items()}
    split["rest"] = 1 - sum(split.values())
    return {"env_steps_per_s": (trainer.counters.env_steps - steps0) / total, "split": split}


def row_ppo_engine(body: str, seconds: float, run_dir: Path) -> dict[str, Any]:
    from hide.training.ppo import PPOLocomotionConfig, PPOLocomotionTrainer

    config = PPOLocomotionConfig(body=body, checkpoint_every_s=1e9)
    trainer = PPOLocomotionTrainer(config, run_dir)
    probes = 0
    probe = trainer.probe

    def counted() -> dict[str, float]:
        nonlocal probes
        probes += 1
        return probe()

    trainer.probe = counted
    t0 = time.perf_counter()
    trainer.train(progress=False, stop_after_s=seconds)
    total = time.perf_counter() - t0
    trainer.arena.close()
    times = dict(trainer.counters.time_split_s)
    # A short window holds the first and the last probe; a long run probes once per probe_every_steps. Count the
    # probe at that steady share: its measured seconds per probe against the training time between two probes.
    per_probe = times.pop("probe") / max(probes, 1)
    training = total - per_probe * probes
    rate = trainer.counters.env_steps / training
    between = config.probe_every_steps / rate
    wall = between + per_probe
    split = {k: v / training * between / wall for k, v in times.items()}
    split["probe"] = per_probe / wall
    split["rest"] = 1 - sum(split.values())
    return {"env_steps_per_s": config.probe_every_steps / wall, "split": split,
            "note": f"probe ({config.probe_goals} goals, {per_probe:.1f} s) every {config.probe_every_steps:,} steps"}


def _matmul_seconds(shapes: list[tuple[int, int, int, bool]], seconds: float) -> float:
    """Seconds per round of the products ``(m×k)·(k×n)`` listed; each with ``backward`` adds the two products of
    its backward pass (the input's and the weight's gradient)."""
    mats = [(torch.randn(m, k), torch.randn(k, n), backward) for m, k, n, backward in shapes]
    rounds, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a, b, backward in mats:
            c = a @ b
            if backward:
                torch.mm(c, b.t())
                torch.mm(a.t(), c)
        rounds += 1
    return (time.perf_counter() - t0) / rounds


def _mlp_shapes(batch: int, sizes: list[int], backward: bool = True) -> list[tuple[int, int, int, bool]]:
    return [(batch, a, b, backward) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]


def row_td3_limit(obs: int, act: int, seconds: float, hidden: int = 128, batch: int = 256) -> dict[str, Any]:
    x = obs + 2
    sizes_actor, sizes_critic = [x, hidden, hidden, act], [x + act, hidden, hidden, 1]
    # one update: the target actor and both target critics forward; both critics forward and backward; and on
    # every second update (policy delay 2) the actor through one critic, forward and backward
    shapes = (_mlp_shapes(batch, sizes_actor, False) + _mlp_shapes(batch, sizes_critic, False) * 2
              + _mlp_shapes(batch, sizes_critic) * 2)
    delayed = _mlp_shapes(batch, sizes_actor) + _mlp_shapes(batch, sizes_critic)
    per_update = _matmul_seconds(shapes, seconds / 2) + _matmul_seconds(delayed, seconds / 2) / 2
    return {"env_steps_per_s": 1.0 / per_update, "split": {"matmul": 1.0}, "note": "UTD 1"}


def row_ppo_limit(obs: int, act: int, seconds: float) -> dict[str, Any]:
    from hide.training.ppo import PPOConfig, PPOLocomotionConfig

    c, lc = PPOLocomotionConfig(), PPOConfig()
    x = obs + 2
    shapes = (_mlp_shapes(lc.minibatch, [x, *c.hidden, act]) +
              _mlp_shapes(lc.minibatch, [x, *lc.critic_hidden, 1]))
    per_minibatch = _matmul_seconds(shapes, seconds)
    batch = c.n_envs * c.rollout_steps
    per_iteration = per_minibatch * lc.epochs * (batch // lc.minibatch)
    return {"env_steps_per_s": batch / per_iteration, "split": {"matmul": 1.0}, "note": "update only"}


def row_sb3(body: str, algo: str, seconds: float) -> dict[str, Any]:
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    class StopAfter(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < seconds

    if algo == "PPO":
        env = DummyVecEnv([lambda i=i: arena_task(body, seed=i) for i in range(8)])
        model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=1024, n_epochs=10, device="cpu",
                        policy_kwargs={"net_arch": [256, 256]}, seed=0)
    else:
        cls = getattr(sb3, algo)
        model = cls("MlpPolicy", arena_task(body), learning_starts=1_000, batch_size=256, device="cpu",
                    policy_kwargs={"net_arch": [128, 128]}, seed=0, buffer_size=200_000)
        # past the warm-up (no updates): measure the steady state
        model.learn(total_timesteps=1_001)
    steps0 = model.num_timesteps
    cb = StopAfter()
    t0 = time.perf_counter()
    model.learn(total_timesteps=10**9, callback=cb, reset_num_timesteps=False)
    total = time.perf_counter() - t0
    return {"env_steps_per_s": (model.num_timesteps - steps0) / total, "split": {}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", choices=BODIES, default="humanoid")
    parser.add_argument("--seconds", type=float, default=30.0, help="wall clock per row")
    parser.add_argument("--json", type=Path, default=None, help="write the rows here")
    parser.add_argument("--skip", action="append", default=[], help="leave out rows whose name contains this")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error("--seconds must be > 0")
    torch.set_num_threads(1)
    import tempfile

    from hide.agents.bodies import get_body

    spec = get_body(args.body).spec
    rows: list[tuple[str, Any]] = [
        ("mj_step", lambda: row_mj_step(args.body, args.seconds)),
        ("arena x64, 1 thread", lambda: row_arena(args.body, args.seconds, 64, 1)),
        ("arena x64, 2 threads", lambda: row_arena(args.body, args.seconds, 64, 2)),
        ("limit: TD3 update", lambda: row_td3_limit(spec.obs_dim, spec.action_dim, min(args.seconds, 5))),
        ("limit: PPO update", lambda: row_ppo_limit(spec.obs_dim, spec.action_dim, min(args.seconds, 5))),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        rows += [
            ("today: TD3 locomotion", lambda: row_td3_today(args.body, args.seconds, Path(tmp) / "td3")),
            ("engine: PPO", lambda: row_ppo_engine(args.body, args.seconds, Path(tmp) / "ppo")),
            ("SB3 TD3", lambda: row_sb3(args.body, "TD3", args.seconds)),
            ("SB3 SAC", lambda: row_sb3(args.body, "SAC", args.seconds)),
            ("SB3 PPO", lambda: row_sb3(args.body, "PPO", args.seconds)),
        ]
        results: dict[str, Any] = {}
        for name, fn in rows:
            if any(s in name for s in args.skip):
                continue
            if name.startswith("SB3"):
                try:
                    import stable_baselines3  # noqa: F401
                except ImportError:
                    print(f"{name}: skipped (pip install 'hide[sb3]')", file=sys.stderr)
                    continue
            results[name] = fn()
            print(f"{name:<24} {results[name]['env_steps_per_s']:>9,.0f} env steps/s", file=sys.stderr)
    today = results.get("today: TD3 locomotion", {}).get("env_steps_per_s")
    print(f"\n{args.body}, {args.seconds:g} s per row, 1 BLAS/torch thread per process")
    print(f"{'row':<24} {'env steps/s':>11} {'× today':>8}  time split")
    for name, r in results.items():
        ratio = f"{r['env_steps_per_s'] / today:.2f}" if today else "—"
        split = ", ".join(f"{k} {v:.0%}" for k, v in r["split"].items())
        print(f"{name:<24} {r['env_steps_per_s']:>11,.0f} {ratio:>8}  {split}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"body": args.body, "seconds": args.seconds, "machine": platform.machine(),
                                         "processor": platform.processor(), "cpus": os.cpu_count(),
                                         "loadavg_at_end": os.getloadavg(), "rows": results}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
