"""Benchmark ``POST /v1/subgoal`` over loopback against a real ``hide serve`` process.

    .venv/bin/python bench/bench_server.py [--registry DIR] [--clients 8] [--seconds 10] [--soak 60]

Starts ``hide serve`` (one uvicorn worker, uvloop + httptools) on a free loopback port, on the given
registry or — by default — a temporary one holding a seeded untrained ball planner (the compute is
the same as a trained one's: same network and value propagation). Drives ``/v1/subgoal`` on the
complex maze (6×6 cells at 4 px per cell = 24×24 pixels) with N concurrent clients (threads, one
keep-alive ``httpx.Client`` each), poses drawn uniformly in free cells, goals cycling over 4 free
cells. Reports p50/p99 latency and requests/s, and the same decision computed in-process
(``HiDePlanner.plan``) for the overhead ratio. Then a soak: the same load for ``--soak`` seconds,
counting errors and sampling the server's RSS every second (start / end / max).

Prints a table and writes ``results/bench/server.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from server.testing import ServerProcess, make_tiny_registry  # noqa: E402

GRID = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
CELL = 4.0


def requests_for(n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` request bodies: uniform poses in free cells, goals from 4 fixed free cells."""
    from agents.maze import Layout

    lay = Layout(tuple(GRID))
    free = lay.free_cells()
    rng = np.random.default_rng(seed)
    goals = [lay.cell_center(*free[i], CELL) for i in rng.choice(len(free), 4, replace=False)]
    out = []
    for k in range(n):
        r, c = free[int(rng.integers(len(free)))]
        x0, y0 = lay.cell_center(r, c, CELL)
        pose = [float(x0 + rng.uniform(-1.9, 1.9)), float(y0 + rng.uniform(-1.9, 1.9))]
        out.append({"planner": "ball", "grid": GRID, "cell_size": CELL, "pose": pose,
                    "goal": [float(v) for v in goals[k % 4]]})
    return out


