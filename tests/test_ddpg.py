"""Goal-conditioned DDPG: configs, bounded Q, acting, exploration, checkpoints, and a real learning run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from hide.controllers import Controller, ControllerConfig, DDPGConfig, DDPGLearner, ReplayBuffer, q_offset
from hide.interface import InterfaceSpec

BALL = dict(obs_dim=4, action_dim=2, body="ball", control_period=0.02,
            observation=(("rot", 1), ("vx", 1), ("vy", 1), ("omega", 1)))


def _fields(obs_dim: int, action_dim: int) -> dict:
    return {"obs": (obs_dim,), "goal": (2,), "action": (action_dim,), "reward": (),
            "next_obs": (obs_dim,), "next_goal": (2,), "done": ()}


def _random_buffer(obs_dim: int, action_dim: int, n: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(_fields(obs_dim, action_dim), capacity=n)
    done = (rng.random(n) < 0.1).astype(np.float32)
    buf.add_batch(obs=rng.normal(size=(n, obs_dim)), goal=rng.uniform(-3, 3, (n, 2)),
                  action=rng.uniform(-1, 1, (n, action_dim)), reward=done - 1.0,
                  next_obs=rng.normal(size=(n, obs_dim)), next_goal=rng.uniform(-3, 3, (n, 2)), done=done)
    return buf


# ------------------------------------------------------------------------------ configs / interface
def test_controller_config_json_round_trip_and_validation() -> None:
    cfg = ControllerConfig(**BALL, normalize=True, goal_bounds=((-8, 8), (-6, 6)))
    again = ControllerConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg
    assert ControllerConfig(obs_dim=3, action_dim=1).observation == (("obs", 3),)
    with pytest.raises(ValueError, match="sum to 3, not obs_dim=4"):
        ControllerConfig(obs_dim=4, action_dim=2, observation=(("a", 1), ("b", 2)))
    with pytest.raises(ValueError, match="action_low"):
        ControllerConfig(obs_dim=4, action_dim=2, action_low=1.0, action_high=-1.0)
    with pytest.raises(ValueError, match="unknown keys \\['bogus'\\]"):
        ControllerConfig.from_dict({**cfg.to_dict(), "bogus": 1})
    with pytest.raises(ValueError, match="tau"):
        DDPGConfig(tau=0.0)
    assert DDPGConfig.from_dict(json.loads(json.dumps(DDPGConfig().to_dict()))) == DDPGConfig()


def test_interface_spec() -> None:
    ctrl = Controller(ControllerConfig(**BALL, horizon=40, goal_threshold=0.5))
    spec = ctrl.interface()
    assert ctrl.LAYER_TYPE == "hide.controller.ddpg"
    assert spec.kind == "controller" and spec.body == "ball"
    assert spec.subgoal.dims == ("x", "y") and spec.subgoal.frame == "relative" and spec.subgoal.units == "m"
    assert spec.subgoal.threshold == 0.5 and spec.subgoal.bounds == ((-10.0, 10.0), (-10.0, 10.0))
    assert [(f.name, f.size) for f in spec.observation] == list(BALL["observation"])
    assert spec.observation_dim == 4 and spec.action.dim == 2 and spec.action.low == -1.0
    assert spec.control_period == 0.02 and spec.horizon == 40
    assert InterfaceSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec


# ------------------------------------------------------------------------------ Q
def test_q_offset_gives_optimistic_initial_value() -> None:
    for h in (10, 40, 100):
        assert -h / (1 + math.exp(-q_offset(h))) == pytest.approx(-0.067, rel=1e-9)
    assert q_offset(40) == pytest.approx(-6.3903, abs=1e-3)  # the reference: −6.39


def test_initial_q_is_optimistic_and_q_bounded() -> None:
    ctrl = Controller(ControllerConfig(obs_dim=27, action_dim=8, horizon=40), seed=1)
    learner = DDPGLearner(ctrl)
    rng = np.random.default_rng(0)
    obs, goal = rng.normal(size=(512, 27)), rng.uniform(-10, 10, (512, 2))
    q0 = learner.q_value(obs, goal)
    # output layer U(±3e-3) → pre-sigmoid z ≈ 0 → Q ≈ −0.067 on any input
    assert q0.shape == (512,) and np.all(np.abs(q0 + 0.067) < 0.01)
    q_a = learner.q_value(obs, goal, rng.uniform(-1, 1, (512, 8)))
    assert np.all(np.abs(q_a + 0.067) < 0.01)
    # make the critic extreme: Q must still stay inside [−H, 0]
    with torch.no_grad():
        for p in learner.target_critic.parameters():
            p.mul_(300.0)
    q = learner.q_value(obs * 10, goal)
    assert np.all(q <= 0.0) and np.all(q >= -40.0) and q.min() < -39.0 and q.max() > -1.0


def test_target_formula_and_clipping() -> None:
    ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2, horizon=10), seed=0)
    learner = DDPGLearner(ctrl, DDPGConfig(gamma=0.9))
    n = 64
    g = torch.Generator().manual_seed(0)
    batch = {"obs": torch.randn(n, 4, generator=g), "goal": torch.randn(n, 2, generator=g),
             "action": torch.rand(n, 2, generator=g) * 2 - 1, "next_obs": torch.randn(n, 4, generator=g),
             "next_goal": torch.randn(n, 2, generator=g),
             "reward": torch.full((n,), -1.0), "done": (torch.arange(n) % 2).float()}
    q_next = torch.as_tensor(learner.q_value(batch["next_obs"].numpy(), batch["next_goal"].numpy()))
    expected = (batch["reward"] + 0.9 * (1 - batch["done"]) * q_next).clamp(-10, 0)
    out = learner.update(batch)
    assert out["target_mean"] == pytest.approx(float(expected.mean()), abs=1e-6)
    # rewards far below −H: the target is clipped to −H
    out = learner.update({**batch, "reward": torch.full((n,), -1000.0)})
    assert out["target_mean"] == pytest.approx(-10.0)
    out = learner.update({**batch, "reward": torch.zeros(n), "done": torch.ones(n)})
    assert out["target_mean"] == 0.0


# ------------------------------------------------------------------------------ acting
@pytest.mark.parametrize("normalize", [False, True])
def test_act_matches_forward_single_and_batched(normalize: bool) -> None:
    cfg = ControllerConfig(obs_dim=27, action_dim=8, action_low=-0.4, action_high=0.4, normalize=normalize)
    ctrl = Controller(cfg, seed=3)
    rng = np.random.default_rng(1)
    learner = DDPGLearner(ctrl, DDPGConfig(batch_size=128, warmup=0))
    learner.updates(_random_buffer(27, 8, 500), 5, rng)   # moves weights (and normaliser stats) in place
    if normalize:
        assert float(ctrl.norm_count) == 5 * 128
    obs, goal = rng.normal(size=(16, 27)), rng.uniform(-5, 5, (16, 2))
    with torch.no_grad():
        ref = ctrl(torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(goal, dtype=torch.float32)).numpy()
    batched = ctrl.act(obs, goal)
    assert batched.shape == (16, 8) and batched.dtype == np.float32
    np.testing.assert_allclose(batched, ref, atol=1e-5)
    single = ctrl.act(obs[3], goal[3])
    assert single.shape == (8,)
    np.testing.assert_allclose(single, ref[3], atol=1e-5)
    assert np.all(np.abs(batched) <= 0.4)
    # weights replaced through load_state_dict: act follows
    fresh = Controller(cfg, seed=99)
    fresh.act(obs, goal)
    fresh.load_state_dict(ctrl.state_dict())
    np.testing.assert_allclose(fresh.act(obs, goal), ref, atol=1e-5)


def test_goal_only_controller() -> None:
    ctrl = Controller(ControllerConfig(obs_dim=0, action_dim=2), seed=0)
    goal = np.array([[1.0, -2.0], [0.5, 0.5]])
    with torch.no_grad():
        ref = ctrl(torch.zeros(2, 0), torch.as_tensor(goal, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(ctrl.act(None, goal), ref, atol=1e-6)
    assert ctrl.act(None, goal[0]).shape == (2,)


def test_state_dict_is_float32_and_strict() -> None:
    cfg = ControllerConfig(**BALL, normalize=True)
    ctrl = Controller(cfg, seed=0)
    sd = ctrl.state_dict()
    assert all(v.dtype == torch.float32 for v in sd.values()) and "norm_mean" in sd
    with pytest.raises(RuntimeError, match="norm_mean"):
        Controller(ControllerConfig(**BALL)).load_state_dict(sd, strict=True)


def test_explore_statistics_bounds_and_determinism() -> None:
    learner = DDPGLearner(Controller(ControllerConfig(obs_dim=1, action_dim=2)))
    greedy = np.zeros((40000, 2))
    noisy = learner.explore(greedy, np.random.default_rng(0))
    assert noisy.shape == greedy.shape and np.all(np.abs(noisy) <= 1.0)
    # uniform rows have |a| spread over [−1, 1]; Gaussian rows (σ = 0.1) almost never leave ±0.5
    far = np.any(np.abs(noisy) > 0.5, axis=1).mean()
    assert 0.2 * 0.5 < far < 0.2 * 0.8                       # P(uniform row has a coordinate > .5) = 0.75
    # the two branches alone: σ = noise · half-range; uniform over the bounds (variance range²/12)
    gauss_only = DDPGLearner(Controller(ControllerConfig(obs_dim=1, action_dim=2, action_low=-0.4,
                                                         action_high=0.4)), DDPGConfig(random_action_prob=0))
    assert gauss_only.explore(greedy, np.random.default_rng(0)).std() == pytest.approx(0.04, rel=0.03)
    uniform_only = DDPGLearner(learner.controller, DDPGConfig(random_action_prob=1))
    u = uniform_only.explore(greedy, np.random.default_rng(0))
    assert u.var() == pytest.approx(1 / 3, rel=0.03) and abs(u.mean()) < 0.02
    np.testing.assert_array_equal(noisy, learner.explore(greedy, np.random.default_rng(0)))
    edge = learner.explore(np.ones(2), np.random.default_rng(1))
    assert edge.shape == (2,) and np.all(edge <= 1.0)


# ------------------------------------------------------------------------------ training mechanics
@pytest.mark.parametrize("kwargs", [
    dict(obs_dim=27, action_dim=8),
    dict(obs_dim=4, action_dim=2, action_low=-0.4, action_high=0.4, normalize=True),
    dict(obs_dim=0, action_dim=2, action_low=0.0, action_high=2.0, hidden=(32, 16)),
])
def test_manual_backend_matches_autograd(kwargs: dict) -> None:
    cfg = ControllerConfig(**kwargs)
    learners = {backend: DDPGLearner(Controller(cfg, seed=0),
                                     DDPGConfig(batch_size=256, warmup=0, backend=backend, seed=1,
                                                critic_hidden=(48, 40, 24) if cfg.obs_dim == 0 else None))
                for backend in ("manual", "autograd")}
    buf = _random_buffer(cfg.obs_dim, cfg.action_dim, 1000)
    metrics = {b: lrn.updates(buf, 4, np.random.default_rng(7)) for b, lrn in learners.items()}
    for k, v in metrics["manual"].items():
        assert v == pytest.approx(metrics["autograd"][k], rel=1e-5, abs=1e-6), k
    sm, sa = learners["manual"].checkpoint_tensors(), learners["autograd"].checkpoint_tensors()
    assert sm.keys() == sa.keys()
    for k in sm:
        torch.testing.assert_close(sm[k], sa[k], rtol=1e-4, atol=1e-6, msg=k)
    # and the weights really moved (the comparison is not between two untouched networks)
    assert not torch.equal(sm["actor/net.layers.0.weight"], Controller(cfg, seed=0).net.layers[0].weight)


def test_warmup_only_polyak() -> None:
    ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2), seed=0)
    learner = DDPGLearner(ctrl, DDPGConfig(warmup=250, tau=0.5))
    before = [p.detach().clone() for p in ctrl.parameters()]
    tgt_before = [p.detach().clone() for p in learner.target_actor.parameters()]
    out = learner.updates(_random_buffer(4, 2, 100), 3, np.random.default_rng(0))
    assert out["updates"] == 0 and learner.num_updates == 0
    assert all(torch.equal(a, b) for a, b in zip(before, ctrl.parameters(), strict=True))
    moved = [p for p in learner.target_actor.parameters()]
    # three Polyak steps with τ = 0.5: θ' = θ + (θ'₀ − θ)/8
    for t0, t1, p in zip(tgt_before, moved, ctrl.parameters(), strict=True):
        torch.testing.assert_close(t1, p + (t0 - p) / 8)


def test_copy_targets() -> None:
    ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2), seed=0)
    learner = DDPGLearner(ctrl, DDPGConfig(target_init="copy"))
    assert all(torch.equal(a, b) for a, b in zip(ctrl.parameters(), learner.target_actor.parameters(),
                                                   strict=True))
    indep = DDPGLearner(ctrl, DDPGConfig(target_init="independent"))
    assert not torch.equal(ctrl.net.layers[0].weight, indep.target_actor.net.layers[0].weight)


@pytest.mark.parametrize("normalize", [False, True])
def test_checkpoint_round_trip_gives_identical_updates(tmp_path, normalize: bool) -> None:
    cfg = ControllerConfig(obs_dim=27, action_dim=8, normalize=normalize)
    buf = _random_buffer(27, 8, 2000)
    a = DDPGLearner(Controller(cfg, seed=0), DDPGConfig(batch_size=256, warmup=0, seed=0))
    a.updates(buf, 7, np.random.default_rng(0))
    path = tmp_path / "learner.safetensors"
    save_file(a.checkpoint_tensors(), str(path))
    b = DDPGLearner(Controller(cfg, seed=5), DDPGConfig(batch_size=256, warmup=0, seed=5))
    b.load_checkpoint_tensors(load_file(str(path)))
    assert b.num_updates == 7
    ra, rb = np.random.default_rng(42), np.random.default_rng(42)
    ma, mb = a.updates(buf, 5, ra), b.updates(buf, 5, rb)
    assert ma == mb
    ta, tb = a.checkpoint_tensors(), b.checkpoint_tensors()
    assert ta.keys() == tb.keys()
    assert all(torch.equal(ta[k], tb[k]) for k in ta), [k for k in ta if not torch.equal(ta[k], tb[k])]
    assert any(k.startswith("optim_critic/") and k.endswith("exp_avg_sq") for k in ta)
    obs = np.random.default_rng(0).normal(size=(4, 27))
    np.testing.assert_array_equal(a.controller.act(obs, np.ones((4, 2))), b.controller.act(obs, np.ones((4, 2))))


def test_checkpoint_strict_keys() -> None:
    learner = DDPGLearner(Controller(ControllerConfig(obs_dim=4, action_dim=2)), DDPGConfig(warmup=0))
    learner.updates(_random_buffer(4, 2, 300), 1, np.random.default_rng(0))
    state = learner.checkpoint_tensors()
    with pytest.raises(KeyError, match="critic/net.layers.0.weight"):
        learner.load_checkpoint_tensors({k: v for k, v in state.items() if k != "critic/net.layers.0.weight"})
    with pytest.raises(KeyError, match="unexpected keys \\['junk'\\]"):
        learner.load_checkpoint_tensors({**state, "junk": torch.zeros(1)})
    other = DDPGLearner(Controller(ControllerConfig(obs_dim=5, action_dim=2)))
    with pytest.raises(ValueError, match="shape"):
        other.load_checkpoint_tensors(state)
    fresh = DDPGLearner(Controller(ControllerConfig(obs_dim=4, action_dim=2)))
    fresh.load_checkpoint_tensors(DDPGLearner(Controller(ControllerConfig(obs_dim=4, action_dim=2)))
                                  .checkpoint_tensors())   # no optimiser state yet: still loads
    assert fresh.num_updates == 0


def test_batch_missing_keys() -> None:
    learner = DDPGLearner(Controller(ControllerConfig(obs_dim=4, action_dim=2)))
    with pytest.raises(KeyError, match="next_goal"):
        learner.update({"obs": torch.zeros(2, 4), "goal": torch.zeros(2, 2), "action": torch.zeros(2, 2),
                        "reward": torch.zeros(2), "next_obs": torch.zeros(2, 4), "done": torch.zeros(2)})


# ------------------------------------------------------------------------------ learning
H_TOY, THR, STEP = 20, 0.1, 0.1


def _toy_episode(policy, goal: np.ndarray):
    """2-D integrator p' = clip(p + 0.1·a); obs = the previous action (a 'velocity'); goal relative."""
    p, prev, traj = np.zeros(2), np.zeros(2), []
    for _ in range(H_TOY):
        a = policy(prev, goal - p)
        p2 = np.clip(p + STEP * a, -2.0, 2.0)
        traj.append((prev.copy(), p.copy(), np.asarray(a, dtype=np.float64), p2.copy()))
        prev, p = traj[-1][2], p2
        if np.max(np.abs(goal - p)) <= THR:
            return True, traj
    return False, traj


