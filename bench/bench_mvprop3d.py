"""Benchmark: 3-D MVProp value propagation, the fast engines beside the naive ``F.max_pool3d`` loop.

In one process, interleaved round by round (so machine load hits all engines alike), the fixed-point value
map of random voxel grids (25 % occupied, ``p`` from an untrained :class:`~hide.planners.mvprop3d.MVProp3D`):

* ``naive``: the reference v-space loop of ``F.max_pool3d`` calls, iterated until nothing changes (what a
  straightforward 3-D port of MVProp does; a fixed k would leave far voxels at −1 on these grids);
* ``torch``: the separable 3×3×3 max Jacobi iteration (:func:`~hide.planners.mvprop3d.propagate_torch_3d`);
* ``numba``: the 26-neighbour max-product search (:func:`~hide.planners.mvprop3d.propagate_numba_3d`).

Every engine's values are checked against the numba ones in the same run.

    .venv/bin/python bench/bench_mvprop3d.py                 # table + results/bench/mvprop3d.json
    .venv/bin/python bench/bench_mvprop3d.py --rounds 2 --quick
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numba
import numpy as np
import torch

from hide.planners.mvprop3d import MVProp3D, propagate_naive_3d, propagate_numba_3d, propagate_torch_3d

ROOT = Path(__file__).resolve().parents[1]


def _case(shape: tuple[int, int, int], batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    grids = (rng.random((batch, *shape)) > 0.25).astype(np.float32)
    torch.manual_seed(0)
    with torch.no_grad():
        p = MVProp3D().propagation(torch.from_numpy(grids))
    n = int(np.prod(shape))
    goals = torch.from_numpy(rng.integers(0, n, batch))
    return p.contiguous(), goals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="small grids only (a smoke run)")
    ap.add_argument("--threads", type=int, default=None, help="torch and numba threads (default: as installed)")
    ap.add_argument("--json", type=Path, default=ROOT / "results" / "bench" / "mvprop3d.json")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
        numba.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    cases = [((16, 12, 15), 1), ((16, 12, 15), 64), ((32, 32, 32), 1)]
    if not args.quick:
        cases += [((32, 32, 32), 16), ((48, 48, 48), 1)]
    rows = []
    propagate_numba_3d(np.ones((1, 3, 3, 3), np.float32), np.zeros(1, np.int64))  # compile outside the timing
    for shape, batch in cases:
        p, goals = _case(shape, batch, rng)
        ref = propagate_numba_3d(p.numpy(), goals.numpy())[0] - 1.0
        engines = {
            "naive": lambda p=p, g=goals: propagate_naive_3d(p, g, None)[0],
            "torch": lambda p=p, g=goals: propagate_torch_3d(p, g)[0] - 1.0,
            "numba": lambda p=p, g=goals: torch.from_numpy(propagate_numba_3d(p.numpy(), g.numpy())[0]) - 1.0,
        }
        times: dict[str, list[float]] = {k: [] for k in engines}
        errors: dict[str, float] = {}
        with torch.no_grad():
            for _ in range(args.rounds):
                for name, fn in engines.items():
                    t = time.perf_counter()
                    out = fn()
                    times[name].append(time.perf_counter() - t)
                    errors[name] = float(np.abs(out.numpy() - ref).max())
        iters = propagate_naive_3d(p, goals, None)[1]
        med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
        rows.append({"shape": list(shape), "batch": batch, "voxels": int(np.prod(shape)), "naive_iterations": iters,
                     "ms": med, "speedup_vs_naive": {k: med["naive"] / med[k] for k in ("torch", "numba")},
                     "max_abs_diff_vs_numba": errors})
        print(f"{'×'.join(map(str, shape)):>10} b={batch:<3} naive {med['naive']:9.2f} ms ({iters} it)  "
              f"torch {med['torch']:8.2f} ms  numba {med['numba']:7.2f} ms  "
              f"numba ×{med['naive'] / med['numba']:.0f} vs naive  max|Δ| {max(errors.values()):.1e}")
    out = {"benchmark": "mvprop3d", "rounds": args.rounds, "torch": torch.__version__, "numba": numba.__version__,
           "threads": {"torch": torch.get_num_threads(), "numba": numba.get_num_threads()},
           "machine": platform.platform(), "cpus": os.cpu_count(), "load_avg": os.getloadavg(),
           "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "rows": rows}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.json.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    tmp.replace(args.json)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