def drive(url: str, bodies: list[dict[str, Any]], clients: int, seconds: float,
          sample: Any = None, rate: float | None = None, pid: int | None = None) -> dict[str, Any]:
    """Run ``clients`` threads posting bodies for ``seconds``; latencies in ms, error counts.

    ``rate=None``: closed loop (each client sends its next request as soon as the last one returns —
    the maximum throughput; latency then includes queueing, ≈ clients / throughput by Little's law).
    ``rate=R``: open loop at R requests/s in total, spread evenly over the clients; each latency is
    measured from the request's *scheduled* time, so a server that falls behind is not flattered.
    """
    import httpx

    lat: list[list[float]] = [[] for _ in range(clients)]
    errors: list[list[str]] = [[] for _ in range(clients)]
    stop = threading.Event()
    payloads = [json.dumps(b).encode() for b in bodies]

    def worker(i: int) -> None:
        with httpx.Client(base_url=url, timeout=10.0, headers={"content-type": "application/json"}) as client:
            k = i
            period = clients / rate if rate else 0.0
            next_t = time.perf_counter() + (i * period / clients)
            while not stop.is_set():
                if rate:
                    delay = next_t - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    t0 = next_t
                    next_t += period
                else:
                    t0 = time.perf_counter()
                try:
                    resp = client.post("/v1/subgoal", content=payloads[k % len(payloads)])
                    ok = resp.status_code == 200
                    if not ok:
                        errors[i].append(f"HTTP {resp.status_code}: {resp.text[:200]}")
                except httpx.HTTPError as exc:
                    ok = False
                    errors[i].append(f"{type(exc).__name__}: {exc}")
                lat[i].append((time.perf_counter() - t0) * 1e3)
                k += clients

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(clients)]
    cpu0 = cpu_s(pid) if pid else None
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    samples = []
    while time.perf_counter() - t0 < seconds:
        time.sleep(min(1.0, max(0.0, seconds - (time.perf_counter() - t0))))
        if sample is not None:
            samples.append(sample())
    stop.set()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    cpu = (cpu_s(pid) - cpu0) if pid else None
    all_lat = sorted(x for lst in lat for x in lst)
    errs = [e for lst in errors for e in lst]
    return {"requests": len(all_lat), "errors": len(errs), "first_errors": errs[:3], "wall_s": wall,
            "rps": len(all_lat) / wall, "p50_ms": pct(all_lat, 50), "p90_ms": pct(all_lat, 90),
            "p99_ms": pct(all_lat, 99), "max_ms": all_lat[-1] if all_lat else None,
            "mean_ms": statistics.fmean(all_lat) if all_lat else None, "samples": samples,
            "offered_rps": rate, "server_cpu_ms_per_request": (cpu * 1e3 / len(all_lat)) if cpu and all_lat else None}


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used, from /proc."""
    import os

    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(sorted_values: list[float], q: float) -> float | None:
    if not sorted_values:
        return None
    return float(np.percentile(np.asarray(sorted_values), q))


def in_process(registry: Path, bodies: list[dict[str, Any]], n: int) -> dict[str, float]:
    """The same decisions computed directly with ``HiDePlanner.plan`` (one thread), for the overhead ratio."""
    import torch

    from agents.grid import GridFrame, occupancy
    from agents.maze import Layout
    from hide_registry.store import Registry

    torch.set_num_threads(1)
    planner = Registry(registry).load_layer("planner/ball")
    spec = planner.interface().grid
    lay = Layout(tuple(GRID))
    occ = occupancy(lay, spec.pixels_per_cell)
    frame = GridFrame.for_layout(lay, CELL, spec.pixels_per_cell)
    times = []
    for k in range(n + 20):
        b = bodies[k % len(bodies)]
        t0 = time.perf_counter()
        planner.plan(occ, frame, np.asarray(b["pose"]), np.asarray(b["goal"]))
        if k >= 20:  # warm-up excluded (numba/torch first calls)
            times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    return {"p50_ms": pct(times, 50), "p99_ms": pct(times, 99), "calls": n}


def main() -> None:
    # The 8 clients are threads of this process: with CPython's default 5 ms GIL switch interval a
    # client that has its response waits up to several intervals to read it, which would be counted as
    # server latency. A short interval keeps the measurement about the server.
    sys.setswitchinterval(0.0002)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--registry", type=Path, default=None, help="registry with planner/ball (default: a tmp one)")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of the latency/throughput run")
    ap.add_argument("--soak", type=float, default=60.0, help="duration of the soak run (0 to skip)")
    ap.add_argument("--rate", type=float, default=300.0, help="offered load (req/s) of the paced and soak runs")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "server.json")
    args = ap.parse_args()

    tmp = tempfile.TemporaryDirectory(prefix="hide-bench-server-")
    registry = args.registry
    if registry is None:
        registry = Path(tmp.name) / "registry"
        make_tiny_registry(registry)
    bodies = requests_for(512, seed=0)
    load_before = __import__("os").getloadavg()
    direct = in_process(registry, bodies, 500)

    with ServerProcess(registry, log=Path(tmp.name) / "server.log") as srv:
        import httpx

        assert httpx.get(srv.url + "/readyz", timeout=30).status_code == 200
        drive(srv.url, bodies, args.clients, 2.0)  # warm-up: loads, JIT, caches
        rss_start = srv.rss_kib()
        run = drive(srv.url, bodies, args.clients, args.seconds, pid=srv.pid)
        paced = drive(srv.url, bodies, args.clients, args.seconds, rate=args.rate, pid=srv.pid)
        seq = drive(srv.url, bodies, 1, min(args.seconds, 5.0), pid=srv.pid)
        soak = None
        if args.soak > 0:
            soak = drive(srv.url, bodies, args.clients, args.soak, sample=srv.rss_kib, rate=args.rate, pid=srv.pid)
            rss = soak.pop("samples")
            soak["rss_kib"] = {"start": rss_start, "end": rss[-1], "max": max(rss), "min": min(rss),
                               "samples": len(rss)}
        for r in (run, paced, seq):
            r.pop("samples")

    targets = {"p50_ms": 3.0, "p99_ms": 10.0, "rps": 300.0}
    result = {
        "bench": "server", "endpoint": "POST /v1/subgoal", "grid": "6x6 cells, 4 px/cell = 24x24 px",
        "clients": args.clients, "seconds": args.seconds, "server": "hide serve: 1 uvicorn worker, uvloop, httptools",
        "machine": {"cpus": __import__("os").cpu_count(), "python": platform.python_version(),
                    # other processes share the 2 cores: the load average says how busy they were
                    "loadavg_before": load_before, "loadavg_after": __import__("os").getloadavg()},
        "registry": "tmp (seeded untrained ball planner)" if args.registry is None else str(args.registry),
        "in_process_plan": direct, "sequential_1_client": seq, "concurrent_closed_loop": run,
        "concurrent_paced": paced, "soak": soak,
        "targets": targets,
        "ratios": {"paced_p50_over_plan_p50": paced["p50_ms"] / direct["p50_ms"],
                   "sequential_p50_over_plan_p50": seq["p50_ms"] / direct["p50_ms"]},
        "meets_targets": {"p50 (paced)": paced["p50_ms"] <= targets["p50_ms"],
                          "p99 (paced)": paced["p99_ms"] <= targets["p99_ms"],
                          "rps (closed loop)": run["rps"] >= targets["rps"]},
        "command": " ".join(["bench/bench_server.py", *sys.argv[1:]]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")

    print(f"\nPOST /v1/subgoal, 24x24-pixel grid, {args.clients} concurrent clients, loopback, "
          f"{__import__('os').cpu_count()} CPUs\n")
    print(f"{'run':<40}{'requests':>9}{'errors':>7}{'req/s':>9}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}"
          f"{'srv CPU ms/req':>15}")
    rows = [("in-process HiDePlanner.plan", direct["calls"], 0, None, direct["p50_ms"], direct["p99_ms"], None,
             None)]
    for name, r in (("HTTP 1 client, closed loop", seq), (f"HTTP {args.clients} clients, closed loop", run),
                    (f"HTTP {args.clients} clients, paced {args.rate:g}/s", paced),
                    *(((f"soak {args.soak:g} s, {args.clients} cl., {args.rate:g}/s", soak),) if soak else ())):
        rows.append((name, r["requests"], r["errors"], r["rps"], r["p50_ms"], r["p99_ms"], r["max_ms"],
                     r["server_cpu_ms_per_request"]))
    for name, n, e, rps, p50, p99, mx, cpu in rows:
        f = lambda v, w=8: f"{v:>{w}.2f}" if v is not None else f"{'-':>{w}}"
        print(f"{name:<40}{n:>9}{e:>7}{f(rps, 9)}{f(p50)}{f(p99)}{f(mx)}{f(cpu, 15)}")
    print(f"\nratio HTTP p50 (paced) / in-process plan p50: {result['ratios']['paced_p50_over_plan_p50']:.2f}x")
    if soak:
        r = soak["rss_kib"]
        print(f"server RSS (MiB): start {r['start'] / 1024:.1f}, end {r['end'] / 1024:.1f}, max {r['max'] / 1024:.1f}")
    print(f"targets p50 <= 3 ms / p99 <= 10 ms / >= 300 req/s: {result['meets_targets']}")
    print(f"load average before/after (other processes on the machine): {load_before[0]:.2f} / "
          f"{result['machine']['loadavg_after'][0]:.2f}")
    print(f"wrote {args.out}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
