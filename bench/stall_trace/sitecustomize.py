"""Stall tracer for ``bench/bench_server.py --trace`` (loaded by every Python process started with this folder
on ``PYTHONPATH``: the server, its heavy worker processes). Does nothing unless ``HIDE_BENCH_TRACE_DIR`` is set.

It records, on the clock that the load generator uses too (``time.perf_counter``, CLOCK_MONOTONIC on Linux,
shared by all processes):

* ``gc``: every garbage collection that took over 2 ms (start, duration, generation);
* ``gap``: every time a sampler thread that sleeps 5 ms woke over 30 ms late, i.e. this process could not run
  Python for that long (it held the GIL elsewhere, or was not scheduled).

Events are appended as JSON lines to ``$HIDE_BENCH_TRACE_DIR/<pid>.jsonl``, flushed every half second.
"""

from __future__ import annotations

import gc
import json
import os
import threading
import time

_DIR = os.environ.get("HIDE_BENCH_TRACE_DIR")


def _install(directory: str) -> None:
    path = os.path.join(directory, f"{os.getpid()}.jsonl")
    events: list[dict[str, object]] = []
    lock = threading.Lock()
    gc_start = [0.0]

    def on_gc(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            gc_start[0] = time.perf_counter()
            return
        took = time.perf_counter() - gc_start[0]
        if took > 0.002:
            with lock:
                events.append({"kind": "gc", "t": gc_start[0], "s": took, "gen": info.get("generation")})

    def sampler() -> None:
        last = time.perf_counter()
        flushed = last
        while True:
            time.sleep(0.005)
            now = time.perf_counter()
            if now - last > 0.030:
                with lock:
                    events.append({"kind": "gap", "t": last, "s": now - last})
            last = now
            if now - flushed > 0.5:
                flushed = now
                with lock:
                    batch, events[:] = list(events), []
                if batch:
                    with open(path, "a") as fh:
                        fh.writelines(json.dumps(e) + "\n" for e in batch)

    gc.callbacks.append(on_gc)
    threading.Thread(target=sampler, name="stall-trace", daemon=True).start()


if _DIR:
    _install(_DIR)
