"""Bodies: MJCF compiles, walls cover exactly the wall cells, reset noise, proprioception, stepping."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import, for the render tests after us

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hide.agents.bodies import BODY_NAMES, get_body, wall_rectangles  # noqa: E402
from hide.agents.maze import Layout, validate  # noqa: E402

COMPLEX = validate(Layout(("######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"), "complex"))
ODD = validate(Layout(("#######", "#S..#.#", "##.##.#", "#..#..#", "#.#G#.#", "#.....#", "#######"), "odd"))


def _compile(name: str, layout: Layout = COMPLEX):
    body = get_body(name)
    model = mujoco.MjModel.from_xml_string(body.model_xml(layout, 4.0))
    return body, model, mujoco.MjData(model)


@pytest.mark.parametrize("layout", [COMPLEX, ODD])
def test_wall_rectangles_cover_exactly_the_wall_cells(layout: Layout) -> None:
    covered: list[tuple[int, int]] = []
    for r0, c0, nr, nc in wall_rectangles(layout):
        covered += [(i, j) for i in range(r0, r0 + nr) for j in range(c0, c0 + nc)]
    walls = sorted(layout.find("#"))
    assert sorted(covered) == walls  # every wall cell once (sorted equality also rules out overlaps)
    assert len(wall_rectangles(layout)) < len(walls) / 2  # merging actually happened


@pytest.mark.parametrize("name", BODY_NAMES)
def test_wall_boxes_are_placed_on_wall_cells(name: str) -> None:
    _, model, data = _compile(name)
    mujoco.mj_forward(model, data)
    boxes = [i for i in range(model.ngeom) if model.geom(i).name.startswith("wall")]
    assert len(boxes) == len(wall_rectangles(COMPLEX))
    area = sum(4 * model.geom_size[i][0] * model.geom_size[i][1] for i in boxes)
    assert area == pytest.approx(16.0 * len(COMPLEX.find("#")))
    for i in boxes:
        assert model.geom_size[i][2] == pytest.approx(1.0)  # 2 m tall
        (cx, cy), (hx, hy) = model.geom_pos[i][:2], model.geom_size[i][:2]
        # every cell centre the box covers is a wall cell
        for x in np.arange(cx - hx + 2.0, cx + hx, 4.0):
            for y in np.arange(cy - hy + 2.0, cy + hy, 4.0):
                assert not COMPLEX.is_free(*COMPLEX.world_to_cell(x, y, 4.0)), (x, y)


@pytest.mark.parametrize("name", BODY_NAMES)
def test_spec_matches_model(name: str) -> None:
    body, model, data = _compile(name)
    spec = body.spec
    assert model.nu == spec.action_dim
    assert np.allclose(model.actuator_ctrlrange, [spec.action_low, spec.action_high])
    assert model.opt.timestep * spec.frame_skip == pytest.approx(spec.control_period)
    binding = body.bind(model, data)
    assert binding.observe().shape == (spec.obs_dim,)
    assert [f.name for f in spec.observation_fields()] == [n for n, _ in spec.observation]
    assert spec.action_spec().dim == spec.action_dim
    assert spec.to_dict()["obs_dim"] == spec.obs_dim


def test_paper_dimensions() -> None:
    ball, ant = get_body("ball").spec, get_body("ant").spec
    assert (ball.obs_dim, ball.action_dim, ball.control_period) == (4, 2, pytest.approx(0.1))
    assert (ant.obs_dim, ant.action_dim, ant.control_period) == (27, 8, pytest.approx(0.2))
    _, model, _ = _compile("ball")
    assert model.body("ball").mass[0] == pytest.approx(0.3)
    assert model.geom("ball").size[0] == pytest.approx(0.5)
    _, model, _ = _compile("ant")
    assert np.allclose(model.actuator_gear[:, 0], 16.0)
    assert np.allclose(model.dof_armature[6:], 1.0) and np.allclose(model.dof_damping[6:], 1.0)
    hips = [model.joint(f"hip_{k}").range for k in range(1, 5)]
    assert np.allclose(np.degrees(hips), [[-30, 30]] * 4)


@pytest.mark.parametrize("name", BODY_NAMES)
def test_reset_places_body_at_start_with_seeded_noise(name: str) -> None:
    body, model, data = _compile(name)
    start = COMPLEX.cell_center(*COMPLEX.start, 4.0)
    body.reset(model, data, np.random.default_rng(3), start)
    first = (data.qpos.copy(), data.qvel.copy())
    assert np.allclose(data.qpos[:2], start)
    body.reset(model, data, np.random.default_rng(3), start)
    assert np.array_equal(first[0], data.qpos) and np.array_equal(first[1], data.qvel)
    body.reset(model, data, np.random.default_rng(4), start)
    assert not np.array_equal(first[0], data.qpos)  # the noise really depends on the generator
    noise = data.qpos[2:] - model.qpos0[2:]
    assert np.all(np.abs(noise) <= 0.1 + 1e-9)
    if name in ("ant", "humanoid"):
        assert np.linalg.norm(data.qpos[3:7]) == pytest.approx(1.0)
        assert np.any(data.qvel != 0)
    else:
        assert np.all(data.qvel == 0)


@pytest.mark.parametrize("name", BODY_NAMES)
def test_bodies_step_and_move(name: str) -> None:
    body, model, data = _compile(name)
    start = COMPLEX.cell_center(*COMPLEX.start, 4.0)
    body.reset(model, data, np.random.default_rng(0), start)
    rng = np.random.default_rng(1)
    pairs = set()
    for _ in range(100):
        data.ctrl[:] = rng.uniform(-1, 1, model.nu)
        mujoco.mj_step(model, data, nstep=body.spec.frame_skip)
        pairs |= {(int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2]))
                  for c in data.contact[: data.ncon]}
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert sum(w.number for w in data.warning) == 0
    assert np.linalg.norm(data.qpos[:2] - start) > 0.01
    # Contacts are only body↔world (walls, floor) for the ball and the ant: limbs are filtered from touching
    # each other. The humanoid's limbs collide (a biped must not walk with its legs through each other).
    if name != "humanoid":
        assert all(0 in pair for pair in pairs)
    else:
        assert any(0 not in pair for pair in pairs)
    if name == "ant":
        assert 0.2 < data.qpos[2] < 1.2  # torso stays near the floor, neither sunk nor launched
        assert pairs  # the feet do touch the floor


def test_unknown_body_and_bad_integrator() -> None:
    with pytest.raises(ValueError, match="unknown body 'biped'"):
        get_body("biped")
    from hide.agents.bodies.ant import Ant

    with pytest.raises(ValueError, match="unknown MuJoCo integrator 'rk5'"):
        Ant(integrator="rk5")


def _state_obs(data) -> np.ndarray:
    return np.concatenate((data.qpos[2:15], data.qvel[0:14]))


def _signed(perm, v: np.ndarray) -> np.ndarray:
    index, sign = perm
    return np.asarray(sign) * v[list(index)]


def _symmetry_error(body, model, data, symmetry, q0: np.ndarray, v0: np.ndarray, actions: np.ndarray) -> float:
    """Largest gap between ``σ`` of the trajectory from (q0, v0) and the trajectory from ``σ(q0, v0)``
    under ``σ(actions)`` — in proprioception and in the xy displacement."""

    def rollout(q, v, acts):
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_forward(model, data)
        out = []
        for a in acts:
            data.ctrl[:] = a
            mujoco.mj_step(model, data, nstep=body.spec.frame_skip)
            out.append((data.qpos[0:2] - q[0:2], _state_obs(data)))
        return out

    reference = rollout(q0, v0, actions)
    o = _signed(symmetry.obs, np.concatenate((q0[2:15], v0[0:14])))
    q, v = q0.copy(), v0.copy()
    q[2:15], v[0:14] = o[:13], o[13:]
    mapped = rollout(q, v, [_signed(symmetry.action, a) for a in actions])
    return max(max(np.abs(_signed(symmetry.obs, r[1]) - m[1]).max(),
                   np.abs(_signed(symmetry.xy, r[0]) - m[0]).max()) for r, m in zip(reference, mapped, strict=True))


def test_ant_symmetries_commute_with_the_physics() -> None:
    """Each of the ant's 8 declared symmetries maps a real MuJoCo trajectory (moving, legs on the floor)
    onto the trajectory of the mapped state under the mapped actions, to rounding; a map with one sign
    wrong (the mirror without its hip sign flip) does not — so the check can fail."""
    from hide.agents.bodies.base import Symmetry
    from hide.agents.maze_env import arena_layout

    arena = arena_layout()
    body, model, data = _compile("ant", arena)
    centre = arena.cell_center(arena.n_rows // 2, arena.n_cols // 2, 4.0)
    body.reset(model, data, np.random.default_rng(0), centre)
    rng = np.random.default_rng(1)
    for _ in range(15):                      # a generic state: walking, tilted, feet in contact
        data.ctrl[:] = rng.uniform(-1, 1, model.nu)
        mujoco.mj_step(model, data, nstep=body.spec.frame_skip)
    assert data.ncon > 0
    q0, v0, actions = data.qpos.copy(), data.qvel.copy(), rng.uniform(-1, 1, (5, model.nu))

    group = body.symmetries()
    assert [s.name for s in group][0] == "identity" and len(group) == 8
    assert len({(s.obs, s.action, s.xy) for s in group}) == 8
    for symmetry in group:
        assert _symmetry_error(body, model, data, symmetry, q0, v0, actions) < 1e-9, symmetry.name

    mirror = next(s for s in group if s.name == "mirror")
    index, sign = mirror.obs
    wrong_sign = tuple(-x if 5 <= j < 13 and j % 2 == 1 else x for j, x in enumerate(sign))  # hips 5, 7, 9, 11
    wrong = Symmetry("mirror-without-hip-flip", (index, wrong_sign), mirror.action, mirror.xy)
    assert _symmetry_error(body, model, data, wrong, q0, v0, actions) > 1e-3


def test_symmetry_group_closure_and_validation() -> None:
    from hide.agents.bodies.base import Symmetry

    flip = np.array([[0.0, 1.0], [1.0, 0.0]])
    neg = -np.eye(2)
    group = Symmetry.group({"swap": (flip, flip, flip), "neg": (neg, neg, neg)})
    assert [s.name for s in group] == ["identity", "swap", "neg", "neg*swap"]
    assert get_body("ball").symmetries() == ()
    with pytest.raises(ValueError, match="signed permutation"):
        Symmetry.signed_permutation(np.array([[1.0, 1.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="signed permutation"):
        Symmetry.signed_permutation(np.array([[2.0, 0.0], [0.0, 1.0]]))
