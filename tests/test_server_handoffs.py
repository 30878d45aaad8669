"""The request path of ``/v1/subgoal`` hands work to a thread at most once (the worker pool; none for a small maze
while the pools are idle, ``inline_cells``) and no more: FastAPI runs a
plain ``def`` dependency in its own thread pool, which on a busy machine adds a thread wake-up and a wait for
the GIL to every request (the loop profile of the load test showed four per request before ``get_state``
became ``async``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from hide.server.app import ServerConfig, create_app
from hide.server.testing import make_tiny_registry

GRID = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]


def test_no_threadpool_dependency_on_the_hot_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import fastapi.dependencies.utils as dep_utils

    make_tiny_registry(tmp_path / "registry")
    calls: list[str] = []
    real = dep_utils.run_in_threadpool

    async def counting(fn: Any, *args: Any, **kwargs: Any) -> Any:
        calls.append(getattr(fn, "__name__", repr(fn)))
        return await real(fn, *args, **kwargs)

    monkeypatch.setattr(dep_utils, "run_in_threadpool", counting)
    with TestClient(create_app(ServerConfig(registry=tmp_path / "registry"))) as client:
        for _ in range(3):
            resp = client.post("/v1/subgoal", json={"planner": "ball", "grid": GRID, "pose": [-6.0, 6.0],
                                                    "goal": [2.0, 6.0]})
            assert resp.status_code == 200, resp.text
        session = client.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": GRID})
        assert session.status_code == 201, session.text
    assert calls == []


def test_small_subgoal_is_answered_on_the_loop_only_while_the_pools_are_idle(tmp_path: Path,
                                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """``inline_cells``: a small maze with its planner loaded skips the pool (no hand-off), with the same answer;
    a first request (the planner loads from disk), a bigger grid, a busy pool or ``inline_cells=0`` go to a pool."""
    from hide.server.pool import WorkPool

    make_tiny_registry(tmp_path / "registry")
    jobs: list[int] = []
    real = WorkPool.run

    async def counting(self: WorkPool, fn: Any) -> Any:
        jobs.append(self.workers)
        return await real(self, fn)

    monkeypatch.setattr(WorkPool, "run", counting)
    body = {"planner": "ball", "grid": GRID, "pose": [-6.0, 6.0], "goal": [2.0, 6.0]}
    big = ["#" * 12] + ["#" + "." * 10 + "#" for _ in range(10)] + ["#" * 12]  # 144 cells > 64
    answers = {}
    for inline in (64, 0):
        jobs.clear()
        app = create_app(ServerConfig(registry=tmp_path / "registry", inline_cells=inline))
        with TestClient(app) as client:
            first = client.post("/v1/subgoal", json=body)
            assert first.status_code == 200, first.text
            assert len(jobs) == 1  # the planner was not in memory yet: loaded in the pool
            again = client.post("/v1/subgoal", json=body)
            assert again.content == first.content
            assert len(jobs) == (1 if inline else 2)
            answers[inline] = again.content
            assert client.post("/v1/subgoal", json={**body, "grid": big, "pose": [-14.0, 14.0],
                                                    "goal": [14.0, -14.0]}).status_code == 200
            assert len(jobs) == (2 if inline else 3)
            state = app.state.hide
            state.heavy._admitted += 1  # a heavy job in progress: the GIL is shared, so no inline work now
            try:
                assert client.post("/v1/subgoal", json=body).content == first.content
            finally:
                state.heavy._admitted -= 1
            assert len(jobs) == (3 if inline else 4)
            bad = client.post("/v1/subgoal", json={**body, "pose": [-60.0, 6.0]})  # errors inline as in the pool
            assert bad.status_code == 422 and bad.json()["error"]["field"] == "pose", bad.text
    assert answers[64] == answers[0]
