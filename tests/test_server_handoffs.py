"""The request path of ``/v1/subgoal`` hands work to a thread once (the worker pool) and no more: FastAPI runs a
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
