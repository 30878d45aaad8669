"""The load test's stall tracer (``bench/bench_server.py --trace``): the per-process tracer records a real
full garbage collection, and the report groups slow requests into stalls and says which process paused in each."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import bench_server  # noqa: E402

HEAP = """
import gc, time
junk = [[i] for i in range(1_500_000)]  # a heap whose full collection takes well over 2 ms
gc.collect()
time.sleep(0.8)                         # the tracer flushes every half second
"""


def test_tracer_records_a_full_collection_of_another_process(tmp_path: Path) -> None:
    env = {**os.environ, "HIDE_BENCH_TRACE_DIR": str(tmp_path),
           "PYTHONPATH": os.pathsep.join([str(bench_server.TRACE_SITE), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", HEAP], env=env, timeout=60, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    events = bench_server.load_trace_events(tmp_path)
    assert len(events) == 1  # one file, named by the traced process's pid
    (evs,) = events.values()
    collections = [e for e in evs if e["kind"] == "gc"]
    assert any(e["gen"] == 2 and e["s"] > 0.002 for e in collections), evs


def test_tracer_is_off_without_its_variable(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "HIDE_BENCH_TRACE_DIR"}
    env["PYTHONPATH"] = str(bench_server.TRACE_SITE)
    code = "import gc, sitecustomize; print(len(gc.callbacks))"
    done = subprocess.run([sys.executable, "-c", code], env=env, timeout=60, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "0"
    assert not list(tmp_path.glob("*.jsonl"))


def test_stall_report_groups_slow_requests_and_names_the_process_that_paused() -> None:
    # (client, path, good, scheduled, sent, answered, status); times in seconds
    trace = [
        (0, "/v1/subgoal", True, 10.000, 10.000, 10.004, 200),   # fast
        (1, "/v1/subgoal", True, 10.100, 10.100, 10.390, 200),   # slow, stall 1
        (2, "/v1/subgoal", True, 10.150, 10.160, 10.395, 200),   # slow, overlaps it: the same stall
        (3, "/v1/plan_path", False, 10.050, 10.050, 10.600, 200),  # hostile, in flight
        (-1, "/healthz", False, 10.200, 10.200, 10.210, 200),    # the prober: the loop answered
        (0, "/v1/subgoal", True, 12.000, 12.080, 12.140, 200),   # slow, stall 2: sent late
    ]
    events = {11: [{"kind": "gc", "t": 10.110, "s": 0.250, "gen": 2}, {"kind": "gap", "t": 10.105, "s": 0.27}],
              22: [{"kind": "gc", "t": 5.0, "s": 0.1, "gen": 2}]}  # the server: a pause before, not in, the stalls
    report = bench_server.stall_report(trace, events, {11: "load generator", 22: "server"}, threshold_ms=50)
    assert [r["slow_requests"] for r in report] == [2, 1]          # longest first
    first, second = report
    assert first["clients"] == [1, 2] and first["max_latency_ms"] == 290.0 and first["max_send_lag_ms"] == 10.0
    assert first["healthz_in_flight_max_ms"] == 10.0
    assert first["hostile_in_flight"] == ["/v1/plan_path 200 550.0 ms"]
    assert first["processes"] == {"load generator": {"gc_ms": 250.0, "gc_generations": [2], "longest_gap_ms": 270.0,
                                                     "gaps": 1}}
    assert second["max_send_lag_ms"] == 80.0 and second["processes"] == {} and second["at_s"] == 2.0
    assert bench_server.stall_report(trace, events, {}, threshold_ms=1000) == []
    json.dumps(report)  # what --trace writes into the bench's JSON
    pauses = bench_server.pause_summary(events, {11: "load generator", 22: "server"}, spans=[(10.0, 10.6)])
    assert pauses["server"]["whole_run"]["longest_gc_ms"] == 100.0 and pauses["server"]["traced_runs"] == {
        "gc_over_2ms": 0, "longest_gc_ms": 0.0, "gaps_over_30ms": 0, "longest_gap_ms": 0.0}
    assert pauses["load generator"]["traced_runs"] == {"gc_over_2ms": 1, "longest_gc_ms": 250.0,
                                                       "gaps_over_30ms": 1, "longest_gap_ms": 270.0}
