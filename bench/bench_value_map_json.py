"""Encoding a value map for a REST answer: ``json`` row by row (the previous encoder, GIL held) against the
compiled writer that releases the GIL (``hide.server.respond.value_map_json``), in one process, interleaved.

    .venv/bin/python bench/bench_value_map_json.py [--rounds 5] [--out results/bench/value_map_json.json]

Prints a table (median ms per map over the rounds, and the ratio) and writes the JSON. Both outputs parse
to the same numbers (checked here on every map).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hide.server import respond  # noqa: E402


def json_rows(vm: np.ndarray) -> bytes:
    arr = np.round(np.asarray(vm, dtype=np.float64), 5)
    return ("[" + ",".join(json.dumps(r.tolist(), separators=(",", ":")) for r in arr) + "]").encode()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "value_map_json.json")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    respond.value_map_json(np.zeros((2, 2)))  # compile (cached on disk after the first run)
    rows = []
    for side in (64, 128, 256, 512):
        vm = -rng.random((side, side))
        vm[rng.random((side, side)) < 0.2] = -1.0  # walls
        assert json.loads(respond.value_map_json(vm)) == json.loads(json_rows(vm))
        times: dict[str, list[float]] = {"json": [], "compiled": []}
        for _ in range(args.rounds):
            for name, fn in (("json", json_rows), ("compiled", respond.value_map_json)):
                t0 = time.perf_counter()
                fn(vm)
                times[name].append((time.perf_counter() - t0) * 1e3)
        j, c = statistics.median(times["json"]), statistics.median(times["compiled"])
        rows.append({"side": side, "json_ms": j, "compiled_ms": c, "ratio": j / c})
    print(f"\nvalue map -> JSON, median of {args.rounds} rounds, {os.cpu_count()} CPUs, load "
          f"{os.getloadavg()[0]:.2f}\n")
    print(f"{'map':>10}{'json rows ms':>14}{'compiled ms':>13}{'json / compiled':>17}")
    for r in rows:
        print(f"{r['side']:>6}x{r['side']:<3}{r['json_ms']:>14.2f}{r['compiled_ms']:>13.2f}{r['ratio']:>17.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"bench": "value_map_json", "rounds": args.rounds, "rows": rows,
                                    "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                                "loadavg": os.getloadavg()},
                                    "command": "bench/bench_value_map_json.py " + " ".join(sys.argv[1:])},
                                   indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
