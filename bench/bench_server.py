"""Load test of ``hide serve`` over loopback: a real load generator against a real server process.

    .venv/bin/python bench/bench_server.py [--registry DIR] [--clients 8] [--seconds 10] [--soak 30]

Starts ``hide serve`` (one uvicorn worker, uvloop + httptools) on a free loopback port, on the given
registry or — by default — a temporary one holding a seeded untrained ball planner (the compute is the
same as a trained one's: same network and value propagation), and, as the **floor**, a trivial FastAPI
app under the same uvicorn settings whose one endpoint parses the same JSON bodies and answers
``{"ok": true}``. The load generator is N client threads, one keep-alive ``httpx.Client`` each, closed
loop (next request when the last returns) or paced (open loop at a fixed total rate, latency measured
from the scheduled send time). Scenarios, all ``POST /v1/subgoal`` unless noted:

* **warm**: the complex maze (6×6 cells, 24×24 px), poses uniform in free cells, 4 goals — caches warm;
* **new grid**: every request a grid not seen before (random 12×12 mazes, 48×48 px) — parse, occupancy,
  value map and line of sight computed each time;
* **hostile mix**: the warm clients plus ``--hostile`` clients sending, in turn, huge coordinates,
  strings for numbers, the wrong content type, malformed JSON, non-ASCII versions, oversized bodies,
  ``/v1/act`` with ``[1e308]*4`` and 128×128 ``/v1/plan_path`` requests (the most expensive valid work).
  Good requests must all be 200, hostile ones never 5xx; the server's RSS is sampled every second;
* **soak**: warm load for ``--soak`` seconds, RSS sampled.

Prints a table and the issue-22 targets (p50 ≤ 3 ms at 1 client; p99 ≤ 2× the floor's p99 at 8
clients; hostile mix: 0 × 5xx, good p99 ≤ 3× warm p99, RSS flat; ``/healthz`` p99 ≤ 50 ms while the heavy
pool is saturated by the hostile clients' 128×128 ``/v1/plan_path`` requests) and writes ``results/bench/server.json``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hide.server.testing import ServerProcess, child_pids, free_port, make_tiny_registry  # noqa: E402

GRID = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
CELL = 4.0
JSON = "application/json"

FLOOR_APP = """
import sys
from typing import Any
import uvicorn
from fastapi import FastAPI
app = FastAPI()

@app.post("/floor")
async def floor(body: dict[str, Any]) -> dict[str, bool]:
    return {"ok": True}

@app.get("/healthz")
async def healthz() -> dict[str, str]:
    return {"status": "ok"}

uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), loop="uvloop", http="httptools", workers=1,
            access_log=False, log_level="warning")
