"""The batch-1 numpy plan (``HiDePlanner._plan_numpy``) against the batched torch path it replaces for one request.

Each numpy twin in ``hide.planners.window`` / ``hide.planners.visibility`` against its torch original, and the whole
``plan()`` — the same pixel, escape and value map; covariance, mask and Q within float32 rounding — on random
grids, poses and goals for the published planners (learned and fixed windows, absolute subgoals) and variants
of them (no line of sight, the Gaussian mask, no window); the ``/v1/subgoal`` route both ways; and that the
numpy path reads the window's weights as they are now (in-place updates, rebound parameters, copies).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from hide.agents.grid import GridFrame
from hide.planners.planner import HiDePlanner, PlanResult
from hide.planners.visibility import VisibilityCache
from hide.planners.window import AttentionWindow, crop_patch_np, crop_patches, soft_mask, soft_mask_np
from hide.registry import Registry
from hide.store import default_root

REGISTRY = Registry(default_root())
PUBLISHED = ["ball", "ball-absolute", "ball-fixed3", "ball-fixed5", "ball-fixed9", "ant"]
BALL = "planner/ball@2"
"""The ball's line-of-sight-masked planner, which these cases cover (bare ``planner/ball`` is ``@6`` since its
stable alias moved on validation evidence; ``@6`` plans on the torch path)."""
PINNED = {"ball": BALL}
VARIANTS: dict[str, dict[str, object]] = {
    "as published": {}, "no line of sight": {"line_of_sight": False}, "gaussian mask": {"mask_shape": "gaussian"},
    "no window": {"window": "none"},
}
RTOL = 1e-5


def variant(planner: HiDePlanner, **over: object) -> HiDePlanner:
    """``planner`` with its config changed by ``over``, on its own weights (those the new config has)."""
    out = HiDePlanner(dataclasses.replace(planner.config, **over))
    out.load_state_dict(planner.state_dict(), strict=False)
    return out.eval()


def random_problem(rng: np.random.Generator, ppc: int, mpp: float) -> tuple[np.ndarray, GridFrame]:
    """A random maze of cells (``ppc`` px each), or a random pixel grid; walls around it or not."""
    if rng.random() < 0.7:
        cells = (rng.random(rng.integers(3, 10, 2)) > 0.3).astype(np.float32)
        occ = np.kron(cells, np.ones((ppc, ppc), dtype=np.float32))
    else:
        occ = (rng.random(rng.integers(6, 30, 2)) > rng.uniform(0.05, 0.4)).astype(np.float32)
    return occ, GridFrame(occ.shape[0], occ.shape[1], mpp)


def point(rng: np.random.Generator, occ: np.ndarray, frame: GridFrame, anywhere: bool = False) -> np.ndarray:
    """A world point in a free pixel (or, with ``anywhere``, in any pixel: bodies can sit a little in a wall)."""
    cells = np.argwhere(occ > -1 if anywhere else occ > 0.5)
    return frame.pixel_to_world(cells[rng.integers(len(cells))] + rng.uniform(0.0, 1.0, 2))


def both(planner: HiDePlanner, occ: np.ndarray, frame: GridFrame, pos: np.ndarray, goal: np.ndarray,
         value_map: object = None) -> tuple[PlanResult, PlanResult]:
    """(torch path, numpy path) for one request."""
    try:
        planner.numpy_plan = False
        slow = planner.plan(occ, frame, pos, goal, value_map=value_map)
    finally:
        planner.numpy_plan = True
    return slow, planner.plan(occ, frame, pos, goal, value_map=value_map)


def assert_same(slow: PlanResult, fast: PlanResult, where: str) -> None:
    assert (fast.pixel, fast.escaped) == (slow.pixel, slow.escaped), where
    assert np.array_equal(fast.absolute, slow.absolute) and np.array_equal(fast.subgoal, slow.subgoal), where
    assert np.array_equal(fast.value_map, slow.value_map), where
    for a, b in ((fast.covariance, slow.covariance), (fast.covariance_px, slow.covariance_px)):
        # relative to the matrix: a small ρ·σσ off the diagonal carries the float32 rounding of the σ's
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * np.abs(b).max(), err_msg=where)
    np.testing.assert_allclose(fast.mask, slow.mask, rtol=0, atol=1e-5, err_msg=where)
    assert fast.q == pytest.approx(slow.q, rel=RTOL, abs=1e-5), where
    assert fast.frame == slow.frame and fast.mask.dtype == slow.mask.dtype == np.float32


def cases(planners: list[str]) -> Iterator[tuple[str, str, HiDePlanner]]:
    for name in planners:
        published = REGISTRY.load_layer(PINNED.get(name, f"planner/{name}"))
        for label, over in VARIANTS.items():
            yield name, label, variant(published, **over) if over else published


@pytest.mark.parametrize("name", PUBLISHED)
def test_numpy_plan_matches_the_torch_path_on_random_problems(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(sum(map(ord, name)))
    for _, label, planner in cases([name]):
        ppc, mpp = planner.config.pixels_per_cell, planner.config.metres_per_pixel
        seen = {"decisions": 0, "escapes": 0, "off centre": 0}
        for _ in range(25):
            occ, frame = random_problem(rng, ppc, mpp)
            if (occ > 0.5).sum() < 2:
                continue
            goal = point(rng, occ, frame)
            cache: dict[tuple[int, int], torch.Tensor] = {}

            def value_map(grid: torch.Tensor, goal_rc: torch.Tensor, _p: HiDePlanner = planner,
                          _c: dict[tuple[int, int], torch.Tensor] = cache) -> torch.Tensor:
                key = (int(goal_rc[0, 0]), int(goal_rc[0, 1]))
                if key not in _c:
                    _c[key] = _p.value_map(grid, goal_rc)
                return _c[key]

            for k in range(6):
                pos = point(rng, occ, frame, anywhere=k == 5)
                slow, fast = both(planner, occ, frame, pos, goal, value_map)
                assert_same(slow, fast, f"{name}, {label}: pose {pos.tolist()}, goal {goal.tolist()}")
                seen["decisions"] += 1
                seen["escapes"] += fast.escaped
                seen["off centre"] += fast.pixel != tuple(frame.pixel_index(pos))
        assert seen["decisions"] > 100 and seen["off centre"] > seen["decisions"] // 2, (label, seen)
    # and the numpy path is what plan() ran: with the torch path broken, it still answers
    monkeypatch.setattr(HiDePlanner, "_plan_torch", lambda *a, **k: pytest.fail("took the torch path"))
    planner.plan(occ, frame, point(rng, occ, frame), goal)


def test_the_comparison_covers_escapes_and_line_of_sight() -> None:
    """Problems like those above include corner escapes and windows cut by the line of sight."""
    planner = variant(REGISTRY.load_layer(BALL), mask_shape="gaussian")
    rng = np.random.default_rng(3)
    escapes = cut = 0
    for _ in range(40):
        occ, frame = random_problem(rng, 4, planner.config.metres_per_pixel)
        if (occ > 0.5).sum() < 2:
            continue
        pos = point(rng, occ, frame)
        slow, fast = both(planner, occ, frame, pos, point(rng, occ, frame))
        assert_same(slow, fast, "gaussian ball")
        escapes += fast.escaped
        pos_rc = frame.world_to_pixel(pos).astype(np.float32)
        window = planner.attention.mask_np(planner.attention.params_np(fast.value_map, occ, pos_rc), pos_rc,
                                           *occ.shape)
        cut += bool(((window > 0.5) & (occ > 0.5) & (fast.mask == 0)).any())
    assert escapes > 0 and cut > 10, (escapes, cut)


def test_window_twins_match_torch() -> None:
    rng = np.random.default_rng(0)
    learned = REGISTRY.load_layer(BALL).attention
    for _ in range(100):
        h, w = (int(v) for v in rng.integers(4, 40, 2))
        occ = (rng.random((h, w)) > 0.3).astype(np.float32)
        value = -rng.random((h, w)).astype(np.float32)
        pos = np.array([rng.uniform(0, h), rng.uniform(0, w)], dtype=np.float32)
        grid_t, value_t, pos_t = (torch.from_numpy(a)[None] for a in (occ, value, pos))
        with torch.no_grad():
            assert np.array_equal(crop_patch_np((1.0 + value, occ), pos, 15),
                                  crop_patches(torch.stack([1.0 + value_t, grid_t], 1), pos_t, 15)[0].numpy())
            params = learned.params(value_t, grid_t, pos_t)
            fast = learned.params_np(value, occ, pos)
            slow = np.array([float(params.sigma_row[0]), float(params.sigma_col[0]), float(params.rho[0])])
            np.testing.assert_allclose(fast, slow, rtol=RTOL, atol=1e-6)
            cov = params.covariance()[0].numpy()
            np.testing.assert_allclose(learned.covariance_np(fast, h, w), cov, rtol=RTOL, atol=RTOL * np.abs(cov).max())
            # the mask on the same parameters: float32 rounding of exp only
            exact = params.__class__(*(torch.from_numpy(fast[i:i + 1]) for i in range(3)))
            for shape in ("ellipse", "gaussian"):
                win = AttentionWindow("learned", shape=shape)
                np.testing.assert_allclose(win.mask_np(fast, pos, h, w), win.mask(exact, pos_t, h, w)[0].numpy(),
                                           rtol=0, atol=5e-7)
            for kind in ("fixed3", "fixed5", "fixed9", "none"):
                win = AttentionWindow(kind)
                assert win.params_np(value, occ, pos) is None
                assert np.array_equal(win.mask_np(None, pos, h, w), win.mask(None, pos_t, h, w)[0].numpy())
                assert np.array_equal(win.covariance_np(None, h, w), win.fixed_covariance(1, h, w)[0].numpy())
    q = torch.linspace(0.0, 400.0, 4001)
    for shape in ("ellipse", "gaussian"):
        np.testing.assert_allclose(soft_mask_np(q.numpy(), shape, 2.0, 0.25, 3.0),
                                   soft_mask(q, shape, 2.0, 0.25, 3.0).numpy(), rtol=0, atol=5e-7)


def test_visibility_map_np_is_the_batched_call() -> None:
    rng = np.random.default_rng(1)
    cache = VisibilityCache(0.45, reach_px=18.0)
    for _ in range(30):
        occ = (rng.random(tuple(int(v) for v in rng.integers(6, 40, 2))) > 0.25).astype(np.float32)
        pos = (rng.uniform(0, 1, 2) * occ.shape).astype(np.float32)  # in walls too (the nearest free pixel)
        assert np.array_equal(cache.map_np(occ > 0.5, pos), cache(torch.from_numpy(occ)[None],
                                                                   torch.from_numpy(pos)[None])[0].numpy())


def test_numpy_plan_reads_the_weights_as_they_are_now() -> None:
    """In-place updates (an optimiser step, ``load_state_dict``), rebound parameters and deep copies: the numpy
    path never answers from stale weights."""
    planner = variant(REGISTRY.load_layer(BALL))
    other = REGISTRY.load_layer("planner/ant")
    occ = np.kron(np.array([[1, 1, 1, 0], [1, 0, 1, 1], [1, 1, 1, 1]], dtype=np.float32), np.ones((4, 4), np.float32))
    frame = GridFrame(*occ.shape, planner.config.metres_per_pixel)
    pos, goal = np.array([-6.3, 2.1]), np.array([5.8, -3.9])

    def check() -> np.ndarray:
        slow, fast = both(planner, occ, frame, pos, goal)
        assert_same(slow, fast, "ball")
        return fast.covariance

    before = check()
    with torch.no_grad():
        planner.attention.head.bias.add_(torch.tensor([0.7, -0.4, 0.5]))  # in place, as an optimiser step
    moved = check()
    assert not np.allclose(moved, before, rtol=1e-3)
    planner.attention.load_state_dict(other.attention.state_dict())  # in place (copy_)
    loaded = check()
    assert not np.allclose(loaded, moved, rtol=1e-3)
    planner.attention.head.weight = nn.Parameter(planner.attention.head.weight.detach() * 3)  # rebound
    rebound = check()
    assert not np.allclose(rebound, loaded, rtol=1e-3)
    twin = copy.deepcopy(planner)
    with torch.no_grad():
        twin.attention.net[0].weight.mul_(0.5)
    slow, fast = both(twin, occ, frame, pos, goal)
    assert_same(slow, fast, "a copy")
    assert np.allclose(check(), rebound)  # the original is untouched by its copy's update


def test_planners_outside_the_numpy_path_take_the_torch_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """A learned reachability map (no numpy twin; no published planner has one) runs the batched torch path."""
    monkeypatch.setattr(HiDePlanner, "_plan_numpy", lambda *a, **k: pytest.fail("took the numpy path"))
    occ = np.ones((16, 16), dtype=np.float32)
    frame = GridFrame(16, 16, 1.0)
    reach = variant(REGISTRY.load_layer(BALL), reach_map=True)
    assert reach.plan(occ, frame, np.array([-3.2, 2.5]), np.array([4.0, -4.0])).pixel


def test_subgoal_route_answers_the_same_both_ways(tmp_path: Path) -> None:
    import json

    from hide.server.app import ServerConfig, build_state
    from hide.server.pool import Deadline
    from hide.server.routes.planning import _subgoal
    from hide.server.schemas import SubgoalRequest

    state = build_state(ServerConfig(registry=default_root()))
    rng = np.random.default_rng(2)
    grid = ["########", "#..#...#", "#.##.#.#", "#....#.#", "##.#...#", "#..#.#.#", "#......#", "########"]
    free = [(r, c) for r, row in enumerate(grid) for c, ch in enumerate(row) if ch == "."]
    for planner in ("ball", "ball-fixed5", "ball-absolute"):
        lp = state.models.planner(planner)
        for _ in range(20):
            (r, c), (gr, gc) = (free[i] for i in rng.choice(len(free), 2, replace=False))
            req = SubgoalRequest(planner=planner, grid=grid, cell_size=2.0, goal=[gc * 2.0 - 7.0, 7.0 - gr * 2.0],
                                 pose=[c * 2.0 - 8.0 + rng.uniform(0.1, 1.9), 8.0 - r * 2.0 - rng.uniform(0.1, 1.9)])
            answers = []
            for fast in (False, True):
                lp.planner.numpy_plan = fast
                answers.append(json.loads(_subgoal(state, req, Deadline(10.0))))
            slow, quick = answers
            assert quick["pixel"] == slow["pixel"] and quick["absolute"] == slow["absolute"]
            assert quick["subgoal"] == slow["subgoal"] and quick["model"] == slow["model"]
            np.testing.assert_allclose(quick["covariance"], slow["covariance"], rtol=RTOL,
                                       atol=RTOL * np.abs(slow["covariance"]).max())
        lp.planner.numpy_plan = True