def _toy_success(policy, n: int = 100, seed: int = 123) -> float:
    rng = np.random.default_rng(seed)
    return float(np.mean([_toy_episode(policy, rng.uniform(-1, 1, 2))[0] for _ in range(n)]))


@pytest.fixture
def one_thread():
    """Bit-stable results whatever the core count (thread count changes float reduction order)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("normalize", [False, True])
def test_learns_toy_reaching_with_hindsight(normalize: bool, one_thread) -> None:
    rng = np.random.default_rng(0)
    ctrl = Controller(ControllerConfig(obs_dim=2, action_dim=2, horizon=H_TOY, goal_threshold=THR,
                                       normalize=normalize), seed=0)
    learner = DDPGLearner(ctrl, DDPGConfig(batch_size=128, warmup=100, seed=0))
    buf = ReplayBuffer(_fields(2, 2), capacity=50_000)

    def store(o, p, a, o2, p2, goal):      # relative goals, re-based to each state (as HAC does)
        reached = float(np.max(np.abs(goal - p2)) <= THR)
        buf.add(obs=o, goal=goal - p, action=a, reward=reached - 1.0, next_obs=o2, next_goal=goal - p2,
                done=reached)

    for _ in range(40):
        goal = rng.uniform(-1, 1, 2)
        _, traj = _toy_episode(lambda o, g: learner.explore(ctrl.act(o, g), rng), goal)
        n = len(traj)
        for k, (o, p, a, p2) in enumerate(traj):
            o2 = traj[k + 1][0] if k + 1 < n else a
            store(o, p, a, o2, p2, goal)                              # the real goal
            store(o, p, a, o2, p2, traj[int(rng.integers(k, n))][3])  # hindsight: a future position
            store(o, p, a, o2, p2, traj[-1][3])                       # hindsight: the final position
        learner.updates(buf, 20, rng)
    assert learner.num_updates >= 700
    random_rng = np.random.default_rng(0)
    random_rate = _toy_success(lambda o, g: random_rng.uniform(-1, 1, 2))
    learned_rate = _toy_success(ctrl.act)
    print(f"toy reach success: learned {learned_rate:.2f}, random {random_rate:.2f}")
    assert random_rate < 0.15
    assert learned_rate >= 0.9, (learned_rate, random_rate)
    # the learned critic ranks a nearby goal as closer (less negative) than a far one
    near = learner.q_value(np.zeros(2), np.array([0.15, 0.0]))
    far = learner.q_value(np.zeros(2), np.array([1.0, -1.0]))
    assert near > far


def test_behaviour_cloning_term_pulls_the_actor_to_better_demonstrations(one_thread) -> None:
    """Demonstrated actions that end episodes (reward 0, done) are rated above the actor's by the
    critic, so the Q-filter lets the cloning term pull the actor to them — far faster than the critic's
    gradient alone (``bc_weight = 0``: the same demonstrations as plain data)."""
    demo_action = np.array([0.8, -0.6], dtype=np.float32)
    rows = _random_buffer(4, 2, 512, seed=1).arrays()
    demo_rows = {**rows, "action": np.repeat(demo_action[None], 512, axis=0),
                 "reward": np.zeros(512, np.float32), "done": np.ones(512, np.float32)}
    main_rows = {**rows, "reward": -np.ones(512, np.float32), "done": np.zeros(512, np.float32)}

    def distance_after_updates(bc_weight: float) -> float:
        torch.manual_seed(0)
        ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2))
        learner = DDPGLearner(ctrl, DDPGConfig(batch_size=64, demo_batch_size=64, bc_weight=bc_weight, warmup=0))
        main, demos = ReplayBuffer(_fields(4, 2), 512), ReplayBuffer(_fields(4, 2), 512)
        main.add_batch(**main_rows)
        demos.add_batch(**demo_rows)
        learner.updates(main, 30, np.random.default_rng(0), demos=demos)
        with torch.no_grad():
            pi = ctrl(torch.as_tensor(rows["obs"]), torch.as_tensor(rows["goal"]))
        return float((pi - torch.as_tensor(demo_action)).square().sum(-1).mean())

    cloned, plain = distance_after_updates(5.0), distance_after_updates(0.0)
    assert cloned < 0.25 * plain, (cloned, plain)


def test_unfiltered_cloning_imitates_demonstrations_the_critic_has_not_rated(one_thread) -> None:
    """An untrained (optimistic) critic rates unseen actions above demonstrated ones, so the Q-filter
    blocks cloning; ``q_filter=False`` clones regardless — what the arm uses while it only has demos."""
    demo_action = np.array([0.8, -0.6], dtype=np.float32)
    rows = _random_buffer(4, 2, 512, seed=1).arrays()
    demos = ReplayBuffer(_fields(4, 2), 512)
    demos.add_batch(**{**rows, "action": np.repeat(demo_action[None], 512, axis=0)})

    def distance(q_filter: bool) -> float:
        torch.manual_seed(0)
        ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2))
        learner = DDPGLearner(ctrl, DDPGConfig(batch_size=64, demo_batch_size=64, bc_weight=5.0, warmup=0))
        learner.updates(demos, 60, np.random.default_rng(0), demos=demos, q_filter=q_filter)
        with torch.no_grad():
            pi = ctrl(torch.as_tensor(rows["obs"]), torch.as_tensor(rows["goal"]))
        return float((pi - torch.as_tensor(demo_action)).square().sum(-1).mean())

    unfiltered, filtered = distance(False), distance(True)
    assert unfiltered < 0.1 and unfiltered < 0.5 * filtered, (unfiltered, filtered)


def test_expert_labels_are_cloned_on_every_row(one_thread) -> None:
    """``expert=``: every sampled row gets the expert's action for its own state and goal (DAgger-style
    labels), and the actor learns that state-dependent rule — no demonstration buffer involved."""
    rows = _random_buffer(4, 2, 512, seed=2).arrays()
    buffer = ReplayBuffer(_fields(4, 2), 512)
    buffer.add_batch(**rows)
    seen: list[int] = []

    def expert(obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        seen.append(obs.shape[0])
        return torch.tanh(torch.stack([obs[:, 0] - goal[:, 1], goal[:, 0]], dim=-1))

    def distance(bc_weight: float) -> float:
        torch.manual_seed(0)
        ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2))
        learner = DDPGLearner(ctrl, DDPGConfig(batch_size=64, bc_weight=bc_weight, warmup=0))
        learner.updates(buffer, 150, np.random.default_rng(0), expert=expert, q_filter=False)
        obs, goal = torch.as_tensor(rows["obs"]), torch.as_tensor(rows["goal"])
        with torch.no_grad():
            return float((ctrl(obs, goal) - expert(obs, goal)).square().sum(-1).mean())

    cloned, plain = distance(5.0), distance(0.0)
    assert seen[0] == 64 and len(seen) >= 300
    assert cloned < 0.1 and cloned < 0.2 * plain, (cloned, plain)