"""


@dataclass(frozen=True)
class Call:
    """One request: path, body bytes, content type, and whether a 200 is expected (else: any 4xx)."""

    path: str
    body: bytes
    content_type: str = JSON
    good: bool = True


def warm_calls(n: int, seed: int, path: str = "/v1/subgoal", grid: list[str] = GRID,
               planner: str = "ball") -> list[Call]:
    """``n`` subgoal requests on the complex maze (or ``grid``): uniform poses in free cells, goals from 4 free
    cells."""
    from hide.agents.maze import Layout

    lay = Layout(tuple(grid))
    free = lay.free_cells()
    rng = np.random.default_rng(seed)
    goals = [lay.cell_center(*free[i], CELL) for i in rng.choice(len(free), 4, replace=False)]
    out = []
    for k in range(n):
        r, c = free[int(rng.integers(len(free)))]
        x0, y0 = lay.cell_center(r, c, CELL)
        pose = [float(x0 + rng.uniform(-1.9, 1.9)), float(y0 + rng.uniform(-1.9, 1.9))]
        body = {"planner": planner, "grid": list(grid), "cell_size": CELL, "pose": pose,
                "goal": [float(v) for v in goals[k % 4]]}
        out.append(Call(path, json.dumps(body).encode()))
    return out


def new_grid_calls(n: int, seed: int) -> list[Call]:
    """``n`` subgoal requests, each on its own random 12×12 maze (start to goal)."""
    from hide.agents.generator import random_layouts

    out = []
    for lay in random_layouts(n, seed, size=12):
        (sr, sc), (gr, gc) = lay.start, lay.goal
        body = {"planner": "ball", "grid": list(lay.rows), "cell_size": CELL,
                "pose": list(lay.cell_center(sr, sc, CELL)), "goal": list(lay.cell_center(gr, gc, CELL))}
        out.append(Call("/v1/subgoal", json.dumps(body).encode()))
    return out


def hostile_calls() -> list[Call]:
    """The issue-22 attacks, each a request the server must answer with a 4xx (never a 5xx) cheaply."""
    base = {"planner": "ball", "grid": GRID, "cell_size": CELL, "pose": [-6.0, 6.0], "goal": [2.0, 6.0]}
    big = 128
    big_grid = ["#" * big] + ["#" + "." * (big - 2) + "#" for _ in range(big - 2)] + ["#" * big]
    half = big * CELL / 2
    js = lambda d: json.dumps(d).encode()  # noqa: E731
    calls = [
        Call("/v1/subgoal", js({**base, "pose": [1e308, 0.0], "cell_size": 0.5}), good=False),
        Call("/v1/subgoal", js({**base, "pose": ["1", "2"]}), good=False),
        Call("/v1/subgoal", js({**base, "cell_size": "4"}), good=False),
        Call("/v1/subgoal", js({**base, "planner": "ball@²"}), good=False),
        Call("/v1/subgoal", js({**base, "planner": "ball@١"}), good=False),
        Call("/v1/subgoal", js(base), content_type="text/plain", good=False),
        Call("/v1/subgoal", b'{"grid": [', good=False),
        Call("/v1/subgoal", b'{"pose": [NaN, 1]}', good=False),
        Call("/v1/subgoal", js({**base, "grid": ["." * 1000] * 1100}), good=False),  # 1.1 MB > 1 MiB: 413
        Call("/v1/act", js({"agent": "agent/ball-ball", "grid": GRID, "observation": [1e308] * 4,
                            "position": [-6.0, 6.0], "goal": [2.0, 6.0]}), good=False),
        Call("/v1/plan_path", js({**base, "grid": big_grid, "max_steps": 256, "pose": [-half + 6, half - 6],
                                  "goal": [half - 6, -half + 6]}), good=False),  # refused: too much work
        # the most expensive *accepted* work: 16 steps on a 128×128 grid (new goal each time: no cache)
        *[Call("/v1/plan_path", js({**base, "grid": big_grid, "max_steps": 16, "pose": [-half + 6, half - 6],
                                    "goal": [half - 6 - 4 * k, -half + 6]}), good=False) for k in range(40)],
    ]
    return calls


def drive(url: str, clients: list[list[Call]], seconds: float, *, rate: float | None = None,
          sample: Any = None, pid: int | None = None, probe_healthz: bool = False,
          trace: list[tuple[Any, ...]] | None = None) -> dict[str, Any]:
    """Run one thread per entry of ``clients`` (its calls in turn) for ``seconds``.

    ``rate=None``: closed loop. ``rate=R``: open loop at R requests/s over the clients, latency from the
    scheduled time. Good calls: latency recorded, anything but 200 is an error. Other calls: status
    counted, a 5xx or a transport error is an error. ``probe_healthz``: one more thread GETs ``/healthz``
    every 50 ms on its own connection; its latencies are reported as ``healthz_*``. ``trace``: a list that
    gets ``(client, path, good, scheduled, sent, answered, status)`` per request (``time.perf_counter``
    seconds; client ``-1`` is the ``/healthz`` prober).
    """
    import httpx

    n = len(clients)
    lat: list[list[float]] = [[] for _ in range(n)]
    bad_lat: list[list[float]] = [[] for _ in range(n)]
    errors: list[list[str]] = [[] for _ in range(n)]
    statuses: list[dict[int, int]] = [{} for _ in range(n)]
    stop = threading.Event()

    def worker(i: int) -> None:
        calls = clients[i]
        with httpx.Client(base_url=url, timeout=30.0) as client:
            k = 0
            period = n / rate if rate else 0.0
            next_t = time.perf_counter() + (i * period / n)
            while not stop.is_set():
                call = calls[k % len(calls)]
                k += 1
                if rate:
                    delay = next_t - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    t0 = next_t
                    next_t += period
                else:
                    t0 = time.perf_counter()
                sent = time.perf_counter()
                code = 0
                try:
                    resp = client.post(call.path, content=call.body, headers={"content-type": call.content_type})
                    code = resp.status_code
                    statuses[i][code] = statuses[i].get(code, 0) + 1
                    if (call.good and code != 200) or code >= 500:
                        errors[i].append(f"{call.path} HTTP {code}: {resp.text[:200]}")
                except httpx.HTTPError as exc:
                    errors[i].append(f"{call.path} {type(exc).__name__}: {exc}")
                done = time.perf_counter()
                (lat if call.good else bad_lat)[i].append((done - t0) * 1e3)
                if trace is not None:
                    trace.append((i, call.path, call.good, t0, sent, done, code))

    health: list[float] = []
    health_errors: list[str] = []

    def prober() -> None:
        with httpx.Client(base_url=url, timeout=30.0) as client:
            while not stop.is_set():
                t0 = time.perf_counter()
                code = 0
                try:
                    code = client.get("/healthz").status_code
                    if code != 200:
                        health_errors.append(f"/healthz HTTP {code}")
                except httpx.HTTPError as exc:
                    health_errors.append(f"/healthz {type(exc).__name__}: {exc}")
                done = time.perf_counter()
                health.append((done - t0) * 1e3)
                if trace is not None:
                    trace.append((-1, "/healthz", False, t0, t0, done, code))
                time.sleep(0.05)

    # The load generator's own garbage collections stop every client thread while the latency clock runs on: a
    # full collection of this process (torch, numpy, httpx imported) took 250-270 ms in traced runs (--trace,
    # 2026-12-24) and showed up as a server stall. As timeit does, the collector is off while the clients run
    # (reference counting still frees almost everything; the few cycles wait for the collection after the run).
    gc.collect()
    gc.disable()
    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(n)]
    if probe_healthz:
        threads.append(threading.Thread(target=prober, daemon=True))
    cpu0 = cpu_s(pid) if pid else None
    try:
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
    finally:
        gc.enable()
    cpu = (cpu_s(pid) - cpu0) if pid else None
    good = sorted(x for lst in lat for x in lst)
    other = sorted(x for lst in bad_lat for x in lst)
    errs = [e for lst in errors for e in lst] + health_errors
    health.sort()
    codes: dict[str, int] = {}
    for d in statuses:
        for code, count in d.items():
            codes[str(code)] = codes.get(str(code), 0) + count
    total = len(good) + len(other)
    return {"requests": total, "good_requests": len(good), "errors": len(errs), "first_errors": errs[:3],
            "statuses": dict(sorted(codes.items())), "server_errors": sum(v for k, v in codes.items() if int(k) >= 500),
            "wall_s": wall, "rps": len(good) / wall, "p50_ms": pct(good, 50), "p90_ms": pct(good, 90),
            "p99_ms": pct(good, 99), "max_ms": good[-1] if good else None,
            "mean_ms": statistics.fmean(good) if good else None,
            "hostile_p50_ms": pct(other, 50), "hostile_max_ms": other[-1] if other else None,
            "samples": samples, "offered_rps": rate,
            **({"healthz_probes": len(health), "healthz_p50_ms": pct(health, 50), "healthz_p99_ms": pct(health, 99),
                "healthz_max_ms": health[-1] if health else None} if probe_healthz else {}),
            "server_cpu_ms_per_request": (cpu * 1e3 / total) if cpu and total else None}


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process and its live children have used, from /proc."""
    total = 0.0
    for p in [pid, *child_pids(pid)]:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except FileNotFoundError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def pct(sorted_values: list[float], q: float) -> float | None:
    if not sorted_values:
        return None
    return float(np.percentile(np.asarray(sorted_values), q))


