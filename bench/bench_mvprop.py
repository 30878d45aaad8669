"""Benchmark: MVProp value propagation and whole planner updates, fast engines vs the naive loop.

Side by side in one process, interleaved round by round (so machine load hits all alike):

* batch-1 forward of ``MVProp`` (propagation convs + value iteration) on a 24×24 maze grid:
  naive loop of k = 35 ``F.max_pool2d`` (the authors' setting), the torch separable fixed-point
  iteration, and the numba max-product search; plus ``HiDePlanner.select`` and ``plan`` at batch 1;
* a whole planner training update (value maps, learned window, double-DQN target, Bellman + backward +
  Adam + Polyak; ``PlannerLearner.update``) at batch 1024 on 24×24 grids, with the naive MVProp
  (k = 35, one value map per sample — what a straightforward implementation does) against the numba
  engine with and without de-duplication of (grid, goal) pairs. Two batch kinds: ``one-maze`` (one 6×6
  maze, random goals/poses: the paper's training setting) and ``distinct`` (1024 different random
  grids, where de-duplication cannot help).

    .venv/bin/python bench/bench_mvprop.py              # table + results/bench/mvprop.json
    .venv/bin/python bench/bench_mvprop.py --rounds 2 --threads 1
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numba
import numpy as np
import torch

from hide.agents.grid import occupancy_from_rows
from hide.planners.learner import PlannerLearner, PlannerLearnerConfig, PlannerReplay
from hide.planners.mvprop import MVProp
from hide.planners.planner import HiDePlanner, PlannerConfig

MAZE = ["######", "#S#..#", "#.#.##", "#...##", "##...#", "####G#"]  # 6×6 cells → 24×24 px
ROOT = Path(__file__).resolve().parents[1]


def _median_ms(fn, n: int) -> float:
    fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def _random_grids(n: int, rng: np.random.Generator) -> np.ndarray:
    cells = (rng.random((n, 6, 6)) > 0.3).astype(np.float32)
    cells[:, [0, -1], :] = 0
    cells[:, :, [0, -1]] = 0
    return np.kron(cells, np.ones((1, 4, 4), np.float32))


def _replay(kind: str, rng: np.random.Generator, size: int = 4096) -> PlannerReplay:
    buf = PlannerReplay(size)
    grids = [occupancy_from_rows(MAZE, 4)] if kind == "one-maze" else list(_random_grids(size, rng))
    for i in range(size):
        g = grids[i % len(grids)]
        free = np.argwhere(g > 0.5)
        s = free[rng.integers(len(free))] + rng.random(2)
        a = np.clip(np.floor(s + rng.normal(0, 2, 2)), 0, 23).astype(int)
        buf.add(g, free[rng.integers(len(free))], s, a, -1.0, a + 0.5, bool(rng.random() < 0.1), a + 0.5 - s)
    return buf


def bench_forward(rounds: int, reps: int) -> dict[str, float]:
    torch.manual_seed(0)
    grid = torch.from_numpy(occupancy_from_rows(MAZE, 4))[None]
    goal = torch.tensor([[21, 17]])
    mv = MVProp()
    planner = HiDePlanner(PlannerConfig())
    from hide.agents.grid import GridFrame

    frame = GridFrame(24, 24, 1.0)
    occ = grid[0].numpy()

    def run(impl: str, k: int | None = 35):
        def f():
            mv.impl, mv.naive_k = impl, k
            with torch.no_grad():
                mv(grid, goal)
        return f

    cases = {"naive k=35 (max_pool2d loop)": run("naive", 35),
             "naive to fixed point": run("naive", None),
             "torch separable fixed point": run("torch"),
             "numba max-product": run("numba"),
             "planner.select (numba, learned window)": lambda: planner.select(grid, goal, torch.tensor([[6.5, 5.5]])),
             "planner.plan (numpy in/out)": lambda: planner.plan(occ, frame, [-6.0, 6.0], [6.0, -10.0])}
    res: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            res[name].append(_median_ms(fn, reps))
    return {k: statistics.median(v) for k, v in res.items()}


def bench_updates(kind: str, rounds: int, batch: int) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(0)
    buf = _replay(kind, rng)
    configs = {"naive k=35": ("naive", False), "numba, no dedup": ("numba", False)}
    if kind == "one-maze":
        configs["naive k=35 + dedup"] = ("naive", True)
    configs["numba + dedup"] = ("numba", True)
    learners = {}
    for name, (impl, dedup) in configs.items():
        torch.manual_seed(0)
        planner = HiDePlanner(PlannerConfig())
        learner = PlannerLearner(planner, PlannerLearnerConfig(batch_size=batch, dedup=dedup))
        for m in (learner.planner.mvprop, learner.target.mvprop):
            m.impl, m.naive_k = impl, 35
        learner.update(buf.sample(batch, rng))  # warm-up (numba compile, allocator)
        learners[name] = learner
    times: dict[str, list[float]] = {k: [] for k in configs}
    batches = [buf.sample(batch, rng) for _ in range(rounds)]
    for b in batches:
        for name, learner in learners.items():
            t = time.perf_counter()
            learner.update(b)
            times[name].append(time.perf_counter() - t)
    out = {}
    for name, ts in times.items():
        ms = statistics.median(ts) * 1e3
        out[name] = {"ms_per_update": ms, "updates_per_s": 1e3 / ms}
    base = out["naive k=35"]["ms_per_update"]
    for v in out.values():
        v["speedup_vs_naive"] = base / v["ms_per_update"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median reported)")
    ap.add_argument("--reps", type=int, default=200, help="batch-1 calls per round")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    ap.add_argument("--only", choices=["forward", "updates"], default=None, help="run one part only")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "mvprop.json")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    fwd: dict[str, float] = {}
    if args.only != "updates":
        fwd = bench_forward(args.rounds, args.reps)
        print(f"\nbatch-1 forward, 24×24 grid (median ms, torch threads {torch.get_num_threads()})")
        base = fwd["naive k=35 (max_pool2d loop)"]
        print(f"{'engine':42s} {'ms':>8s} {'× naive':>8s}")
        for k, v in fwd.items():
            print(f"{k:42s} {v:8.3f} {base / v:8.1f}")

    upd = {}
    for kind in (("one-maze", "distinct") if args.only != "forward" else ()):
        upd[kind] = bench_updates(kind, args.rounds, args.batch)
        print(f"\nplanner update, batch {args.batch}, 24×24, {kind} (median over {args.rounds} rounds)")
        print(f"{'variant':24s} {'ms/update':>10s} {'updates/s':>10s} {'× naive':>8s}")
        for k, v in upd[kind].items():
            print(f"{k:24s} {v['ms_per_update']:10.1f} {v['updates_per_s']:10.2f} {v['speedup_vs_naive']:8.1f}")

    args.out.parent.mkdir(parents=True, exist_ok=True)
    result = {"forward_batch1_ms": fwd, "update_batch": args.batch, "updates": upd,
              "rounds": args.rounds, "torch_threads": torch.get_num_threads(),
              "numba_threads": numba.get_num_threads(), "torch": torch.__version__,
              "machine": platform.processor() or platform.machine(),
              "command": "bench/bench_mvprop.py " + " ".join(f"--{k}={v}" for k, v in vars(args).items()
                                                           if k != "out")}
    args.out.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
