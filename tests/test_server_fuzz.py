"""Fuzzing that reaches the planner (issue 22): hypothesis generates *valid* grids, poses and goals, so
the requests get past validation into planning and acting — asserting 2xx, never a 5xx, bounded latency
and bounded RSS; then the same requests mutated into hostile ones (wrong types, huge or non-finite
numbers, odd strings), asserting a 4xx in the error shape, never a 5xx. Real ``hide serve`` on loopback."""

from __future__ import annotations

import json
import time
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hide.server.testing import ServerProcess, make_tiny_registry

LATENCY_S = 5.0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("fuzz") / "registry"
    make_tiny_registry(root)
    with ServerProcess(root) as srv:
        yield srv


@pytest.fixture(scope="module")
def client(server: ServerProcess):
    with httpx.Client(base_url=server.url, timeout=60) as c:
        yield c


@st.composite
def world(draw: Any, cells: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 7.5)) -> dict[str, Any]:
    """A valid grid (walls anywhere, at least two free cells), a cell size, and a pose and goal in free cells."""
    n_rows, n_cols = draw(st.integers(2, 20)), draw(st.integers(2, 20))
    wall_p = draw(st.sampled_from([0.0, 0.2, 0.4]))
    noise = draw(st.lists(st.lists(st.floats(0, 1), min_size=n_cols, max_size=n_cols),
                          min_size=n_rows, max_size=n_rows))
    rows = ["".join("#" if u < wall_p else "." for u in row) for row in noise]
    free = [(i, j) for i in range(n_rows) for j in range(n_cols) if rows[i][j] != "#"]
    if len(free) < 2:
        rows[0] = "." + rows[0][1:]
        rows[-1] = rows[-1][:-1] + "."
        free = [(i, j) for i in range(n_rows) for j in range(n_cols) if rows[i][j] != "#"]
    cell = draw(st.sampled_from(cells))

    def point() -> list[float]:
        i, j = draw(st.sampled_from(free))
        u, v = draw(st.floats(0.05, 0.95)), draw(st.floats(0.05, 0.95))
        return [(j + u - n_cols / 2) * cell, (n_rows / 2 - i - v) * cell]

    marked = [list(r) for r in rows]
    if draw(st.booleans()):  # S and G markers are free cells too
        (si, sj), (gi, gj) = free[0], free[-1]
        marked[si][sj], marked[gi][gj] = "S", "G"
    return {"grid": ["".join(r) for r in marked], "cell_size": cell, "pose": point(), "goal": point()}


def timed(c: httpx.Client, path: str, payload: Any) -> httpx.Response:
    t0 = time.perf_counter()
    resp = c.post(path, json=payload)
    took = time.perf_counter() - t0
    assert took < LATENCY_S, (path, took)
    assert resp.status_code < 500, (path, payload, resp.text)
    return resp


FUZZ = settings(max_examples=40, deadline=None, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck))


def test_valid_requests_reach_the_planner(server: ServerProcess, client: httpx.Client) -> None:
    statuses: list[int] = []
    rss0 = server.rss_kib()

    @FUZZ
    @given(w=world(), vm=st.booleans(), steps=st.integers(1, 12))
    def check(w: dict[str, Any], vm: bool, steps: int) -> None:
        sub = timed(client, "/v1/subgoal", {**w, "return_value_map": vm})
        statuses.append(sub.status_code)
        assert sub.status_code == 200, sub.text
        out = sub.json()
        assert len(out["subgoal"]) == 2 and out["model"]["ref"] == "planner/ball@1"
        path = timed(client, "/v1/plan_path", {**w, "max_steps": steps, "return_value_map": vm})
        statuses.append(path.status_code)
        assert path.status_code == 200, path.text
        assert 0 < len(path.json()["steps"]) <= steps or path.json()["reached"]

    check()
    assert len(statuses) >= 80 and all(s == 200 for s in statuses)
    assert server.rss_kib() - rss0 < 200_000  # KiB


