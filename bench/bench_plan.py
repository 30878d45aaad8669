"""One warm ``POST /v1/subgoal``, in-process: the batched torch planning path against the batch-1 numpy one.

    .venv/bin/python bench/bench_plan.py [--registry DIR] [--requests 200] [--rounds 10] [--out results/bench/plan.json]

Calls the route function (``hide.server.routes.planning._subgoal``) on a warm server state — grid, occupancy,
value map and line-of-sight caches filled by a first pass — with the requests of ``bench_server.py``'s warm
scenario (the complex 6×6-cell maze, 24×24 px) and of a larger maze (24×24 cells, 96×96 px), for the published
``planner/ball`` (learned window) and ``planner/ball-fixed5`` (fixed window) of the bundled registry.
``HiDePlanner.numpy_plan`` picks the path: ``False`` is the torch path (``_plan_torch``, as before), ``True`` the
numpy one (``_plan_numpy``). The two alternate in blocks of ``--requests`` over ``--rounds`` rounds, so both see the
same machine load; every request's answers are checked to name the same pixel.

Prints per-request wall time (p50, p90, p99, mean) and CPU time (process time per request over the blocks) of
each path and the old / new ratios, and writes the JSON (with the load average before and after: on a shared
machine report the ratios, not the absolute times).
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_server import warm_calls  # noqa: E402

from hide.server.app import ServerConfig, build_state  # noqa: E402
from hide.server.pool import Deadline  # noqa: E402
from hide.server.routes.planning import _subgoal  # noqa: E402
from hide.server.schemas import SubgoalRequest  # noqa: E402
from hide.store import default_root  # noqa: E402

PATHS = {"torch": False, "numpy": True}
"""Path name -> ``HiDePlanner.numpy_plan``."""


def big_maze() -> list[str]:
    """A 24×24-cell random maze (seeded), as rows."""
    from hide.agents.generator import random_layouts

    return list(random_layouts(1, seed=5, size=24)[0].rows)


def time_block(state: Any, reqs: list[SubgoalRequest]) -> tuple[list[float], float]:
    """Wall ms of each request and the block's process (CPU) ms per request."""
    walls = []
    cpu0 = time.process_time()
    for req in reqs:
        t0 = time.perf_counter()
        _subgoal(state, req, Deadline(10.0))
        walls.append((time.perf_counter() - t0) * 1e3)
    return walls, (time.process_time() - cpu0) * 1e3 / len(reqs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--registry", type=Path, default=default_root())
    ap.add_argument("--requests", type=int, default=200, help="requests per block (one block per path per round)")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "plan.json")
    args = ap.parse_args()
    load_before = os.getloadavg()
    state = build_state(ServerConfig(registry=args.registry))
    scenarios = [(f"{planner}, {label}", planner, grid) for planner in ("ball", "ball-fixed5")
                 for label, grid in (("6x6-cell maze (24x24 px)", None), ("24x24-cell maze (96x96 px)", big_maze()))]
    rows = []
    for label, planner, grid in scenarios:
        calls = warm_calls(args.requests, seed=0, **({"grid": grid} if grid else {}), planner=planner)
        reqs = [SubgoalRequest.model_validate_json(c.body) for c in calls]
        lp = state.models.planner(planner)
        answers: dict[str, list[list[int]]] = {}
        for name, flag in PATHS.items():  # warm every cache, and check the answers agree
            lp.planner.numpy_plan = flag
            answers[name] = [json.loads(_subgoal(state, r, Deadline(10.0)))["pixel"] for r in reqs]
        if answers["torch"] != answers["numpy"]:
            raise SystemExit(f"{label}: the two paths chose different pixels")
        walls: dict[str, list[float]] = {name: [] for name in PATHS}
        cpus: dict[str, list[float]] = {name: [] for name in PATHS}
        for k in range(args.rounds):
            for name in (list(PATHS) if k % 2 == 0 else list(PATHS)[::-1]):
                lp.planner.numpy_plan = PATHS[name]
                w, c = time_block(state, reqs)
                walls[name] += w
                cpus[name].append(c)
        lp.planner.numpy_plan = True
        row: dict[str, Any] = {"scenario": label, "planner": planner, "requests": len(walls["torch"])}
        for name in PATHS:
            a = np.asarray(walls[name])
            row[name] = {"p50_ms": float(np.median(a)), "p90_ms": float(np.percentile(a, 90)),
                         "p99_ms": float(np.percentile(a, 99)), "mean_ms": float(a.mean()),
                         "cpu_ms_per_request": float(np.median(cpus[name]))}
        row["ratio_p50"] = row["torch"]["p50_ms"] / row["numpy"]["p50_ms"]
        row["ratio_p99"] = row["torch"]["p99_ms"] / row["numpy"]["p99_ms"]
        row["ratio_cpu"] = row["torch"]["cpu_ms_per_request"] / row["numpy"]["cpu_ms_per_request"]
        rows.append(row)
    load_after = os.getloadavg()
    print(f"\nwarm in-process POST /v1/subgoal (_subgoal), {args.rounds} rounds × {args.requests} requests per path, "
          f"{os.cpu_count()} CPUs, load {load_before[0]:.2f} → {load_after[0]:.2f}\n")
    print(f"{'scenario':<40}{'path':<7}{'p50 ms':>8}{'p90 ms':>8}{'p99 ms':>8}{'mean ms':>9}{'CPU ms':>8}")
    for r in rows:
        for name in PATHS:
            s = r[name]
            print(f"{r['scenario'] if name == 'torch' else '':<40}{name:<7}{s['p50_ms']:>8.3f}{s['p90_ms']:>8.3f}"
                  f"{s['p99_ms']:>8.3f}{s['mean_ms']:>9.3f}{s['cpu_ms_per_request']:>8.3f}")
        print(f"{'':<40}{'ratio':<7}{r['ratio_p50']:>8.2f}{'':>8}{r['ratio_p99']:>8.2f}{'':>9}{r['ratio_cpu']:>8.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "bench": "plan", "rounds": args.rounds, "requests_per_block": args.requests, "rows": rows,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "loadavg_before": load_before, "loadavg_after": load_after},
        "command": "bench/bench_plan.py " + " ".join(sys.argv[1:])}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
