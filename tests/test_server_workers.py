"""``hide serve --workers 2``: two real uvicorn worker processes behind one port, ``/v1/act`` sessions carried
by the client as signed tokens — every call may land on either worker and the episode goes on exactly as
in-process (the same actions, re-plans every H steps)."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from hide.server.sessions import SessionError, SignedSessions
from hide.server.testing import ServerProcess, make_tiny_registry

COMPLEX = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
START, GOAL = [-6.0, 6.0], [2.0, 6.0]


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("workers") / "registry"
    make_tiny_registry(root)
    return root


def test_signed_tokens_unit() -> None:
    now = [1000.0]
    store = SignedSessions(b"k" * 32, ttl_s=10, clock=lambda: now[0])
    token = store.issue({"agent": "agent/x@1", "episode": {"steps": 3}})
    assert store.read(token)["episode"] == {"steps": 3}
    for bad in (token[:-2] + ("A" if token[-2] != "A" else "B") + token[-1], token.replace("s1.", "s2."), "s1.a.b",
                "x" * 40, SignedSessions(b"j" * 32, ttl_s=10).issue({"a": 1})):
        with pytest.raises(SessionError) as err:
            store.read(bad)
        assert err.value.status == 404
    now[0] += 11
    with pytest.raises(SessionError) as err:
        store.read(token)
    assert err.value.status == 410


@pytest.mark.slow
def test_sessions_work_across_two_workers(registry: Path) -> None:
    from hide.agents.maze import Layout
    from hide.registry import Registry

    with ServerProcess(registry, extra=["--workers", "2"]) as srv:
        pids = set()
        deadline = time.monotonic() + 60
        while len(pids) < 2 and time.monotonic() < deadline:  # new connections spread over the workers
            ready = httpx.get(srv.url + "/readyz", timeout=30).json()
            assert ready["sessions"] == "signed tokens"
            pids.add(ready["pid"])
        assert len(pids) == 2, pids

        created = httpx.post(srv.url + "/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX},
                             timeout=30)
        assert created.status_code == 201, created.text
        token = created.json()["session"]
        first = token
        ref_agent = Registry(registry).load_agent("agent/ball-ball")
        ref_agent.reset(Layout(tuple(COMPLEX)), 4.0)
        replans = []
        for k in range(45):
            obs = [0.01 * k, 0.0, 0.0, 0.0]
            resp = httpx.post(srv.url + "/v1/act", json={"session": token, "observation": obs, "position": START,
                                                          "goal": GOAL}, timeout=30)  # a new connection each
            assert resp.status_code == 200, resp.text
            out = resp.json()
            want = ref_agent.act({"observation": np.array(obs), "achieved_goal": np.array(START),
                                  "desired_goal": np.array(GOAL)})
            np.testing.assert_allclose(out["action"], want, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(out["subgoal"], ref_agent.subgoal)
            assert out["steps"] == k + 1
            replans.append(out["replanned"])
            token = out["session"]
        assert [i for i, r in enumerate(replans) if r] == [0, 40]
        tampered = token[:-3] + ("AAA" if not token.endswith("AAA") else "BBB")
        resp = httpx.post(srv.url + "/v1/act", json={"session": tampered, "observation": [0.0] * 4,
                                                      "position": START, "goal": GOAL}, timeout=30)
        assert resp.status_code == 404 and resp.json()["error"]["code"] == "unknown_session"
        # an old token replays its own step: the client carries the state
        replay = httpx.post(srv.url + "/v1/act", json={"session": first, "observation": [0.0] * 4,
                                                        "position": START, "goal": GOAL}, timeout=30).json()
        assert replay["steps"] == 1 and replay["replanned"] is True
        # a signed token cannot be revoked: DELETE says so (405) instead of a 204 while the token keeps working
        gone = httpx.delete(f"{srv.url}/v1/sessions/{token}", timeout=30)
        assert gone.status_code == 405 and gone.json()["error"]["code"] == "session_not_revocable", gone.text
        still = httpx.post(srv.url + "/v1/act", json={"session": token, "observation": [0.0] * 4,
                                                       "position": START, "goal": GOAL}, timeout=30)
        assert still.status_code == 200, still.text