def in_process(registry: Path, calls: list[Call], n: int) -> dict[str, float]:
    """The same decisions computed directly with ``HiDePlanner.plan`` (one thread), for the overhead ratio."""
    import torch

    from hide.agents.grid import GridFrame, occupancy
    from hide.agents.maze import Layout
    from hide.registry import Registry

    torch.set_num_threads(1)
    planner = Registry(registry).load_layer("planner/ball")
    spec = planner.interface().grid
    lay = Layout(tuple(GRID))
    occ = occupancy(lay, spec.pixels_per_cell)
    frame = GridFrame.for_layout(lay, CELL, spec.pixels_per_cell)
    times = []
    for k in range(n + 20):
        b = json.loads(calls[k % len(calls)].body)
        t0 = time.perf_counter()
        planner.plan(occ, frame, np.asarray(b["pose"]), np.asarray(b["goal"]))
        if k >= 20:  # warm-up excluded (numba/torch first calls)
            times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    return {"p50_ms": pct(times, 50), "p99_ms": pct(times, 99), "calls": n}


class FloorServer:
    """The trivial FastAPI app (see FLOOR_APP) in a subprocess."""

    def __enter__(self) -> FloorServer:
        import httpx

        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([sys.executable, "-c", FLOOR_APP, str(self.port)])
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/healthz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("floor server did not start")

    def __exit__(self, *exc: Any) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)


