"""``hide serve --heavy-processes``: heavy planning in worker processes (:mod:`hide.server.procpool`). Real
servers on loopback: answers byte-identical to the heavy threads', errors in the one shape, a job past its
budget killed with its process and the worker replaced, a killed worker replaced, small requests unaffected."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import pytest

from hide.server.testing import ServerProcess, make_tiny_registry

N = 128
HALF = N * 2.0
OPEN = ["#" * N] + ["#" + "." * (N - 2) + "#" for _ in range(N - 2)] + ["#" * N]
SMALL = {"grid": ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"], "pose": [-6.0, 6.0],
         "goal": [2.0, 6.0]}


def big(**over: object) -> dict:
    return {"grid": OPEN, "pose": [-HALF + 6, HALF - 6], "goal": [HALF - 6, -HALF + 6], **over}


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("procpool") / "registry"
    make_tiny_registry(root)
    return root


@pytest.mark.slow
def test_answers_match_the_heavy_threads_and_errors_keep_their_shape(registry: Path) -> None:
    requests = [("/v1/plan_path", big(max_steps=4)), ("/v1/subgoal", big()),
                ("/v1/subgoal", big(return_value_map=True, goal=[HALF - 10, -HALF + 10]))]
    answers = {}
    for extra in (["--heavy-processes", "1"], []):
        with ServerProcess(registry, extra=extra) as srv, httpx.Client(base_url=srv.url, timeout=120) as c:
            got = []
            for path, body in requests:
                resp = c.post(path, json=body)
                assert resp.status_code == 200, resp.text
                got.append(resp.content)
            too_much = c.post("/v1/plan_path", json=big(max_steps=64))  # refused inside the worker
            assert too_much.status_code == 422 and too_much.json()["error"]["code"] == "too_much_work"
            edge = c.post("/v1/subgoal", json=big(pose=[HALF + 1.0, 0.0]))
            assert edge.status_code == 422 and edge.json()["error"]["field"] == "pose"
            ready = c.get("/readyz").json()
            assert ("heavy_processes" in ready["pools"]) == bool(extra)
            if extra:
                assert len(srv.children()) == 1
            answers[bool(extra)] = got
    assert answers[True] == answers[False]


def test_a_job_past_its_budget_is_killed_and_its_worker_replaced(registry: Path) -> None:
    """A job that does not check its deadline (the worker sleeps, ``HIDE_TEST_WORKER_PAUSE``) is ended with its
    process after the budget and its grace; a new worker takes over. A job that checks its deadline reports it
    itself and keeps its worker (``test_request_budget_gives_503``, the same answer)."""
    with ServerProcess(registry, extra=["--heavy-processes", "1", "--request-budget", "1"],
                       env={"HIDE_TEST_WORKER_PAUSE": "30"}) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        before = srv.children()
        t0 = time.monotonic()
        slow = c.post("/v1/plan_path", json=big(max_steps=1))
        assert time.monotonic() - t0 < 10  # the budget (1 s) and its grace, not the 30 s the job would take
        assert slow.status_code == 503 and slow.json()["error"]["code"] == "time_budget_exceeded", slow.text
        assert c.get("/healthz").status_code == 200
        for _ in range(100):  # the replacement starts in the background
            after = srv.children()
            if after and after != before:
                break
            time.sleep(0.1)
        assert after and set(after).isdisjoint(before)
        assert c.post("/v1/subgoal", json=SMALL).status_code == 200  # light work: this process's threads


@pytest.mark.slow
def test_a_killed_worker_is_replaced(registry: Path) -> None:
    with ServerProcess(registry, extra=["--heavy-processes", "1"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=120) as c:
        assert c.post("/v1/subgoal", json=big()).status_code == 200
        (worker,) = srv.children()
        os.kill(worker, signal.SIGKILL)
        codes = []
        for _ in range(60):
            resp = c.post("/v1/subgoal", json=big(goal=[HALF - 14, -HALF + 14]))
            codes.append(resp.status_code)
            if resp.status_code == 200:
                break
            assert resp.status_code == 503 and resp.json()["error"]["code"] in ("worker_lost", "overloaded"), resp.text
            time.sleep(0.2)
        assert codes[-1] == 200, codes
        assert worker not in srv.children()
