"""3-D planning core: MVProp over voxels, the full-covariance window, the 3-D planners and voxel frames."""

from __future__ import annotations

import heapq
import itertools
import json

import numpy as np
import pytest
import torch

from hide.agents.bodies.reacher3 import GRID_CELL_SIZES, GRID_SHAPE, JOINT_HIGH, JOINT_LOW
from hide.agents.voxels import VoxelFrame, check_voxel_plan_call, segments_free
from hide.interface import GridSpec, InterfaceSpec
from hide.planners.classical3d import Classical3DConfig, ClassicalPlanner3D, geodesic_distance_3d
from hide.planners.mvprop3d import (
    MVProp3D,
    _NumbaPropagate3D,
    propagate_naive_3d,
    propagate_numba_3d,
    propagate_torch_3d,
)
from hide.planners.planner3d import HiDePlanner3D, Planner3DConfig
from hide.planners.window3d import AttentionWindow3D, Window3DParams

CELLS = GRID_CELL_SIZES
FRAME = VoxelFrame.spanning(JOINT_LOW, JOINT_HIGH, GRID_SHAPE)


def _brute_max_product_3d(p: np.ndarray, goal: tuple[int, int, int]) -> np.ndarray:
    """Reference: Dijkstra on −log p in float64 over 26 neighbours (independent of the kernels)."""
    dist = np.full(p.shape, np.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    steps = [s for s in itertools.product((-1, 0, 1), repeat=3) if any(s)]
    while heap:
        d, v = heapq.heappop(heap)
        if d > dist[v]:
            continue
        for s in steps:
            n = tuple(a + b for a, b in zip(v, s, strict=True))
            if all(0 <= n[i] < p.shape[i] for i in range(3)):
                nd = d - np.log(float(p[n]))
                if nd < dist[n]:
                    dist[n] = nd
                    heapq.heappush(heap, (nd, n))
    out = np.exp(-dist)
    out[goal] = 1.0
    return out


def _wall_grid() -> np.ndarray:
    occ = np.ones(FRAME.shape, np.float32)
    occ[8, :10, :] = 0.0  # a wall across q1 with a gap at high q2
    return occ


def test_engines_agree_with_a_brute_force_reference():
    rng = np.random.default_rng(0)
    p = rng.uniform(0.05, 1.0, (3, 7, 6, 8)).astype(np.float32)
    goals = np.array([0, 100, 335])
    u, _, _ = propagate_numba_3d(p, goals)
    ut, _ = propagate_torch_3d(torch.from_numpy(p), torch.from_numpy(goals))
    vn, _ = propagate_naive_3d(torch.from_numpy(p), torch.from_numpy(goals), None)
    assert np.array_equal(u, ut.numpy())  # same least fixed point of the same float32 products
    np.testing.assert_allclose(u - 1.0, vn.numpy(), atol=2e-7)
    for b, g in enumerate(goals):
        ref = _brute_max_product_3d(p[b], np.unravel_index(g, p.shape[1:]))
        np.testing.assert_allclose(u[b], ref, rtol=1e-4)


def test_numba_backward_matches_autograd_of_the_torch_engine():
    rng = np.random.default_rng(1)
    p = torch.from_numpy(rng.uniform(0.1, 0.95, (2, 5, 6, 7)).astype(np.float32)).requires_grad_()
    goals = torch.tensor([3, 170])
    weights = torch.from_numpy(rng.normal(size=p.shape).astype(np.float32))
    (_NumbaPropagate3D.apply(p, goals) * weights).sum().backward()
    exact = p.grad.clone()
    p.grad = None
    (propagate_torch_3d(p, goals)[0] * weights).sum().backward()
    torch.testing.assert_close(exact, p.grad, atol=1e-5, rtol=1e-4)


def test_mvprop3d_values_fall_off_from_the_goal_and_walls_block():
    torch.manual_seed(0)
    mv = MVProp3D()
    grid = torch.from_numpy(_wall_grid())[None]
    v = mv(grid, torch.tensor([[13, 3, 7]]))[0]
    assert v[13, 3, 7] == 0.0 and (v <= 0).all() and (v >= -1).all()
    # an untrained network still sees the wall: behind it, the way round through the gap is longer
    assert v[12, 3, 7] > v[4, 3, 7]
    p = mv.propagation(grid).detach()
    assert float(p[0, 0, 0, 0]) < 1.0  # the 27-tap init does not saturate to p = 1 (all values tied)
    with pytest.raises(ValueError, match="outside"):
        mv(grid, torch.tensor([[16, 0, 0]]))


def test_window3d_covariance_is_positive_definite_and_the_mask_is_the_mahalanobis_ellipse():
    torch.manual_seed(0)
    win = AttentionWindow3D("learned")
    with torch.no_grad():
        win.head.bias.copy_(torch.tensor([0.5, -0.3, 0.2, 2.0, -1.5, 1.0]))  # strongly correlated Σ
    grid = torch.ones(2, 9, 10, 11)
    value = -torch.rand(2, 9, 10, 11)
    pos = torch.tensor([[4.5, 5.2, 5.7], [1.1, 8.9, 0.3]])
    params = win.params(value, grid, pos)
    cov = params.covariance()
    assert torch.allclose(cov, cov.transpose(1, 2))
    assert (torch.linalg.eigvalsh(cov) > 0).all()
    assert (cov[0] - torch.diag(torch.diagonal(cov[0]))).abs().max() > 0.5  # a full covariance, not diagonal
    mask = win.mask(params, pos, (9, 10, 11))
    d = torch.tensor([2.0 + 0.5 - 4.5, 6 + 0.5 - 5.2, 3 + 0.5 - 5.7])
    q = d @ torch.linalg.inv(cov[0]) @ d
    expected = torch.sigmoid((win.radius ** 2 - q) / win.temperature) if q <= win.truncate ** 2 else 0.0
    torch.testing.assert_close(mask[0, 2, 6, 3], torch.as_tensor(expected, dtype=torch.float32), atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(win.mask_at(params, pos, torch.tensor([[2, 6, 3], [1, 8, 0]])),
                               torch.stack([mask[0, 2, 6, 3], mask[1, 1, 8, 0]]))
    # nothing beyond the declared reach
    idx = torch.nonzero(mask[0] > 0).float() + 0.5
    assert (idx - pos[0]).abs().max() <= win.reach_vox
    # the NLL is the multivariate normal's
    disp = torch.tensor([[0.3, -1.0, 0.7], [0.0, 0.0, 0.0]])
    ref = -torch.distributions.MultivariateNormal(torch.zeros(3), covariance_matrix=cov).log_prob(disp)
    torch.testing.assert_close(params.nll(disp), ref, atol=1e-4, rtol=1e-4)


def test_window3d_gradients_reach_the_covariance_network():
    torch.manual_seed(0)
    win = AttentionWindow3D("learned")
    pos = torch.tensor([[4.5, 5.0, 5.0]])
    params = win.params(-torch.rand(1, 9, 10, 11), torch.ones(1, 9, 10, 11), pos)
    win.mask(params, pos, (9, 10, 11)).sum().backward()
    assert win.head.weight.grad.abs().sum() > 0


def occupancy_propagation(planner: HiDePlanner3D) -> HiDePlanner3D:
    """Set the propagation convs so that p ≈ occupancy (free 0.99995, occupied 5e-5): what training is for."""
    with torch.no_grad():
        for conv, (centre, bias) in ((planner.mvprop.conv_h, (1.0, 0.0)), (planner.mvprop.conv_p, (20.0, -10.0))):
            conv.weight.zero_()
            conv.weight[0, 0, 1, 1, 1] = centre
            conv.bias.fill_(bias)
    return planner


@pytest.mark.parametrize("make", [lambda: occupancy_propagation(HiDePlanner3D()), ClassicalPlanner3D,
                                  lambda: ClassicalPlanner3D(Classical3DConfig(method="direct"))])
def test_planners_reach_the_goal_and_only_the_straight_line_crosses_the_wall(make):
    torch.manual_seed(0)
    planner = make()
    occ = _wall_grid()
    free = occ > 0.5
    q, goal = FRAME.voxel_center(np.array([3, 3, 7])), FRAME.voxel_center(np.array([13, 3, 7]))
    crossed_wall = False
    for _ in range(30):
        res = planner.plan(occ, FRAME, q, goal)
        assert res.absolute.shape == (3,) and np.allclose(res.relative, res.absolute - q)
        a, b = FRAME.to_voxel(q), FRAME.to_voxel(res.absolute)
        crossed_wall |= not bool(segments_free(free, a, b[None])[0])
        q = res.absolute
        if np.allclose(q, goal):
            break
    assert np.allclose(q, goal)
    is_direct = getattr(planner.config, "method", None) == "direct"
    assert crossed_wall == is_direct  # only the straight line drives through the occupied voxels


def test_shortest_path_distances_are_26_connected_and_do_not_cut_corners():
    free = np.ones((3, 3, 3), bool)
    dist = geodesic_distance_3d(free, (0, 0, 0))
    assert dist[2, 2, 2] == pytest.approx(2 * np.sqrt(3))
    free[1, 1, 1] = False
    dist = geodesic_distance_3d(free, (0, 0, 0))
    assert dist[2, 2, 2] > 2 * np.sqrt(3)  # the diagonal through the occupied centre is not allowed
    assert np.isinf(geodesic_distance_3d(free, (0, 0, 0))[1, 1, 1])


def test_voxel_plan_call_is_strict():
    occ = _wall_grid()
    good = FRAME.voxel_center(np.array([3, 3, 7]))
    check_voxel_plan_call(occ, FRAME, good, good, CELLS)
    with pytest.raises(ValueError, match="shape"):
        check_voxel_plan_call(occ[:, :, :5], FRAME, good, good, CELLS)
    with pytest.raises(ValueError, match="3 finite"):
        check_voxel_plan_call(occ, FRAME, np.array([np.nan, 0, 0]), good, CELLS)
    with pytest.raises(ValueError, match="outside"):
        check_voxel_plan_call(occ, FRAME, good, np.array([9.0, 0, 0]), CELLS)
    with pytest.raises(ValueError, match="adapter"):
        check_voxel_plan_call(occ, FRAME, good, good, (0.1, 0.1, 0.1))
    bad = occ.copy()
    bad[0, 0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        check_voxel_plan_call(bad, FRAME, good, good, CELLS)


def test_voxel_frame_round_trips():
    q = np.array([[0.1, -0.2, 1.3], [-3.0, 1.9, -2.5]])
    np.testing.assert_allclose(FRAME.from_voxel(FRAME.to_voxel(q)), q)
    assert FRAME.contains(q).all()
    assert not FRAME.contains(np.array([4.0, 0, 0]))
    assert FRAME.contains(FRAME.clip_inside(np.array([4.0, -9, 9])))


def test_interfaces_declare_rank_3_in_radians_and_round_trip():
    for layer in (HiDePlanner3D(), ClassicalPlanner3D()):
        spec = layer.interface()
        data = json.loads(json.dumps(spec.to_dict()))
        assert data["grid"]["rank"] == 3 and data["grid"]["units"] == "rad"
        assert data["grid"]["cell_sizes"] == list(CELLS)
        assert InterfaceSpec.from_dict(data).to_dict() == data
    assert Planner3DConfig.from_dict(json.loads(json.dumps(Planner3DConfig().to_dict()))) == Planner3DConfig()
    assert Classical3DConfig.from_dict(Classical3DConfig().to_dict()) == Classical3DConfig()


def test_a_2d_grid_spec_serialises_as_before_and_old_manifests_mean_rank_2_metres():
    assert GridSpec(4.0, 4).to_dict() == {"cell_size": 4.0, "pixels_per_cell": 4}
    old = GridSpec.from_dict({"cell_size": 4.0, "pixels_per_cell": 4})
    assert (old.rank, old.cell_sizes, old.units) == (2, None, "m")
    with pytest.raises(ValueError, match="cell_sizes"):
        GridSpec(0.3, 1, rank=3)
    with pytest.raises(ValueError, match="unknown"):
        GridSpec.from_dict({"cell_size": 4.0, "pixels_per_cell": 4, "colour": 1})


def test_window3d_params_covariance_from_cholesky():
    chol = torch.tensor([[[2.0, 0, 0], [1.0, 1.0, 0], [0.5, -0.5, 1.5]]])
    np.testing.assert_allclose(Window3DParams(chol).covariance()[0].numpy(), (chol[0] @ chol[0].T).numpy())


def test_fixed_3d_windows_are_cubes_and_none_lets_everything_through():
    pos = torch.tensor([[4.5, 5.2, 5.7]])
    for kind, side in (("fixed3", 3), ("fixed5", 5)):
        win = AttentionWindow3D(kind)
        mask = win.mask(None, pos, (9, 10, 11))[0]
        idx = torch.nonzero(mask > 0)
        assert len(idx) == side ** 3 and (idx - torch.tensor([4, 5, 5])).abs().max() == side // 2
        assert win.mask_at(None, pos, torch.tensor([[4 + side // 2, 5, 5]])) == 1.0
        assert win.mask_at(None, pos, torch.tensor([[4 + side // 2 + 1, 5, 5]])) == 0.0
        torch.testing.assert_close(win.fixed_covariance(1, (9, 10, 11))[0], torch.eye(3) * side * side / 12.0)
    win = AttentionWindow3D("none")
    assert win.mask(None, pos, (9, 10, 11)).min() == 1.0 and win.reach_vox == float("inf")
    with pytest.raises(ValueError, match="unknown 3-D window"):
        AttentionWindow3D("fixed9")
