"""Benchmark: DDPG controller updates/s, hide's lean learner vs a straightforward implementation.

Both run the same algorithm (bounded-Q critic, target actor + critic, Adam, Polyak τ) on the same batches,
interleaved round by round in one process so that machine load hits both alike. The straightforward one
is what one writes first: ``nn.Sequential`` networks, default Adam, ``zero_grad()`` + full ``backward()``
for both losses (the actor loss also fills the critic's weight gradients) and a per-parameter Polyak loop.

Also measured: ``DDPGLearner.updates`` end to end (sampling from a 100 k ``ReplayBuffer`` included) and
greedy ``act`` latency at batch 1 (numpy path vs a torch forward).

    .venv/bin/python bench/bench_ddpg.py                 # table + results/bench/ddpg.json
    .venv/bin/python bench/bench_ddpg.py --rounds 3 --updates 50 --threads 1
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hide.controllers import Controller, ControllerConfig, DDPGConfig, DDPGLearner, ReplayBuffer

H = 40
BODIES = {"ball": (4, 2), "ant": (27, 8)}


class NaiveDDPG:
    """The straightforward DDPG update (same maths as :class:`DDPGLearner`), as a baseline."""

    def __init__(self, obs_dim: int, action_dim: int, goal_dim: int = 2, hidden: int = 64) -> None:
        def mlp(i: int, o: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(i, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, o))
        self.actor = mlp(obs_dim + goal_dim, action_dim)
        self.critic = mlp(obs_dim + goal_dim + action_dim, 1)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critic = copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=1e-3)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=1e-3)
        self.offset = -math.log(H / 0.067 - 1)

    def q(self, net: nn.Module, obs, goal, action) -> torch.Tensor:
        return -H * torch.sigmoid(net(torch.cat([obs, goal, action], 1)) + self.offset)

    def update(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        with torch.no_grad():
            next_action = torch.tanh(self.target_actor(torch.cat([b["next_obs"], b["next_goal"]], 1)))
            q_next = self.q(self.target_critic, b["next_obs"], b["next_goal"], next_action)
            y = torch.clamp(b["reward"].unsqueeze(1) + 0.98 * (1 - b["done"].unsqueeze(1)) * q_next, -H, 0)
        q = self.q(self.critic, b["obs"], b["goal"], b["action"])
        critic_loss = nn.functional.mse_loss(q, y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        action = torch.tanh(self.actor(torch.cat([b["obs"], b["goal"]], 1)))
        actor_loss = -self.q(self.critic, b["obs"], b["goal"], action).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        for net, target in ((self.actor, self.target_actor), (self.critic, self.target_critic)):
            for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                tp.data.mul_(1 - 0.05).add_(0.05 * p.data)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(),
                "q_mean": q.mean().item(), "target_mean": y.mean().item()}


def make_buffer(obs_dim: int, action_dim: int, n: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer({"obs": (obs_dim,), "goal": (2,), "action": (action_dim,), "reward": (),
                        "next_obs": (obs_dim,), "next_goal": (2,), "done": ()}, capacity=n)
    done = (rng.random(n) < 0.1).astype(np.float32)
    buf.add_batch(obs=rng.normal(size=(n, obs_dim)), goal=rng.uniform(-5, 5, (n, 2)),
                  action=rng.uniform(-1, 1, (n, action_dim)), reward=done - 1,
                  next_obs=rng.normal(size=(n, obs_dim)), next_goal=rng.uniform(-5, 5, (n, 2)), done=done)
    return buf


def per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def bench_case(body: str, batch: int, threads: int, rounds: int, n: int) -> dict:
    torch.set_num_threads(threads)
    obs_dim, action_dim = BODIES[body]
    torch.manual_seed(0)
    buf = make_buffer(obs_dim, action_dim, 100_000)
    rng = np.random.default_rng(0)
    batches = [{k: v.contiguous() for k, v in buf.sample(batch, rng).items()} for _ in range(8)]
    naive = NaiveDDPG(obs_dim, action_dim)
    def learner(backend: str) -> DDPGLearner:
        return DDPGLearner(Controller(ControllerConfig(obs_dim=obs_dim, action_dim=action_dim), seed=0),
                           DDPGConfig(batch_size=batch, warmup=0, backend=backend))
    lean, lean_autograd = learner("manual"), learner("autograd")
    it = iter(range(10**9))
    runs = {
        "naive update": lambda: naive.update(batches[next(it) % 8]),
        "hide autograd": lambda: lean_autograd.update(batches[next(it) % 8]),
        "hide update": lambda: lean.update(batches[next(it) % 8]),
        "hide updates()+sampling": lambda: lean.updates(buf, 1, rng),
    }
    for fn in runs.values():                       # warm-up: allocator, Adam state, oneDNN kernels
        per_call(fn, 10)
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(rounds):
        for name, fn in runs.items():              # interleaved: load drifts affect all alike
            times[name].append(per_call(fn, n))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"body": body, "obs_dim": obs_dim, "action_dim": action_dim, "batch": batch, "threads": threads,
            "ms": {k: v * 1e3 for k, v in med.items()},
            "updates_per_s": {k: 1.0 / v for k, v in med.items()},
            "speedup_update": med["naive update"] / med["hide update"],
            "speedup_autograd": med["naive update"] / med["hide autograd"]}


def bench_act(threads: int, rounds: int, n: int = 2000) -> dict:
    torch.set_num_threads(threads)
    ctrl = Controller(ControllerConfig(obs_dim=27, action_dim=8), seed=0)
    obs, goal = np.random.default_rng(0).normal(size=27), np.array([1.0, -2.0])

    def torch_act() -> np.ndarray:
        with torch.inference_mode():
            return ctrl(torch.as_tensor(obs, dtype=torch.float32)[None],
                        torch.as_tensor(goal, dtype=torch.float32)[None])[0].numpy()

    runs = {"torch forward": torch_act, "Controller.act": lambda: ctrl.act(obs, goal)}
    for fn in runs.values():
        per_call(fn, 200)
    times = {k: statistics.median(per_call(fn, n) for _ in range(rounds)) for k, fn in runs.items()}
    return {"threads": threads, "us": {k: v * 1e6 for k, v in times.items()},
            "speedup": times["torch forward"] / times["Controller.act"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--updates", type=int, default=100, help="updates per timed block")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--out", default="results/bench/ddpg.json")
    args = ap.parse_args()
    threads = [int(t) for t in args.threads.split(",")]
    torch.set_flush_denormal(True)
    cases = [bench_case(body, batch, t, args.rounds, args.updates)
             for t in threads for body in BODIES for batch in (1024, 256)]
    acts = [bench_act(t, args.rounds) for t in threads]

    print(f"DDPG update, 3×64 MLPs, H={H}; median of {args.rounds} rounds × {args.updates} updates")
    print("columns: naive = straightforward DDPG; autograd = hide, backend='autograd'; hide = hide default "
          "(backend='manual'); ratio = naive/hide; +sampl = hide updates() incl. ReplayBuffer sampling")
    print(f"{'body':5} {'obs':>3} {'batch':>5} {'thr':>3} | {'naive ms':>8} {'autograd':>8} {'hide ms':>8} "
          f"{'ratio':>6} | {'naive up/s':>10} {'hide up/s':>9} {'+sampl up/s':>11}")
    for c in cases:
        ms, ups = c["ms"], c["updates_per_s"]
        print(f"{c['body']:5} {c['obs_dim']:>3} {c['batch']:>5} {c['threads']:>3} | {ms['naive update']:8.3f} "
              f"{ms['hide autograd']:8.3f} {ms['hide update']:8.3f} {c['speedup_update']:5.2f}× | "
              f"{ups['naive update']:10.0f} {ups['hide update']:9.0f} {ups['hide updates()+sampling']:11.0f}")
    print("\ngreedy act at batch 1 (ant, obs 27):")
    for a in acts:
        print(f"  threads {a['threads']}: torch forward {a['us']['torch forward']:.1f} µs, "
              f"Controller.act {a['us']['Controller.act']:.1f} µs ({a['speedup']:.1f}×)")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"bench": "ddpg", "torch": torch.__version__, "machine": platform.machine(),
                               "cpus": torch.get_num_threads(), "args": vars(args), "cases": cases,
                               "act": acts}, indent=2))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
