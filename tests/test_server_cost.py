"""Bounded cost (issue 22): line of sight restricted to the window's reach (same mask, much faster),
caches bounded in bytes, the worker pool (503 when full or over budget), the plan_path work limit, and
``/healthz`` answering while the pool is saturated — against a real ``hide serve``."""

from __future__ import annotations

import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import pytest
import torch

from hide.planners.cache import ByteLRU
from hide.planners.planner import HiDePlanner, PlannerConfig
from hide.planners.visibility import VisibilityCache, visible_from
from hide.server.testing import ServerProcess, make_tiny_registry


def open_grid(n: int) -> list[str]:
    return ["#" * n] + ["#" + "." * (n - 2) + "#" for _ in range(n - 2)] + ["#" * n]


def random_grid(rng: np.random.Generator, n: int, wall_p: float) -> np.ndarray:
    cells = (rng.random((n, n)) > wall_p).astype(np.float32)
    cells[0], cells[-1], cells[:, 0], cells[:, -1] = 0, 0, 0, 0
    return np.kron(cells, np.ones((4, 4), dtype=np.float32))


# ------------------------------------------------------------------------------------------ line of sight
@pytest.mark.parametrize("window,over", [("learned", {}), ("learned", {"sigma_init": 5.9, "sigma_min": 5.8}),
                                         ("fixed9", {})])
def test_window_mask_equals_full_grid_line_of_sight(window: str, over: dict) -> None:
    """The planner's window with the reach-limited visibility equals the window with the whole-grid one."""
    torch.manual_seed(0)
    planner = HiDePlanner(PlannerConfig(window=window, **over)).eval()
    full = VisibilityCache(planner.config.clearance, reach_px=float("inf"))
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(6):
        occ = random_grid(rng, int(rng.integers(8, 20)), 0.25)
        grid = torch.from_numpy(occ)[None]
        free = np.argwhere(occ > 0.5)
        goal = torch.from_numpy(free[rng.integers(len(free))])[None]
        value = planner.value_map(grid, goal)
        for _ in range(8):
            cell = free[rng.integers(len(free))] + rng.uniform(0.05, 0.95, 2)
            pos = torch.tensor(cell, dtype=torch.float32)[None]
            fast = planner.window(grid, value, pos).mask
            params = planner.attention.params(value, grid, pos)
            slow = planner.attention.mask(params, pos, *occ.shape) * full(grid, pos)
            assert torch.equal(fast, slow)
            checked += int((slow > 0).sum())
    assert checked > 800  # the comparison covered many selectable pixels


def test_reach_limited_visibility_is_a_crop_of_the_full_map() -> None:
    rng = np.random.default_rng(2)
    occ = random_grid(rng, 24, 0.2)
    cache = VisibilityCache(0.45, reach_px=7.0)
    free = np.argwhere(occ > 0.5)
    for r, c in free[rng.choice(len(free), 20, replace=False)]:
        boxed = cache(torch.from_numpy(occ)[None], torch.tensor([[r + 0.5, c + 0.5]]))[0].numpy()
        whole = visible_from(occ, (r, c)).astype(np.float32)
        lo_r, lo_c = max(0, r - 9), max(0, c - 9)
        np.testing.assert_array_equal(boxed[lo_r:r + 10, lo_c:c + 10], whole[lo_r:r + 10, lo_c:c + 10])
        outside = np.ones_like(boxed, dtype=bool)
        outside[lo_r:r + 10, lo_c:c + 10] = False
        assert not boxed[outside].any()


def test_line_of_sight_on_a_128_grid_is_fast() -> None:
    torch.manual_seed(0)
    planner = HiDePlanner(PlannerConfig()).eval()
    occ = torch.ones(1, 512, 512)
    occ[:, [0, -1]] = 0
    planner.visibility(occ, torch.tensor([[100.5, 100.5]]))  # numba compile / cache load
    t0 = time.perf_counter()
    for k in range(20):
        planner.visibility(occ, torch.tensor([[200.5 + k, 300.5]]))
    per_call = (time.perf_counter() - t0) / 20
    assert per_call < 0.1, per_call  # was ~3 s per new pose before the reach limit


