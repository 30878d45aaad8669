"""MVProp value propagation: exactness, agreement between engines, gradients, coverage of big grids."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
import torch
from grid_helpers import bfs8

from hide.agents.grid import occupancy_from_rows
from hide.planners.mvprop import (
    MVProp,
    _NumbaPropagate,
    hop_bound,
    propagate_naive,
    propagate_numba,
    propagate_torch,
)


def _brute_max_product(p: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Reference: Dijkstra on −log p in float64 (independent of the implementation under test)."""
    h, w = p.shape
    dist = np.full((h, w), np.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < h and 0 <= cc < w:
                    nd = d - np.log(float(p[rr, cc]))
                    if nd < dist[rr, cc]:
                        dist[rr, cc] = nd
                        heapq.heappush(heap, (nd, (rr, cc)))
    return np.exp(-dist)


def test_known_corridor_values():
    p = torch.full((1, 1, 5), 0.5)
    v, _ = propagate_torch(p, torch.tensor([0]))
    np.testing.assert_allclose(v[0, 0].numpy(), [1, 0.5, 0.25, 0.125, 0.0625])
    u, _, _ = propagate_numba(p.numpy(), np.array([0]))
    np.testing.assert_allclose(u[0, 0], [1, 0.5, 0.25, 0.125, 0.0625])


def test_random_p_matches_float64_dijkstra():
    rng = np.random.default_rng(0)
    p = rng.uniform(0.3, 0.99, size=(3, 9, 13)).astype(np.float32)
    goals = [(0, 0), (4, 6), (8, 12)]
    u, _, _ = propagate_numba(p, np.array([r * 13 + c for r, c in goals]))
    for b, g in enumerate(goals):
        np.testing.assert_allclose(u[b], _brute_max_product(p[b], g), rtol=1e-5, atol=1e-7)


def _hand_set_mvprop() -> MVProp:
    """p = sigmoid(20·grid − 10): ≈1 on free pixels, ≈4.5e-5 on walls."""
    m = MVProp()
    with torch.no_grad():
        for conv in (m.conv_h, m.conv_p):
            conv.weight.zero_()
            conv.bias.zero_()
        m.conv_h.weight[0, 0, 1, 1] = 1.0
        m.conv_p.weight[0, 0, 1, 1] = 20.0
        m.conv_p.bias.fill_(-10.0)
    return m


def test_value_map_is_max_product_of_bfs_path_on_a_maze():
    rows = ["#######", "#S..#.#", "#.#.#.#", "#.#...#", "#.###G#", "#######"]
    grid = occupancy_from_rows(rows, 1)
    goal = (4, 5)
    m = _hand_set_mvprop()
    v = m(torch.from_numpy(grid)[None], torch.tensor([goal]))[0].detach().numpy()
    pf = float(torch.sigmoid(torch.tensor(10.0)))
    d = bfs8(grid, goal)
    free = d >= 0
    np.testing.assert_allclose(v[free], pf ** d[free] - 1.0, atol=1e-5)
    assert v[goal] == 0.0
    assert (v[~free] < v[free].min()).all()  # walls are far worse than any free pixel


@pytest.mark.parametrize("shape", [(4, 12, 10), (2, 24, 24), (3, 7, 31)])
def test_engines_agree_bitwise_on_values(shape):
    torch.manual_seed(1)
    b, h, w = shape
    p = torch.rand(shape) * 0.9 + 0.05
    goal = torch.randint(0, h * w, (b,))
    u_nb = _NumbaPropagate.apply(p, goal)
    u_t, _ = propagate_torch(p, goal)
    v_n, _ = propagate_naive(p, goal, None)
    assert torch.equal(u_nb, u_t)
    torch.testing.assert_close(u_nb - 1.0, v_n, atol=1e-6, rtol=0)


def test_engines_agree_through_the_module_on_binary_grids():
    rng = np.random.default_rng(3)
    grid = torch.from_numpy((rng.random((5, 16, 20)) > 0.3).astype(np.float32))
    goal = torch.from_numpy(rng.integers(0, [16, 20], size=(5, 2)))
    m = MVProp()
    out = {}
    for impl in ("numba", "torch", "naive"):
        m.impl = impl
        out[impl] = m(grid, goal).detach()
    assert torch.equal(out["numba"], out["torch"])
    torch.testing.assert_close(out["numba"], out["naive"], atol=1e-6, rtol=0)


def test_gradients_match_autograd_of_the_naive_loop():
    torch.manual_seed(2)
    b, h, w = 3, 11, 9
    p0 = torch.rand(b, h, w) * 0.9 + 0.05
    goal = torch.randint(0, h * w, (b,))
    g = torch.randn(b, h, w)
    _, k = propagate_torch(p0, goal)
    grads = {}
    for name in ("numba", "torch", "naive"):
        p = p0.clone().requires_grad_()
        if name == "numba":
            v = _NumbaPropagate.apply(p, goal) - 1.0
        elif name == "torch":
            v = propagate_torch(p, goal)[0] - 1.0
        else:
            v = propagate_naive(p, goal, k + 2)[0]
        (v * g).sum().backward()
        grads[name] = p.grad
    assert grads["naive"].abs().max() > 0.1
    torch.testing.assert_close(grads["numba"], grads["naive"], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(grads["torch"], grads["naive"], atol=1e-5, rtol=1e-5)


def test_parameter_gradients_match_naive():
    # continuous-valued input images give continuous p (no exact ties between different paths)
    torch.manual_seed(4)
    x = torch.rand(2, 10, 12)
    goal = torch.tensor([[0, 0], [5, 7]])
    m = MVProp()
    grads = {}
    for impl in ("numba", "naive"):
        m.impl = impl
        m.zero_grad()
        (m(x, goal) ** 2).sum().backward()
        grads[impl] = [prm.grad.clone() for prm in m.parameters()]
    for a, b in zip(grads["numba"], grads["naive"], strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def _serpentine_rows(n: int) -> list[str]:
    """An n×n-cell maze whose single corridor snakes through every other row."""
    rows = ["#" * n]
    inner = n - 2
    for i in range(1, n - 1):
        if i % 2 == 1:
            rows.append("#" + "." * inner + "#")
        elif (i // 2) % 2 == 1:
            rows.append("#" * (n - 2) + ".#")
        else:
            rows.append("#." + "#" * (n - 2))
    rows.append("#" * n)
    return rows


def test_fixed_point_covers_a_40x40_grid_where_k35_does_not():
    grid = occupancy_from_rows(_serpentine_rows(10), 4)  # 40×40 pixels
    assert grid.shape == (40, 40)
    goal = (4, 4)
    need = hop_bound(grid, goal)
    assert need > 35
    m = _hand_set_mvprop()
    gt = torch.from_numpy(grid)[None]
    gr = torch.tensor([goal])
    v = m(gt, gr)[0].detach().numpy()
    free = grid > 0.5
    assert (v[free] > -1.0 + 1e-3).all()  # every free pixel sees the goal
    m.impl, m.naive_k = "naive", 35
    v35 = m(gt, gr)[0].detach().numpy()
    assert (v35[free] == -1.0).any()  # the authors' fixed k leaves the far end at −1


def test_bad_inputs_raise_clear_errors():
    m = MVProp()
    with pytest.raises(ValueError, match="outside"):
        m(torch.ones(1, 4, 4), torch.tensor([[4, 0]]))
    with pytest.raises(ValueError, match=r"\(B, H, W\)"):
        m(torch.ones(4, 4), torch.tensor([[0, 0]]))
    m.impl = "bogus"  # type: ignore[assignment]
    with pytest.raises(ValueError, match="bogus"):
        m(torch.ones(1, 4, 4), torch.tensor([[0, 0]]))