TRACE_SITE = ROOT / "bench" / "stall_trace"


def load_trace_events(directory: Path) -> dict[int, list[dict[str, Any]]]:
    """The stall tracer's events (``bench/stall_trace/sitecustomize.py``), by process id."""
    out: dict[int, list[dict[str, Any]]] = {}
    for f in sorted(directory.glob("*.jsonl")):
        out[int(f.stem)] = [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
    return out


def _longest_ms(events: list[dict[str, Any]], kind: str) -> float:
    return round(max((e["s"] for e in events if e["kind"] == kind), default=0.0) * 1e3, 1)


def pause_summary(events: dict[int, list[dict[str, Any]]], names: dict[int, str],
                  spans: list[tuple[float, float]]) -> dict[str, dict[str, dict[str, float]]]:
    """Each traced process's GCs over 2 ms and sampler gaps over 30 ms, over its whole life and within ``spans``
    (the measured runs' [first scheduled, last answered] intervals)."""
    out = {}
    for pid, evs in events.items():
        during = [e for e in evs if any(e["t"] < hi and e["t"] + e["s"] > lo for lo, hi in spans)]
        out[names.get(pid, f"pid {pid}")] = {
            when: {"gc_over_2ms": sum(e["kind"] == "gc" for e in sel), "longest_gc_ms": _longest_ms(sel, "gc"),
                   "gaps_over_30ms": sum(e["kind"] == "gap" for e in sel), "longest_gap_ms": _longest_ms(sel, "gap")}
            for when, sel in (("whole_run", evs), ("traced_runs", during))}
    return out


def stall_report(trace: list[tuple[Any, ...]], events: dict[int, list[dict[str, Any]]], names: dict[int, str],
                 threshold_ms: float, top: int = 5) -> list[dict[str, Any]]:
    """Windows in which good requests took over ``threshold_ms``, each with what else happened in it.

    A window is a run of slow good requests whose [scheduled, answered] intervals overlap. For each: how late
    the clients *sent* (``send_lag``: the client thread was still busy or not scheduled), how long the server
    took once sent (``service``), the ``/healthz`` probes in flight (the event loop's own latency), the hostile
    requests in flight, and each traced process's garbage collections and sampler gaps (``names``: pid → role).
    """
    slow = sorted((r for r in trace if r[2] and (r[5] - r[3]) * 1e3 > threshold_ms), key=lambda r: r[3])
    windows: list[list[tuple[Any, ...]]] = []
    for r in slow:
        if windows and r[3] <= max(x[5] for x in windows[-1]):
            windows[-1].append(r)
        else:
            windows.append([r])
    t_ref = min((r[3] for r in trace), default=0.0)
    report = []
    for w in sorted(windows, key=lambda w: -max(x[5] - x[3] for x in w))[:top]:
        lo, hi = min(x[3] for x in w), max(x[5] for x in w)
        overlapping = [r for r in trace if r[3] < hi and r[5] > lo]
        health = [r for r in overlapping if r[0] == -1]
        hostile = [r for r in overlapping if not r[2] and r[0] != -1]
        procs = {}
        for pid, evs in events.items():
            hit = [e for e in evs if e["t"] < hi and e["t"] + e["s"] > lo]
            if hit:
                procs[names.get(pid, f"pid {pid}")] = {
                    "gc_ms": round(sum(e["s"] for e in hit if e["kind"] == "gc") * 1e3, 1),
                    "gc_generations": sorted({e["gen"] for e in hit if e["kind"] == "gc"}),
                    "longest_gap_ms": _longest_ms(hit, "gap"),
                    "gaps": sum(e["kind"] == "gap" for e in hit)}
        report.append({
            "at_s": round(lo - t_ref, 3), "span_ms": round((hi - lo) * 1e3, 1), "slow_requests": len(w),
            "clients": sorted({x[0] for x in w}),
            "max_latency_ms": round(max(x[5] - x[3] for x in w) * 1e3, 1),
            "max_send_lag_ms": round(max(x[4] - x[3] for x in w) * 1e3, 1),
            "max_service_ms": round(max(x[5] - x[4] for x in w) * 1e3, 1),
            "healthz_in_flight_max_ms": round(max((x[5] - x[4] for x in health), default=0.0) * 1e3, 1),
            "hostile_in_flight": [f"{x[1]} {x[6]} {round((x[5] - x[4]) * 1e3, 1)} ms" for x in hostile],
            "processes": procs})
    return report


def split(calls: list[Call], clients: int) -> list[list[Call]]:
    return [calls[i::clients] for i in range(clients)]


def main() -> None:
    # The clients are threads of this process: with CPython's default 5 ms GIL switch interval a client
    # that has its response waits up to several intervals to read it, which would be counted as server
    # latency. A short interval keeps the measurement about the server.
    sys.setswitchinterval(0.0002)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--registry", type=Path, default=None, help="registry with planner/ball (default: a tmp one)")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--hostile", type=int, default=2, help="extra hostile clients in the hostile mix")
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of each run")
    ap.add_argument("--soak", type=float, default=30.0, help="duration of the soak run (0 to skip)")
    ap.add_argument("--rate", type=float, default=150.0,
                    help="offered load (req/s) of the paced runs (below capacity on a busy 2-core machine)")
    ap.add_argument("--serve-args", default="", help="extra options for hide serve, e.g. '--inline-cells 0'")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench" / "server.json")
    ap.add_argument("--trace", action="store_true",
                    help="trace stalls in the paced and hostile runs: per-request timestamps, /healthz probes, and "
                         "each process's GC pauses and scheduling gaps (bench/stall_trace); adds a 'stalls' report. "
                         "Diagnostic: the tracers cost CPU, so a traced run's targets are not the record")
    ap.add_argument("--stall-ms", type=float, default=50.0, help="with --trace: a good request slower than this "
                    "is part of a stall")
    args = ap.parse_args()

    tmp = tempfile.TemporaryDirectory(prefix="hide-bench-server-")
    registry = args.registry
    if registry is None:
        registry = Path(tmp.name) / "registry"
        make_tiny_registry(registry)
    warm = warm_calls(512, seed=0)
    fresh = new_grid_calls(4000, seed=1)
    floor_calls = [Call("/floor", c.body) for c in warm]
    load_before = os.getloadavg()
    direct = in_process(registry, warm, 500)
    runs: dict[str, dict[str, Any]] = {}
    c = args.clients

    with FloorServer() as floor:
        drive(floor.url, split(floor_calls, c), 2.0)  # warm-up
        runs["floor_1"] = drive(floor.url, [floor_calls], min(args.seconds, 5.0), pid=floor.proc.pid)
        runs["floor_closed"] = drive(floor.url, split(floor_calls, c), args.seconds, pid=floor.proc.pid)
        runs["floor_paced"] = drive(floor.url, split(floor_calls, c), args.seconds, rate=args.rate,
                                    pid=floor.proc.pid)

    trace_dir = Path(tmp.name) / "trace"
    serve_env: dict[str, str] = {}
    if args.trace:
        trace_dir.mkdir()
        serve_env = {"HIDE_BENCH_TRACE_DIR": str(trace_dir),
                     "PYTHONPATH": os.pathsep.join([str(TRACE_SITE), *filter(None, [os.environ.get("PYTHONPATH")])])}
        # the tracer, for this (the load generator's) process: loaded from its file, whatever sitecustomize is
        import importlib.util

        spec = importlib.util.spec_from_file_location("hide_stall_trace", TRACE_SITE / "sitecustomize.py")
        assert spec is not None and spec.loader is not None
        stall_trace = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(stall_trace)
        stall_trace._install(str(trace_dir))
    traces: dict[str, list[tuple[Any, ...]]] = {}

    def traced(name: str) -> list[tuple[Any, ...]] | None:
        return traces.setdefault(name, []) if args.trace else None

    with ServerProcess(registry, log=Path(tmp.name) / "server.log", extra=shlex.split(args.serve_args),
                       env=serve_env) as srv:
        import httpx

        assert httpx.get(srv.url + "/readyz", timeout=30).status_code == 200
        drive(srv.url, split(warm, c), 2.0)  # warm-up: loads, JIT, caches
        rss_start = srv.rss_kib()
        runs["warm_1"] = drive(srv.url, [warm], min(args.seconds, 5.0), pid=srv.pid)
        runs["warm_closed"] = drive(srv.url, split(warm, c), args.seconds, pid=srv.pid)
        runs["warm_paced"] = drive(srv.url, split(warm, c), args.seconds, rate=args.rate, pid=srv.pid,
                                   trace=traced("warm_paced"))
        runs["new_grid_1"] = drive(srv.url, [fresh], min(args.seconds, 5.0), pid=srv.pid)
        runs["new_grid_closed"] = drive(srv.url, split(fresh, c), args.seconds, pid=srv.pid)
        rss_hostile0 = srv.rss_kib()
        hostile = hostile_calls()
        mix = split(warm, c) + [hostile[i::args.hostile] for i in range(args.hostile)]
        # paced: the good clients offer the warm-paced load, the hostile ones run flat out on top of it
        rate = args.rate * len(mix) / c
        runs["hostile_mix_paced"] = drive(srv.url, mix, args.seconds, rate=rate, sample=srv.rss_kib, pid=srv.pid,
                                          probe_healthz=args.trace, trace=traced("hostile_mix_paced"))
        roles = {srv.pid: "server", os.getpid(): "load generator",
                 **{p: f"heavy worker {p}" for p in srv.children()}}
        rss_hostile_mid = srv.rss_kib()  # the first pass filled the caches for the hostile grids
        # closed loop: the hostile clients' 128x128 plan_path requests keep the heavy pool saturated
        runs["hostile_mix_closed"] = drive(srv.url, mix, args.seconds, sample=srv.rss_kib, pid=srv.pid,
                                           probe_healthz=True, trace=traced("hostile_mix_closed"))
        rss_hostile1 = srv.rss_kib()
        if args.soak > 0:
            soak = drive(srv.url, split(warm, c), args.soak, sample=srv.rss_kib, rate=args.rate, pid=srv.pid,
                         probe_healthz=args.trace, trace=traced("soak"))
            runs["soak"] = soak
        rss_end = srv.rss_kib()
    rss = {"start_kib": rss_start, "before_hostile_kib": rss_hostile0, "after_hostile_paced_kib": rss_hostile_mid,
           "after_hostile_kib": rss_hostile1,
           "end_kib": rss_end,
           "hostile_samples_kib": runs["hostile_mix_paced"]["samples"] + runs["hostile_mix_closed"]["samples"],
           "soak_samples_kib": runs["soak"]["samples"] if "soak" in runs else []}
    second_pass = runs["hostile_mix_closed"]["samples"]
    for r in runs.values():
        r.pop("samples", None)

    w1, wc, wp, fc, fp = (runs[k] for k in ("warm_1", "warm_closed", "warm_paced", "floor_closed", "floor_paced"))
    hp, hc = runs["hostile_mix_paced"], runs["hostile_mix_closed"]
    hostile_5xx = runs["hostile_mix_paced"]["server_errors"] + runs["hostile_mix_closed"]["server_errors"]
    filled = (rss_hostile_mid - rss_hostile0) / 1024
    grown = (max(second_pass or [rss_hostile1]) - rss_hostile_mid) / 1024
    targets = {
        "p50 at 1 client <= 3 ms": (w1["p50_ms"], 3.0, w1["p50_ms"] <= 3.0),
        "p99 at 8 clients (closed) <= 2x floor": (wc["p99_ms"], 2 * fc["p99_ms"], wc["p99_ms"] <= 2 * fc["p99_ms"]),
        "p99 at 8 clients (paced) <= 2x floor": (wp["p99_ms"], 2 * fp["p99_ms"], wp["p99_ms"] <= 2 * fp["p99_ms"]),
        "hostile mix: 0 x 5xx": (hostile_5xx, 0, hostile_5xx == 0),
        "hostile mix (paced): good p99 <= 3x warm p99": (hp["p99_ms"], 3 * wp["p99_ms"],
                                                          hp["p99_ms"] <= 3 * wp["p99_ms"]),
        "hostile mix: RSS flat (2nd pass growth <= 16 MiB)": (grown, 16.0, grown <= 16.0),
        "/healthz p99 <= 50 ms, heavy pool saturated": (hc["healthz_p99_ms"], 50.0, hc["healthz_p99_ms"] <= 50.0),
    }
    stalls = pauses = None
    if args.trace:
        time.sleep(1.0)  # the tracers flush every half second
        events = load_trace_events(trace_dir)
        stalls = {name: stall_report(tr, events, roles, args.stall_ms) for name, tr in traces.items()}
        spans = [(min(r[3] for r in tr), max(r[5] for r in tr)) for tr in traces.values() if tr]
        pauses = pause_summary(events, roles, spans)
    result = {
        "bench": "server", "grid_warm": "6x6 cells, 4 px/cell = 24x24 px", "grid_new": "random 12x12 cells, 48x48 px",
        "clients": c, "hostile_clients": args.hostile, "seconds": args.seconds, "rate": args.rate,
        "server": "hide serve: 1 uvicorn worker, uvloop, httptools, 2 light + 1 heavy worker threads",
        "serve_args": args.serve_args,
        "floor": "FastAPI POST /floor parsing the same body into dict, same uvicorn settings",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    # other processes share the cores: the load average says how busy they were
                    "loadavg_before": load_before, "loadavg_after": os.getloadavg()},
        "registry": "tmp (seeded untrained ball planner)" if args.registry is None else str(args.registry),
        "in_process_plan": direct, "runs": runs, "rss": rss,
        "targets": {k: {"value": v, "limit": lim, "met": ok} for k, (v, lim, ok) in targets.items()},
        "command": " ".join(["bench/bench_server.py", *sys.argv[1:]]),
        **({"stalls": stalls, "pauses": pauses} if stalls is not None else {}),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")

    print(f"\nhide serve over loopback, {c} clients (+{args.hostile} hostile in the mix), {os.cpu_count()} CPUs\n")
    print(f"{'run':<34}{'requests':>9}{'errors':>7}{'5xx':>5}{'good/s':>8}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}"
          f"{'srv CPU ms/req':>15}")
    f = lambda v, w=8: f"{v:>{w}.2f}" if v is not None else f"{'-':>{w}}"  # noqa: E731
    print(f"{'in-process HiDePlanner.plan':<34}{direct['calls']:>9}{0:>7}{0:>5}{f(None)}{f(direct['p50_ms'])}"
          f"{f(direct['p99_ms'])}{f(None)}{f(None, 15)}")
    for name, r in runs.items():
        print(f"{name:<34}{r['requests']:>9}{r['errors']:>7}{r['server_errors']:>5}{f(r['rps'])}{f(r['p50_ms'])}"
              f"{f(r['p99_ms'])}{f(r['max_ms'])}{f(r['server_cpu_ms_per_request'], 15)}")
    print(f"\n/healthz during the closed hostile mix: {hc['healthz_probes']} probes, p50 "
          f"{f(hc['healthz_p50_ms']).strip()} ms, p99 {f(hc['healthz_p99_ms']).strip()} ms, max "
          f"{f(hc['healthz_max_ms']).strip()} ms")
    print(f"hostile mix statuses: paced {hp['statuses']}, closed {runs['hostile_mix_closed']['statuses']}")
    print(f"server RSS (MiB): start {rss_start / 1024:.1f}, before hostile {rss_hostile0 / 1024:.1f}, after the "
          f"1st hostile pass {rss_hostile_mid / 1024:.1f} (+{filled:.1f}: caches filled for the hostile grids, "
          f"bounded in bytes), after the 2nd {rss_hostile1 / 1024:.1f}, end {rss_end / 1024:.1f}")
    print("\ntargets (issue 22):")
    for k, (v, lim, ok) in targets.items():
        print(f"  {k:<48} {v:>9.2f}  limit {lim:>8.2f}  {'met' if ok else 'NOT met'}")
    if stalls is not None:
        print("\npauses (GC over 2 ms, sampler gaps over 30 ms), whole run | during the traced runs:")
        for role, by in pauses.items():
            print(f"  {role}: " + " | ".join(
                f"{p['gc_over_2ms']} GCs, longest {p['longest_gc_ms']} ms; {p['gaps_over_30ms']} gaps, longest "
                f"{p['longest_gap_ms']} ms" for p in by.values()))
        print(f"\nstalls (good requests over {args.stall_ms:g} ms), longest first:")
        for name, st in ((n, st) for n, sts in stalls.items() for st in sts):
            print(f"  {name} at {st['at_s']:.2f} s, {st['span_ms']:.0f} ms, {st['slow_requests']} slow (clients "
                  f"{st['clients']}), max {st['max_latency_ms']} ms: send lag {st['max_send_lag_ms']} ms, service "
                  f"{st['max_service_ms']} ms, /healthz {st['healthz_in_flight_max_ms']} ms")
            for role, p in st["processes"].items():
                print(f"      {role}: GC {p['gc_ms']} ms (gen {p['gc_generations']}), {p['gaps']} gaps, longest "
                      f"{p['longest_gap_ms']} ms")
            print(f"      hostile in flight: {', '.join(st['hostile_in_flight']) or 'none'}")
    print(f"\nload average before/after (other processes on the machine): {load_before[0]:.2f} / "
          f"{result['machine']['loadavg_after'][0]:.2f}")
    print(f"wrote {args.out}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
