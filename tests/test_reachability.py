"""The learned reachability map (hide.planners.reachability): its geometry, its use in the planner and the learner,
and that a planner without the line-of-sight mask learns from labelled outcomes to pick a reachable subgoal."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hide.planners.learner import PlannerLearner, PlannerLearnerConfig, PlannerReplay
from hide.planners.planner import HiDePlanner, PlannerConfig
from hide.planners.reachability import ReachabilityMap
from hide.planners.visibility import visible_from


def _walled_grid() -> np.ndarray:
    """16×16 px: a fence, and a wall at column 8 from the top down to row 11 (a gap at rows 12-14)."""
    g = np.ones((16, 16), dtype=np.float32)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = 0.0
    g[:12, 8] = 0.0
    return g


def test_map_agrees_with_at_and_the_local_square_with_the_full_map() -> None:
    torch.manual_seed(0)
    reach = ReachabilityMap()
    with torch.no_grad():  # a passability that differs between walls and free pixels
        reach.net[-1].weight.normal_(0.0, 1.0)
    grid = torch.from_numpy(np.stack([_walled_grid()] * 3))
    pos = torch.tensor([[3.5, 5.2], [13.1, 2.7], [8.6, 12.5]])
    full = reach.map(grid, pos)
    local = reach.map(grid, pos, half=4)
    assert full.shape == (3, 16, 16) and bool(((full > 0) & (full <= 1)).all())
    own = torch.floor(pos).long()
    for i in range(3):
        r0, c0 = own[i].tolist()
        box = (slice(max(r0 - 4, 0), r0 + 5), slice(max(c0 - 4, 0), c0 + 5))
        assert torch.allclose(local[i][box], full[i][box], atol=1e-6)
        outside = torch.ones(16, 16, dtype=torch.bool)
        outside[box] = False
        assert bool((local[i][outside] == 0).all())
    pix = torch.tensor([[3, 12], [10, 2], [14, 14]])
    at = reach.at(grid, pos, pix).exp()
    assert torch.allclose(at, full[torch.arange(3), pix[:, 0], pix[:, 1]], atol=1e-6)
    # zero length: r = 1; untrained: nearly uniform passability, so walls do not block yet
    zero = reach.at(grid[:1], torch.tensor([[3.5, 5.5]]), torch.tensor([[3, 5]])).exp().detach()
    assert float(zero) == pytest.approx(1.0)
    fresh = ReachabilityMap()
    assert float(fresh.map(grid[:1], pos[:1]).min()) > 0.5


def test_cross_entropy_is_finite_at_the_extremes_and_matches_the_formula() -> None:
    log_r = torch.log(torch.tensor([0.9, 0.2, 1.0, 1e-30]))
    y = torch.tensor([1.0, 0.0, 1.0, 0.0])
    bce = ReachabilityMap.cross_entropy(log_r, y)
    r = log_r.exp().clamp(1e-12, 1 - 1e-6)
    expected = -(y * torch.log(r) + (1 - y) * torch.log(1 - r)).mean()
    assert torch.isfinite(bce) and float(bce) == pytest.approx(float(expected), rel=1e-3)


def _labelled_batch(grid: np.ndarray, rng: np.random.Generator, n: int) -> tuple[torch.Tensor, ...]:
    """Positions on free pixels, targets within ±6 px; label: the target is in straight-line sight (the stand-in
    for an obstacle-blind controller's outcome)."""
    free = np.argwhere(grid > 0.5)
    seen = {(int(r), int(c)): visible_from(grid, (int(r), int(c))) for r, c in free}
    pos, pix, lab = [], [], []
    while len(pos) < n:
        own = free[rng.integers(len(free))]
        tgt = own + rng.integers(-6, 7, size=2)
        if not (0 <= tgt[0] < 16 and 0 <= tgt[1] < 16) or grid[tgt[0], tgt[1]] < 0.5:
            continue
        pos.append(own + rng.uniform(0.2, 0.8, size=2))
        pix.append(tgt)
        lab.append(float(seen[int(own[0]), int(own[1])][tgt[0], tgt[1]]))
    return (torch.tensor(np.array(pos), dtype=torch.float32), torch.tensor(np.array(pix)),
            torch.tensor(lab, dtype=torch.float32))


def test_a_planner_without_the_mask_learns_to_pick_a_reachable_subgoal() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    grid = _walled_grid()
    planner = HiDePlanner(PlannerConfig(window="fixed9", line_of_sight=False, reach_map=True))
    g = torch.from_numpy(grid)[None]
    goal, pos = torch.tensor([[3, 11]]), torch.tensor([[3.5, 5.5]])
    visible = visible_from(grid, (3, 5))

    def chosen() -> tuple[int, int]:
        r, c = planner.select(g, goal, pos)[0].tolist()
        return r, c

    before = chosen()
    assert not visible[before]  # untrained, it sends the obstacle-blind controller behind the wall ...
    opt = torch.optim.Adam(planner.reachability.parameters(), lr=1e-2)
    for _ in range(60):
        p, a, y = _labelled_batch(grid, rng, 128)
        log_r = planner.reachability.at(g.expand(len(p), 16, 16), p, a)
        loss = ReachabilityMap.cross_entropy(log_r, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = chosen()
    assert visible[after], (before, after)  # ... trained on outcomes, it picks a pixel it can reach


def test_the_learner_trains_the_map_from_reached_labels_only(tmp_path) -> None:
    torch.manual_seed(1)
    rng = np.random.default_rng(1)
    grid = _walled_grid()
    planner = HiDePlanner(PlannerConfig(window="fixed9", line_of_sight=False, reach_map=True))
    learner = PlannerLearner(planner, PlannerLearnerConfig(batch_size=64, window_loss="bellman"))
    replay = PlannerReplay(500)
    p, a, y = _labelled_batch(grid, rng, 200)
    for i in range(200):
        replay.add(grid, goal_rc=(3, 11), pos_rc=p[i].numpy(), action_rc=a[i].numpy(), reward=-1.0,
                   next_pos_rc=p[i].numpy(), done=False, reached=bool(y[i]) if i % 2 else None)
    before = {k: v.clone() for k, v in planner.reachability.state_dict().items()}
    metrics = learner.update(replay.sample(64, rng))
    assert np.isfinite(metrics["reach_bce"]) and 0.0 < metrics["reach_pos"] < 1.0
    assert any(not torch.equal(before[k], v) for k, v in planner.reachability.state_dict().items())
    # a checkpointed buffer round-trips the labels; one written before the field existed loads as unlabelled
    state = replay.state_tensors()
    again = PlannerReplay(500)
    again.load_state_tensors(state)
    assert np.array_equal(np.isnan(again.data["reached"][:200]), np.isnan(replay.data["reached"][:200]))
    old = {k: v for k, v in state.items() if k != "data.reached"}
    legacy = PlannerReplay(500)
    legacy.load_state_tensors(old)
    assert bool(np.isnan(legacy.data["reached"][:200]).all())


def test_published_planners_are_unchanged_by_the_new_fields() -> None:
    from hide.registry import Registry

    planner = Registry().load_layer("planner/ball@2", kind="planner")
    assert planner.config.reach_map is False and planner.config.line_of_sight is True
    assert not hasattr(planner, "reachability")
    assert "reach_map" not in planner.interface().extra


def _diagonal_gap_grid() -> np.ndarray:
    """12×12 px, 4 px per cell: the top-right and bottom-left 4×4 blocks are walls, so the top-left and
    bottom-right free blocks meet only at a corner (a diagonal gap no body passes); a free margin all round
    joins them the long way."""
    g = np.ones((12, 12), dtype=np.float32)
    g[2:6, 6:10] = 0.0
    g[6:10, 2:6] = 0.0
    return g


def test_a_value_gate_stops_the_value_map_at_a_pixel_the_map_blocks() -> None:
    grid = _diagonal_gap_grid()
    g = torch.from_numpy(grid)[None]
    goal = torch.tensor([[8, 8]])
    plain = HiDePlanner(PlannerConfig(reach_map=True, line_of_sight=False))
    gated = HiDePlanner(PlannerConfig(reach_map=True, line_of_sight=False, value_gate="passability"))
    gated.load_state_dict(plain.state_dict())
    with torch.no_grad():
        # a passability that blocks the gap's two free corner pixels and passes everything else
        plain.reachability.net[-1].weight.zero_()
        plain.reachability.net[-1].bias.fill_(10.0)
        gated.load_state_dict(plain.state_dict())
        v_plain = plain.value_map(g, goal)[0]
        calls: list[torch.Tensor] = []
        original = gated.reachability.log_passability

        def blocked(grid_in: torch.Tensor) -> torch.Tensor:
            out = original(grid_in).clone()
            out[:, 5, 5] = out[:, 6, 6] = -20.0
            calls.append(out)
            return out

        gated.reachability.log_passability = blocked
        v_gated = gated.value_map(g, goal)[0]
    assert calls, "the gate reads the learned passability"
    # through the gap the plain value map is one diagonal step from the goal side; the gated one is not
    assert v_gated[5, 5] < v_plain[5, 5] - 0.5
    # the top-left block now gets its value the long way round: lower than through the gap, still above nothing
    assert v_gated[3, 3] < v_plain[3, 3] and v_gated[3, 3] > -1.0 + 1e-3
    # pixels that do not route through the gap keep their value
    assert torch.allclose(v_gated[8:10, 8:10], v_plain[8:10, 8:10], atol=1e-4)


def test_the_relative_gate_passes_open_space_unchanged() -> None:
    torch.manual_seed(0)
    cfg = PlannerConfig(reach_map=True, line_of_sight=False, value_gate="relative")
    planner = HiDePlanner(cfg)
    open_grid = torch.ones(1, 12, 12)
    open_grid[:, 0, :] = open_grid[:, -1, :] = open_grid[:, :, 0] = open_grid[:, :, -1] = 0.0
    ungated = HiDePlanner(PlannerConfig(reach_map=True, line_of_sight=False))
    ungated.load_state_dict(planner.state_dict())
    goal = torch.tensor([[6, 6]])
    with torch.no_grad():
        # q < 1 everywhere (q_init 0.97), yet the open interior (whose 7×7 neighbourhood is free) is not gated at all
        v, v0 = planner.value_map(open_grid, goal)[0], ungated.value_map(open_grid, goal)[0]
    assert float(planner.reachability.open_log_q().exp()) < 0.99
    assert torch.allclose(v[4:8, 4:8], v0[4:8, 4:8], atol=1e-5)


def test_value_gate_options_are_checked() -> None:
    with pytest.raises(ValueError, match="needs reach_map"):
        PlannerConfig(value_gate="relative")
    with pytest.raises(ValueError, match="value_gate must be"):
        PlannerConfig(reach_map=True, value_gate="sometimes")
    from hide.planners.mvprop import MVProp

    with pytest.raises(ValueError, match="gate must be"):
        MVProp()(torch.ones(1, 6, 6), torch.tensor([[2, 2]]), gate=torch.ones(1, 5, 5))


def test_the_published_round_2_planner_gates_its_value_map() -> None:
    """`planner/ball@6` (research/learning.md § 7): no mask, the learned reachability map, the relative value
    gate; on a grid with a diagonal wall junction the gate lowers values and never raises one."""
    import dataclasses

    from hide.registry import Registry

    planner = Registry().load_layer("planner/ball@6", kind="planner")
    c = planner.config
    assert (c.line_of_sight, c.reach_map, c.value_gate) == (False, True, "relative")
    ungated = HiDePlanner(dataclasses.replace(c, value_gate="none"))
    ungated.load_state_dict(planner.state_dict())
    grid = torch.from_numpy(np.kron(np.array([[1, 1, 1, 1, 1], [1, 1, 0, 1, 1], [1, 0, 1, 1, 1], [1, 1, 1, 1, 1],
                                              [1, 1, 1, 1, 1]], dtype=np.float32), np.ones((4, 4), np.float32)))
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 0.0
    goal = torch.tensor([[14, 14]])
    with torch.no_grad():
        v, v0 = planner.value_map(grid[None], goal)[0], ungated.value_map(grid[None], goal)[0]
    assert bool((v <= v0 + 1e-6).all())  # the gate only ever takes value away
    assert float((v0 - v).max()) > 0.01   # and here it does