def test_visibility_cache_bounded_in_bytes() -> None:
    cache = VisibilityCache(0.45, capacity_bytes=200_000, reach_px=float("inf"))
    occ = torch.ones(1, 96, 96)
    for k in range(40):
        cache(occ, torch.tensor([[float(k) + 0.5, 10.5]]))
    assert cache._maps.nbytes <= 200_000 and len(cache._maps) == 200_000 // (96 * 96 + 200)


def test_byte_lru() -> None:
    lru: ByteLRU[int, bytes] = ByteLRU(100, len)
    for i in range(10):
        lru.put(i, b"x" * 30)
    assert lru.nbytes == 90 and len(lru) == 3 and lru.get(9) is not None and lru.get(0) is None
    lru.put(99, b"y" * 101)  # bigger than the whole budget: not kept, nothing evicted
    assert lru.get(99) is None and len(lru) == 3
    lru.get(7)
    lru.put(100, b"z" * 30)
    assert lru.get(8) is None and lru.get(7) is not None  # least recently used went first
    lru.discard(lambda k: k == 7)
    assert lru.nbytes == 60


# ------------------------------------------------------------------------------------------ the server
@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cost") / "registry"
    make_tiny_registry(root)
    return root


def big_request(n: int = 128, **over) -> dict:
    half = n * 4.0 / 2
    out = {"planner": "ball", "grid": open_grid(n), "cell_size": 4.0, "pose": [-half + 6.0, half - 6.0],
           "goal": [half - 6.0, -half + 6.0]}
    out.update(over)
    return out


def test_plan_path_work_limit(registry: Path) -> None:
    with ServerProcess(registry) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        resp = c.post("/v1/plan_path", json=big_request(max_steps=256))
        assert resp.status_code == 422, resp.text
        err = resp.json()["error"]
        assert err["code"] == "too_much_work" and err["field"] == "max_steps" and "at most 16 steps" in err["message"]


_HAMMER = """
import json, sys, threading, time
import httpx
url, seconds, clients = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
n = 128
half = n * 2.0
codes = []

def grid(i):
    rows = ["#" * n] + ["#" + "." * (n - 2) + "#" for _ in range(n - 2)] + ["#" * n]
    k = 2 + i % 120  # rows 2..121: never the start row (1) or the goal row (126), so no pose lands in a wall
    rows[k] = "#" + "." * (i % 90) + "#" + "." * (n - 3 - i % 90) + "#"
    return rows

def hammer(i):
    end = time.monotonic() + seconds
    with httpx.Client(base_url=url, timeout=60) as c:
        while time.monotonic() < end:
            i += 7  # a new grid every time (no cache hit): 0.5-1 s of planner work each
            req = {"grid": grid(i), "pose": [-half + 6, half - 6], "goal": [half - 6, -half + 6], "max_steps": 16}
            try:
                codes.append(c.post("/v1/plan_path", json=req).status_code)
            except httpx.HTTPError:
                codes.append(-1)

ts = [threading.Thread(target=hammer, args=(k * 1000,)) for k in range(clients)]
[t.start() for t in ts]
[t.join() for t in ts]
print(json.dumps(codes))
"""


