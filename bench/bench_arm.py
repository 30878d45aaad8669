"""Arm push task speed: robosuite's defaults vs our tuned settings, side by side in one run.

Rows (every env gets the same seeded random actions, interleaved over ``--repeats`` so load changes
on the shared machine hit every row alike; the table reports medians):

* ``robosuite Lift (defaults)`` — the library's own Panda task, state-only (cameras off), default
  controller (OSC_POSE), 2 ms timestep, ``hard_reset=True``: the reference point;
* ``ArmPushEnv @ robosuite defaults`` — our task with robosuite's physics defaults (2 ms → 25
  substeps per 20 Hz action, ``hard_reset=True``, robosuite observables on);
* ``… soft reset, no observables`` — same physics, ``hard_reset=False``, robosuite observables off;
* ``ArmPushEnv tuned`` — the env's defaults (5 ms → 10 substeps);
* ``… 5 substeps`` — 10 ms, faster, shown to justify not going further.

Besides steps/s and reset time, a scripted push (cube from x = −5 cm toward x = +10 cm, 60 actions)
checks that a coarser timestep does not change what the task does: ``push dev`` is the distance of
the final cube xy from the 25-substep run's (mm).

    .venv/bin/python bench/bench_arm.py [--steps 200] [--repeats 2] [--resets 3]

Writes ``results/bench/arm.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from hide.agents.arm.push_env import ArmPushEnv
from hide.agents.arm.scripted import ScriptedPusher
from hide.agents.arm.table import empty_table_layout, load_random_set

ROWS = (
    # label, ArmPushEnv kwargs (None: robosuite Lift)
    ("robosuite Lift (defaults)", None),
    ("ArmPushEnv @ robosuite defaults", {"substeps": 25, "hard_reset": True, "robosuite_observables": True}),
    ("ArmPushEnv 25 substeps, soft reset, no observables", {"substeps": 25}),
    ("ArmPushEnv tuned (10 substeps = 5 ms)", {"substeps": 10}),
    ("ArmPushEnv 5 substeps = 10 ms", {"substeps": 5}),
)
TUNED = "ArmPushEnv tuned (10 substeps = 5 ms)"
DEFAULTS = "ArmPushEnv @ robosuite defaults"


class _LiftAdapter:
    """robosuite's Lift behind the same ``reset``/``step`` calls as ArmPushEnv (7-D OSC_POSE action)."""

    def __init__(self, seed: int) -> None:
        from robosuite.environments.manipulation.lift import Lift

        self.env = Lift("Panda", use_camera_obs=False, has_offscreen_renderer=False, has_renderer=False,
                        ignore_done=True, seed=seed)
        self.substeps = round(self.env.control_timestep / self.env.model_timestep)

    def reset(self, seed: int | None = None, options: Any = None) -> None:
        self.env.reset()

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict]:
        full = np.zeros(self.env.action_dim)
        full[0:3] = action
        obs, reward, done, info = self.env.step(full)
        return obs, reward, False, False, info


def _make(kwargs: dict[str, Any] | None, seed: int, layouts: list) -> Any:
    if kwargs is None:
        return _LiftAdapter(seed)
    return ArmPushEnv(layouts, seed=seed, max_steps=10**9, **kwargs)


def _rate(env: Any, actions: np.ndarray) -> float:
    step = env.step
    t0 = time.perf_counter()
    for a in actions:
        step(a)
    return len(actions) / (time.perf_counter() - t0)


def _reset_ms(env: Any, n: int, layouts: list) -> float:
    times = []
    for k in range(n):
        opts = None if isinstance(env, _LiftAdapter) else {"layout": layouts[k % len(layouts)]}
        t0 = time.perf_counter()
        env.reset(seed=k, options=opts)
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def _scripted_push(env: ArmPushEnv, steps: int = 60) -> np.ndarray:
    env.reset(seed=0, options={"layout": env.layouts[0], "start": (-0.05, 0.0), "goal": (0.10, 0.0)})
    policy = ScriptedPusher()
    for _ in range(steps):
        env.step(policy.act(env))
    return env.cube_xy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="random actions per repeat and row")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--resets", type=int, default=3, help="timed resets per row (layout switches)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="results/bench/arm.json")
    args = parser.parse_args()

    # An empty table first (the scripted push needs a clear path), then cluttered layouts: resets
    # switch layouts, so the reset time includes moving the obstacle pool.
    layouts = [empty_table_layout()] + load_random_set("complex")[:4]
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1, 1, size=(args.steps, 3))
    made = []
    for label, kwargs in ROWS:
        t0 = time.perf_counter()
        env = _make(kwargs, args.seed, layouts)
        build_s = time.perf_counter() - t0
        env.reset(seed=args.seed)
        _rate(env, actions[: min(50, args.steps)])  # warm-up: numba JIT in robosuite, caches
        made.append((label, kwargs, env, build_s))

    rates: dict[str, list[float]] = {label: [] for label, *_ in made}
    for _ in range(args.repeats):
        for label, _, env, _ in made:
            env.reset(seed=args.seed)
            rates[label].append(_rate(env, actions))

    reference_push = None
    rows = []
    for label, kwargs, env, build_s in made:
        push_xy = None
        if isinstance(env, ArmPushEnv):
            push_xy = _scripted_push(env)
            if kwargs.get("substeps") == 25 and reference_push is None:
                reference_push = push_xy
        rows.append({
            "env": label,
            "substeps": int(env.substeps) if isinstance(env, _LiftAdapter) else env.body_spec.frame_skip,
            "timestep_s": float(env.env.model_timestep) if isinstance(env, _LiftAdapter)
            else env.body_spec.timestep,
            "hard_reset": bool(env.env.hard_reset) if isinstance(env, _LiftAdapter) else bool(kwargs.get("hard_reset")),
            "steps_per_s": statistics.median(rates[label]),
            "steps_per_s_all": rates[label],
            "reset_ms": _reset_ms(env, args.resets, layouts),
            "build_s": build_s,
            "push_final_xy": None if push_xy is None else push_xy.tolist(),
        })
    for row in rows:
        xy = row["push_final_xy"]
        row["push_dev_mm"] = None if xy is None or reference_push is None else \
            1000 * float(np.linalg.norm(np.asarray(xy) - reference_push))

    base = next(r for r in rows if r["env"] == DEFAULTS)
    tuned = next(r for r in rows if r["env"] == TUNED)
    print(f"{'env':<52} {'sub':>4} {'steps/s':>8} {'×def':>6} {'reset ms':>9} {'push dev mm':>12}")
    for r in rows:
        dev = "" if r["push_dev_mm"] is None else f"{r['push_dev_mm']:.1f}"
        print(f"{r['env']:<52} {r['substeps']:>4} {r['steps_per_s']:>8.0f} "
              f"{r['steps_per_s'] / base['steps_per_s']:>6.2f} {r['reset_ms']:>9.1f} {dev:>12}")
    print(f"tuned vs robosuite defaults: {tuned['steps_per_s'] / base['steps_per_s']:.2f}× steps/s, "
          f"reset {base['reset_ms'] / tuned['reset_ms']:.0f}× faster")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "bench": "arm", "steps": args.steps, "repeats": args.repeats, "resets": args.resets,
        "seed": args.seed, "machine": platform.processor() or platform.machine(), "rows": rows,
        "speedup_tuned_vs_defaults": tuned["steps_per_s"] / base["steps_per_s"],
        "reset_speedup_tuned_vs_defaults": base["reset_ms"] / tuned["reset_ms"],
    }, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
