"""HiDePlanner and PlannerLearner: API, frames, sizes, gradients to the window, checkpoints, a tiny DQN."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from grid_helpers import bfs8
from safetensors.torch import load_file, save_file

from hide.agents.grid import GridFrame, occupancy_from_rows
from hide.interface import InterfaceSpec
from hide.planners.learner import PlannerLearner, PlannerLearnerConfig, PlannerReplay
from hide.planners.planner import HiDePlanner, PlannerConfig
from hide.planners.visibility import visible_from

MAZE = ["######", "#S...#", "#.##.#", "#..#.#", "##.#G#", "######"]


def _hand_set(planner: HiDePlanner) -> HiDePlanner:
    """Propagation ≈ 0.97 on free pixels, ≈ 0 on walls (a trained-looking map)."""
    with torch.no_grad():
        for conv in (planner.mvprop.conv_h, planner.mvprop.conv_p):
            conv.weight.zero_()
            conv.bias.zero_()
        planner.mvprop.conv_h.weight[0, 0, 1, 1] = 1.0
        planner.mvprop.conv_p.weight[0, 0, 1, 1] = 13.5
        planner.mvprop.conv_p.bias.fill_(-10.0)
    return planner


def test_config_round_trip_and_validation():
    cfg = PlannerConfig(window="fixed5", subgoal_frame="absolute", horizon=20)
    assert PlannerConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="bogus"):
        PlannerConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    with pytest.raises(ValueError, match="fixed4"):
        PlannerConfig(window="fixed4")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="frame"):
        PlannerConfig(subgoal_frame="polar")  # type: ignore[arg-type]


@pytest.mark.parametrize("window, frame, bound", [("learned", "relative", 18.0), ("fixed5", "relative", 3.0),
                                                  ("fixed3", "absolute", 50.0), ("none", "relative", 100.0)])
def test_interface(window, frame, bound):
    planner = HiDePlanner(PlannerConfig(window=window, subgoal_frame=frame, body="ant"))
    spec = planner.interface()
    assert spec.kind == "planner" and spec.body == "ant"
    assert spec.subgoal.frame == frame and spec.subgoal.units == "m" and spec.subgoal.threshold == 0.5
    assert spec.subgoal.bounds == ((-bound, bound), (-bound, bound))
    assert spec.grid.cell_size == 4.0 and spec.grid.pixels_per_cell == 4
    assert [t.name for t in spec.inputs] == ["grid", "pose", "goal"] and spec.inputs[0].shape == (-1, -1)
    assert spec.outputs[0].name == "subgoal"
    assert InterfaceSpec.from_dict(spec.to_dict()) == spec
    assert all(v.dtype == torch.float32 for v in planner.state_dict().values())


@pytest.mark.parametrize("frame", ["relative", "absolute"])
def test_plan_frames(frame):
    torch.manual_seed(0)
    planner = _hand_set(HiDePlanner(PlannerConfig(window="fixed9", subgoal_frame=frame)))
    occ = occupancy_from_rows(MAZE, 4)
    fr = GridFrame(occ.shape[0], occ.shape[1], 1.0)
    pos, goal = np.array([-6.0, 6.0]), np.array([6.0, -6.0])
    res = planner.plan(occ, fr, pos, goal)
    np.testing.assert_allclose(res.relative, res.absolute - pos)
    np.testing.assert_allclose(res.subgoal, res.relative if frame == "relative" else res.absolute)
    np.testing.assert_allclose(res.absolute, fr.pixel_center(np.array(res.pixel)))
    assert res.frame == frame and -40 <= res.q <= 0
    assert occ[res.pixel] == 1.0  # never a wall pixel
    assert res.value_map.shape == occ.shape and res.covariance.shape == (2, 2)
    # progress: the subgoal is closer to the goal (8-connected pixel distance) than the agent
    d = bfs8(occ, fr.pixel_index(goal))
    assert d[res.pixel] < d[tuple(fr.pixel_index(pos))]
    np.testing.assert_allclose(np.abs(res.relative).max(), 4.0, atol=0.51)  # the fixed9 edge, 4 px away


def test_plan_learned_covariance_in_metres_and_bad_inputs():
    planner = HiDePlanner(PlannerConfig(cell_size=2.0, pixels_per_cell=4))  # 0.5 m per pixel
    occ = occupancy_from_rows(MAZE, 4)
    fr = GridFrame(occ.shape[0], occ.shape[1], 0.5)
    res = planner.plan(occ, fr, [-3.0, 3.0], [3.0, -3.0])
    sr, sc = np.sqrt(np.diag(res.covariance_px))
    np.testing.assert_allclose(np.sqrt(np.diag(res.covariance)), [sc * 0.5, sr * 0.5], rtol=1e-6)
    assert np.linalg.eigvalsh(res.covariance).min() > 0
    with pytest.raises(ValueError, match="outside"):
        planner.plan(occ, fr, [30.0, 0.0], [3.0, -3.0])
    with pytest.raises(ValueError, match="m/px"):
        planner.plan(occ, GridFrame(occ.shape[0], occ.shape[1], 1.0), [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        planner.plan(occ, fr, [np.nan, 0.0], [3.0, -3.0])


def test_no_window_selects_the_goal():
    planner = HiDePlanner(PlannerConfig(window="none", line_of_sight=False))
    grid = torch.from_numpy(occupancy_from_rows(MAZE, 4))[None]
    sel = planner.select(grid, torch.tensor([[17, 17]]), torch.tensor([[5.5, 5.5]]))
    assert sel.tolist() == [[17, 17]]


def test_line_of_sight_keeps_subgoals_out_from_behind_walls():
    """With no window at all, the goal behind a wall is not chosen: only pixels in sight are."""
    planner = HiDePlanner(PlannerConfig(window="none"))
    grid = torch.from_numpy(occupancy_from_rows(MAZE, 4))[None]
    pos = torch.tensor([[5.5, 5.5]])
    sel = planner.select(grid, torch.tensor([[17, 17]]), pos)[0].tolist()
    assert sel != [17, 17]
    visible = visible_from(grid[0].numpy(), (5, 5))
    assert visible[sel[0], sel[1]]
    # the mask the argmax sees is zero wherever the straight segment would cross a wall
    mask = planner.window(grid, planner.value_map(grid, torch.tensor([[17, 17]])), pos).mask[0].numpy()
    assert (mask[~visible] == 0).all() and (mask[visible] > 0).all()


def test_visibility_on_a_wall_and_open_floor():
    grid = np.ones((9, 9), np.float32)
    assert visible_from(grid, (4, 4)).all()          # open floor: everything in sight
    grid[:, 6] = 0.0                                  # a wall column
    vis = visible_from(grid, (4, 2))
    assert vis[:, :6].all() and not vis[:, 6:].any()


@pytest.mark.parametrize("shape", [(32, 32), (24, 40), (13, 29)])
def test_planner_runs_on_other_grid_sizes(shape):
    torch.manual_seed(0)
    planner = HiDePlanner(PlannerConfig())  # "built for 6×6 mazes": nothing in it depends on the size
    h, w = shape
    rng = np.random.default_rng(0)
    grid = torch.from_numpy((rng.random((3, h, w)) > 0.2).astype(np.float32))
    goal = torch.from_numpy(rng.integers(0, [h, w], size=(3, 2)))
    pos = torch.from_numpy(rng.uniform(0, [h, w], size=(3, 2))).float()
    q = planner.q_map(grid, goal, pos)
    assert q.shape == (3, h, w) and (q <= 0).all() and (q >= -40).all()
    sel = planner.select(grid, goal, pos)
    assert ((sel >= 0) & (sel < torch.tensor([h, w]))).all()


def test_explore_is_seeded_and_stays_in_reach():
    planner = HiDePlanner(PlannerConfig(window="fixed5"))
    grid = torch.from_numpy(occupancy_from_rows(MAZE, 4))[None].expand(64, -1, -1).contiguous()
    goal = torch.tensor([[17, 17]]).expand(64, 2)
    pos = torch.tensor([[5.5, 5.5]]).expand(64, 2)
    a = planner.explore(grid, goal, pos, np.random.default_rng(5), random_prob=0.5)
    b = planner.explore(grid, goal, pos, np.random.default_rng(5), random_prob=0.5)
    assert torch.equal(a, b)
    assert ((a >= 0) & (a < 24)).all()
    assert len({tuple(x) for x in a.tolist()}) > 3
    randoms = planner.explore(grid, goal, pos, np.random.default_rng(1), random_prob=1.0)
    assert ((randoms - 5).abs() <= 2).all()  # uniform draws stay inside the 5×5 window
    assert (grid[0][randoms[:, 0], randoms[:, 1]] == 1).all()


# ---- learner -----------------------------------------------------------------------------------------


def _random_batch(occ: np.ndarray, n: int, rng: np.random.Generator) -> PlannerReplay:
    free = np.argwhere(occ > 0.5)
    buf = PlannerReplay(4 * n)
    gid = buf.add_grid(occ)
    for _ in range(n):
        g = free[rng.integers(len(free))]
        p = free[rng.integers(len(free))] + rng.random(2)
        a = np.clip(np.floor(p + rng.normal(0, 2, 2)), 0, np.array(occ.shape) - 1).astype(int)
        nxt = a + 0.5
        buf.add(gid, g, p, a, -1.0, nxt, False, achieved_disp=nxt - p)
    return buf


@pytest.mark.parametrize("window_loss", ["bellman", "likelihood", "both"])
def test_window_network_learns_from_the_loss(window_loss):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    occ = occupancy_from_rows(MAZE, 4)
    buf = _random_batch(occ, 300, rng)
    planner = HiDePlanner(PlannerConfig())
    learner = PlannerLearner(planner, PlannerLearnerConfig(batch_size=64, window_loss=window_loss))
    before = {k: v.clone() for k, v in planner.state_dict().items()}
    target_before = {k: v.clone() for k, v in learner.target.state_dict().items()}
    metrics = learner.update(buf.sample(64, rng))
    assert all(np.isfinite(v) for v in metrics.values())
    win_grads = [p.grad for p in planner.attention.parameters()]
    assert all(g is not None for g in win_grads) and sum(float(g.abs().sum()) for g in win_grads) > 0
    assert planner.mvprop.conv_p.weight.grad.abs().sum() > 0
    changed = [k for k, v in planner.state_dict().items() if not torch.equal(v, before[k])]
    assert any(k.startswith("attention.") for k in changed) and any(k.startswith("mvprop.") for k in changed)
    assert any(not torch.equal(v, target_before[k]) for k, v in learner.target.state_dict().items())
    if window_loss != "bellman":
        assert "nll" in metrics


def test_frozen_window_keeps_its_weights_while_the_rest_learns():
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    occ = occupancy_from_rows(MAZE, 4)
    buf = _random_batch(occ, 300, rng)
    planner = HiDePlanner(PlannerConfig())
    learner = PlannerLearner(planner, PlannerLearnerConfig(batch_size=64, window_loss="frozen"))
    before = {k: v.clone() for k, v in planner.state_dict().items()}
    for _ in range(3):
        metrics = learner.update(buf.sample(64, rng))
    assert "nll" not in metrics and all(p.grad is None for p in planner.attention.parameters())
    changed = {k for k, v in planner.state_dict().items() if not torch.equal(v, before[k])}
    assert any(k.startswith("mvprop.") for k in changed) and not any(k.startswith("attention.") for k in changed)
    # the target's window stays too, up to the rounding of the Polyak average of two equal tensors
    assert all(torch.allclose(v, before[k], rtol=1e-6, atol=1e-7)
               for k, v in learner.target.state_dict().items() if k.startswith("attention."))
    with pytest.raises(ValueError, match="bellman, likelihood, both or frozen"):
        PlannerLearnerConfig(window_loss="fixed")


def test_bellman_alone_reaches_sigma():
    """The soft mask carries the Bellman error into Σ (the reference's binarised mask does not)."""
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    occ = occupancy_from_rows(MAZE, 4)
    batch = _random_batch(occ, 200, rng).sample(200, rng)
    planner = HiDePlanner(PlannerConfig())
    learner = PlannerLearner(planner, PlannerLearnerConfig(window_loss="bellman"))
    learner.update(batch)
    assert float(planner.attention.head.weight.grad.abs().sum()) > 0
    learner_l = PlannerLearner(HiDePlanner(PlannerConfig()), PlannerLearnerConfig(window_loss="likelihood"))
    with pytest.raises(KeyError, match="achieved_disp"):
        learner_l.update({k: v for k, v in batch.items() if k != "achieved_disp"})


def test_plain_grid_batches_and_shared_grid_table_give_the_same_update():
    torch.manual_seed(0)
    rng = np.random.default_rng(2)
    occ = occupancy_from_rows(MAZE, 4)
    batch = _random_batch(occ, 100, rng).sample(100, rng)
    plain = {k: v for k, v in batch.items() if k not in ("grids", "grid_id")}
    plain["grid"] = batch["grids"][batch["grid_id"]]
    results = []
    for b in (batch, plain):
        torch.manual_seed(3)
        learner = PlannerLearner(HiDePlanner(PlannerConfig()))
        results.append(learner.update(b))
    assert results[0]["loss"] == pytest.approx(results[1]["loss"], rel=1e-5)


def test_checkpoint_round_trip_through_safetensors(tmp_path):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    occ = occupancy_from_rows(MAZE, 4)
    buf = _random_batch(occ, 200, rng)
    learner = PlannerLearner(HiDePlanner(PlannerConfig()), PlannerLearnerConfig(window_loss="both"))
    for _ in range(3):
        learner.update(buf.sample(64, rng))
    save_file(learner.checkpoint_tensors(), tmp_path / "learner.safetensors")
    save_file(buf.state_tensors(), tmp_path / "replay.safetensors")

    torch.manual_seed(99)
    restored = PlannerLearner(HiDePlanner(PlannerConfig()), PlannerLearnerConfig(window_loss="both"))
    restored.load_checkpoint_tensors(load_file(tmp_path / "learner.safetensors"))
    buf2 = PlannerReplay(buf.capacity)
    buf2.load_state_tensors(load_file(tmp_path / "replay.safetensors"))
    assert restored.updates == 3 and len(buf2) == len(buf)
    b1, b2 = buf.sample(64, np.random.default_rng(7)), buf2.sample(64, np.random.default_rng(7))
    assert all(torch.equal(b1[k], b2[k], ) if not torch.is_floating_point(b1[k]) else
               torch.allclose(b1[k], b2[k], equal_nan=True) for k in b1)
    m1, m2 = learner.update(b1), restored.update(b2)
    assert m1["loss"] == pytest.approx(m2["loss"], rel=1e-6)
    for (k, v), (_, w) in zip(learner.planner.state_dict().items(), restored.planner.state_dict().items(),
                              strict=True):
        assert torch.allclose(v, w, atol=1e-7), k
    with pytest.raises(RuntimeError):
        restored.load_checkpoint_tensors({"online.bogus": torch.zeros(1)})


def test_replay_rejects_mixed_shapes_and_dedups_grids():
    buf = PlannerReplay(10)
    a = buf.add_grid(np.ones((4, 4)))
    assert buf.add_grid(np.ones((4, 4))) == a
    with pytest.raises(ValueError, match="differs"):
        buf.add_grid(np.ones((5, 4)))
    with pytest.raises(ValueError, match="empty"):
        PlannerReplay(3).sample(1, np.random.default_rng(0))


def test_tiny_dqn_learns_the_path_direction():
    """Grid world: subgoal = a pixel in the 3×3 window, a perfect controller moves there (walls block;
    the stored action is the hindsight action, i.e. the pixel actually reached).

    After a few hundred updates the greedy subgoal from every free pixel moves one step closer to
    the goal, and Q is closer to the true Q* than at initialisation.
    """
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    rows = ["#######", "#S....#", "#####.#", "#.....#", "#.#####", "#....G#", "#######"]
    occ = occupancy_from_rows(rows, 1)
    goal = np.array([5, 5])
    d = bfs8(occ, goal)
    free = np.argwhere(occ > 0.5)
    gamma, hz = 0.98, 20
    # the grid-world controller moves diagonally past corners, which a line of sight would forbid
    planner = HiDePlanner(PlannerConfig(window="fixed3", horizon=hz, pixels_per_cell=1, cell_size=1.0,
                                        line_of_sight=False))
    learner = PlannerLearner(planner, PlannerLearnerConfig(lr=0.05, gamma=gamma, tau=0.2))
    buf = PlannerReplay(5000)
    gid = buf.add_grid(occ)
    for _ in range(3000):
        s = free[rng.integers(len(free))]
        a = np.clip(s + rng.integers(-1, 2, size=2), 0, 6)
        nxt = a if occ[tuple(a)] > 0.5 else s
        reached = (nxt == goal).all()
        buf.add(gid, goal, s + 0.5, nxt, 0.0 if reached else -1.0, nxt + 0.5, reached)

    def q_error() -> float:
        grid = torch.from_numpy(occ)[None].expand(len(free), -1, -1)
        g = torch.from_numpy(goal)[None].expand(len(free), 2)
        q = planner.q_map(grid, g, torch.from_numpy(free + 0.5).float()).detach().numpy()
        errs = []
        for i, s in enumerate(free):
            if (s == goal).all():
                continue
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    a = s + (dr, dc)
                    if occ[tuple(a)] > 0.5:
                        q_true = -(1 - gamma ** d[tuple(a)]) / (1 - gamma)
                        errs.append((q[i, a[0], a[1]] - q_true) ** 2)
        return float(np.mean(errs))

    err0 = q_error()
    for _ in range(300):
        learner.update(buf.sample(256, rng))
    err1 = q_error()
    assert err1 < 0.25 * err0
    grid = torch.from_numpy(occ)[None].expand(len(free), -1, -1)
    sel = planner.select(grid, torch.from_numpy(goal)[None].expand(len(free), 2),
                         torch.from_numpy(free + 0.5).float()).numpy()
    progress = [d[tuple(a)] < d[tuple(s)] or (s == goal).all() for s, a in zip(free, sel, strict=True)]
    assert all(progress)


def test_plot_plan_writes_a_picture(tmp_path):
    from hide.planners.plots import plot_plan

    planner = _hand_set(HiDePlanner(PlannerConfig()))
    occ = occupancy_from_rows(MAZE, 4)
    fr = GridFrame(occ.shape[0], occ.shape[1], 1.0)
    pos, goal = np.array([-6.0, 6.0]), np.array([6.0, -6.0])
    res = planner.plan(occ, fr, pos, goal)
    chain = [np.array(res.pixel) + 0.5]
    out = plot_plan(occ, res, tmp_path / "plan.png", fr.world_to_pixel(pos), fr.world_to_pixel(goal), chain)
    assert out.exists() and out.stat().st_size > 5000


def test_plan_escapes_when_the_window_offers_only_the_agents_own_pixel():
    """Pressed into a corner of clearance-grown obstacles (table layout 7 at table scale), the bundled ball
    planner's window sees nothing but the cube's own pixel (line of sight hides the rest), so it used to
    send the cube to where it already was, every step; plan() then steps to the best free neighbour. (``@2``: the
    weights that did this; bare ``planner/ball`` is ``@6`` since its stable alias moved on validation.)"""
    from hide.agents.arm.table import load_random_set
    from hide.agents.grid import grow_obstacles, occupancy
    from hide.registry import Registry
    from hide.store import default_root

    layout = load_random_set("simple")[7]
    planner = Registry(default_root()).load_layer("planner/ball@2")  # the line-of-sight-masked weights
    frame = GridFrame.for_layout(layout, 4.0, 4)
    grid = grow_obstacles(occupancy(layout, 4), 2.0)   # the arm adapter's 2.5 cm clearance, at 1 m pixels
    goal = np.array([-0.05, -0.1]) * 80
    stuck = planner.plan(grid, frame, np.array([-0.094, 0.119]) * 80, goal)
    own = tuple(frame.pixel_index(np.array([-0.094, 0.119]) * 80))
    assert stuck.escaped and stuck.pixel != own
    assert max(abs(stuck.pixel[0] - own[0]), abs(stuck.pixel[1] - own[1])) == 1
    assert grid[stuck.pixel] > 0.5 and stuck.value_map[stuck.pixel] > stuck.value_map[own]
    free = planner.plan(grid, frame, np.array([0.0, 0.15]) * 80, goal)  # open table: the window decides
    assert not free.escaped and max(abs(free.relative)) > 2.0