def test_healthz_fast_while_pool_saturated_and_503_when_full(registry: Path) -> None:
    """One heavy thread, two queue slots, four clients sending new 128×128 grids from another process."""
    import json
    import subprocess
    import sys

    with ServerProcess(registry, extra=["--heavy-threads", "1", "--heavy-queue", "2", "--threads", "1",
                                        "--queue", "0"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        assert c.post("/v1/subgoal", json=big_request(64)).status_code == 200  # warm: numba, planner load
        hammer = subprocess.Popen([sys.executable, "-c", _HAMMER, srv.url, "5", "4"], stdout=subprocess.PIPE,
                                  text=True)
        time.sleep(1.5)
        lat = []
        for _ in range(40):
            t0 = time.perf_counter()
            assert c.get("/healthz").status_code == 200
            lat.append(time.perf_counter() - t0)
            time.sleep(0.05)
        out, _ = hammer.communicate(timeout=120)
        codes = json.loads(out)
        assert 503 in codes and 200 in codes, sorted(set(codes))
        assert set(codes) <= {200, 503}
        # /healthz never waits for planner work: a probe behind a 16-step 128x128 plan would wait up to its
        # 0.5-1 s. The 50 ms latency target itself is measured by bench/bench_server.py (closed hostile
        # mix), not here: a timing bound that tight fails on a busy 2-core CI machine for reasons that are
        # not the server's.
        assert max(lat) < 0.5, sorted(lat)
        assert statistics.median(lat) < 0.1, sorted(lat)


def test_request_budget_gives_503(registry: Path) -> None:
    with ServerProcess(registry, extra=["--request-budget", "0.3"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        resp = c.post("/v1/plan_path", json=big_request(max_steps=16))
        assert resp.status_code == 503, resp.text
        assert resp.json()["error"]["code"] == "time_budget_exceeded" and resp.headers["retry-after"]
        assert c.get("/healthz").status_code == 200
        # a small request is served again once the aborted plan's work has drained (on a busy 2-core machine
        # that can take longer than the budget: until then it is the same clean 503, never another error)
        deadline = time.monotonic() + 20.0
        while True:
            small = c.post("/v1/subgoal", json=big_request(6))
            if small.status_code == 200 or time.monotonic() > deadline:
                break
            assert small.status_code == 503 and small.json()["error"]["code"] == "time_budget_exceeded", small.text
            time.sleep(0.5)
        assert small.status_code == 200, small.text


@pytest.mark.slow
def test_rss_bounded_with_many_grids_and_goals(registry: Path) -> None:
    """Distinct grids × goals: the caches stop growing at their byte budget (--cache-mb)."""
    with ServerProcess(registry, extra=["--cache-mb", "24"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        n = 64
        half = n * 4.0 / 2
        rng = np.random.default_rng(0)

        def request(g: int, k: int) -> dict:
            rows = open_grid(n)
            rows[1 + g] = "#" + "." * (n - 3) + "##"  # a different grid per g
            goal = [float(rng.integers(-half + 6, half - 6)) + 0.5, float(rng.integers(-half + 6, half - 10)) + 0.5]
            return big_request(n, grid=rows, goal=goal)

        for g in range(4):
            for k in range(4):
                assert c.post("/v1/subgoal", json=request(g, k)).status_code == 200
        rss0 = srv.rss_kib()
        with ThreadPoolExecutor(2) as ex:
            codes = list(ex.map(lambda gk: c.post("/v1/subgoal", json=request(*gk)).status_code,
                                [(g, k) for g in range(4, 28) for k in range(6)]))
        assert set(codes) == {200}
        grown = srv.rss_kib() - rss0
        # 144 value maps of 1 MiB each would be 144 MiB without the byte bound
        assert grown < 60_000, grown


def test_small_grids_do_not_wait_behind_big_ones(registry: Path) -> None:
    """Big grids run in the heavy pool: a small subgoal is answered while 128×128 plan_paths occupy it."""
    with ServerProcess(registry) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        small = {"grid": ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"], "pose": [-6.0, 6.0],
                 "goal": [2.0, 6.0]}
        assert c.post("/v1/subgoal", json=small).status_code == 200  # warm
        def plan_path(k: int) -> tuple[int, float]:
            resp = httpx.post(srv.url + "/v1/plan_path", json=big_request(max_steps=16, goal=[250.0 - 8 * k, -250.0]),
                              timeout=60)
            return resp.status_code, time.perf_counter()

        with ThreadPoolExecutor(6) as ex:
            # six of them queue in the one heavy thread: seconds of work (0.15-1 s each), whatever the machine
            big = [ex.submit(plan_path, k) for k in range(6)]
            time.sleep(0.2)
            took = []
            for _ in range(10):
                t0 = time.perf_counter()
                assert c.post("/v1/subgoal", json=small).status_code == 200
                took.append(time.perf_counter() - t0)
            smalls_done = time.perf_counter()
            results = [f.result() for f in big]
        assert max(t for _, t in results) > smalls_done  # the heavy pool was still busy while they were answered
        assert {code for code, _ in results} <= {200, 503}
        assert statistics.median(took) < 0.1, took