def test_valid_sessions_and_act(client: httpx.Client) -> None:
    calls = 0

    @FUZZ
    # the tiny agent is composed without an adapter: it plans on its planner's 4 m cells (others: 422)
    @given(w=world(cells=(4.0,)), obs=st.lists(st.floats(-10, 10), min_size=4, max_size=4), n=st.integers(1, 5))
    def check(w: dict[str, Any], obs: list[float], n: int) -> None:
        nonlocal calls
        created = timed(client, "/v1/sessions", {"agent": "agent/ball-ball", "grid": w["grid"],
                                                 "cell_size": w["cell_size"]})
        assert created.status_code == 201, created.text
        sid = created.json()["session"]
        for k in range(n):
            resp = timed(client, "/v1/act", {"session": sid, "observation": obs, "position": w["pose"],
                                             "goal": w["goal"]})
            assert resp.status_code == 200, resp.text
            assert resp.json()["steps"] == k + 1
            calls += 1
        other = timed(client, "/v1/sessions", {"agent": "agent/ball-ball", "grid": w["grid"], "cell_size": 2.0})
        assert other.status_code == 422 and other.json()["error"]["code"] == "cell_size_mismatch"
        stateless = timed(client, "/v1/act", {"agent": "ball-ball", "grid": w["grid"], "cell_size": w["cell_size"],
                                              "observation": obs, "position": w["pose"], "goal": w["goal"]})
        assert stateless.status_code == 200, stateless.text
        assert client.delete(f"/v1/sessions/{sid}").status_code == 204

    check()
    assert calls >= 40


HOSTILE_VALUES = st.one_of(
    st.sampled_from([1e308, -1e308, 1.7976931348623157e308, 5e-324, 0, -0.0, True, False, None, "1", "", "NaN",
                     [], {}, [1e308, 1e308], "ball@²", "ball\n", "ｂall", "#" * 2000, -1, 2**63, 10**400]),
    st.text(max_size=20), st.integers(), st.floats(allow_nan=False, allow_infinity=False),
)
ENDPOINTS = ["/v1/subgoal", "/v1/plan_path", "/v1/sessions", "/v1/act"]
FIELDS = ["planner", "agent", "grid", "cell_size", "pose", "goal", "max_steps", "tolerance", "observation",
          "position", "session", "return_value_map"]


def _valid(endpoint: str, w: dict[str, Any]) -> dict[str, Any]:
    if endpoint in ("/v1/sessions", "/v1/act"):
        w = {**w, "pose": [p * 4.0 / w["cell_size"] for p in w["pose"]],
             "goal": [g * 4.0 / w["cell_size"] for g in w["goal"]], "cell_size": 4.0}
    if endpoint == "/v1/sessions":
        return {"agent": "ball-ball", "grid": w["grid"], "cell_size": w["cell_size"]}
    if endpoint == "/v1/act":
        return {"agent": "ball-ball", "grid": w["grid"], "cell_size": w["cell_size"], "observation": [0.0] * 4,
                "position": w["pose"], "goal": w["goal"]}
    return dict(w)


def test_hostile_mutations_never_5xx(client: httpx.Client) -> None:
    seen: dict[int, int] = {}

    @settings(max_examples=150, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(w=world(), endpoint=st.sampled_from(ENDPOINTS), field=st.sampled_from(FIELDS), value=HOSTILE_VALUES,
           inner=st.booleans())
    def check(w: dict[str, Any], endpoint: str, field: str, value: Any, inner: bool) -> None:
        payload = _valid(endpoint, w)
        if inner and isinstance(payload.get(field), list) and payload[field]:
            payload[field] = [value, *payload[field][1:]]  # one element of a list replaced
        else:
            payload[field] = value
        text = json.dumps(payload)  # 10**400 and 2**63 go out as big JSON integers
        t0 = time.perf_counter()
        resp = client.post(endpoint, content=text, headers={"content-type": "application/json"})
        assert time.perf_counter() - t0 < LATENCY_S
        assert resp.status_code < 500, (endpoint, field, value, resp.text)
        seen[resp.status_code] = seen.get(resp.status_code, 0) + 1
        if resp.status_code >= 400:
            err = resp.json()["error"]
            assert set(err) == {"code", "message", "field"} and err["message"]

    check()
    assert sum(v for k, v in seen.items() if 400 <= k < 500) >= 50, seen
