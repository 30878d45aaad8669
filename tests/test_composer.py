"""The composer: semantic compatibility checks, explicit adapters, composed-agent manifests and loading."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_artifact_support import publish_layer, register_tiny, tiny_controller, tiny_planner

from hide.artifact import ArtifactError, load_artifact
from hide.composer import (
    Adapter,
    CompositionError,
    assemble,
    check_compatibility,
    compose,
    load_agent,
    propose_adapter,
)
from hide.registry import Registry

TABLE = {"bounds": ((-0.25, 0.25), (-0.25, 0.25)), "threshold": 0.005, "cell_size": 0.05, "body": "arm"}


@pytest.fixture(autouse=True)
def _tiny_types():
    register_tiny()


@pytest.fixture
def reg(tmp_path):
    return Registry(tmp_path / "models")


def _check(p_kw=None, c_kw=None, adapter=None):
    return check_compatibility(tiny_planner(**(p_kw or {})).interface(),
                               tiny_controller(**(c_kw or {})).interface(), adapter)


def _fields(mismatches):
    return [m.field for m in mismatches]


def test_fitting_pair_has_no_mismatch():
    assert _check() == []
    # Semantic, not equal: different bounds that overlap, a coarser planner threshold, another body.
    assert _check({"bounds": ((-12.0, 12.0), (-12.0, 12.0)), "threshold": 1.0},
                  {"bounds": ((-8.0, 8.0), (-8.0, 8.0)), "threshold": 0.5, "body": "ant"}) == []


@pytest.mark.parametrize(("p_kw", "c_kw", "field", "why"), [
    ({"frame": "absolute"}, {}, "subgoal.frame", "relative subgoal read as absolute"),
    ({}, {"dims": ("x", "z")}, "subgoal.dims", "components"),
    ({"units": "cm"}, {}, "subgoal.units", "wrong units"),
    ({"threshold": 0.1}, {"threshold": 0.5}, "subgoal.threshold", "finer than the 0.5 m"),
    ({}, {"bounds": ((20.0, 30.0), (-10.0, 10.0))}, "subgoal.bounds[x]", "no subgoal the planner can emit"),
])
def test_non_fitting_pairs_name_the_field(p_kw, c_kw, field, why):
    mismatches = _check(p_kw, c_kw)
    assert _fields(mismatches) == [field]
    assert why in mismatches[0].why
    m = mismatches[0]
    assert m.planner_value != m.controller_value or field.startswith("subgoal.bounds")


def test_scale_only_difference_proposes_an_explicit_adapter():
    p, c = tiny_planner().interface(), tiny_controller(**TABLE).interface()
    mismatches = check_compatibility(p, c)
    assert _fields(mismatches) == ["grid.cell_size"]
    assert "the derived adapter (--adapter auto) would insert scale=80" in mismatches[0].why
    adapter = propose_adapter(p, c)
    assert adapter == Adapter(80.0, (0.0, 0.0))
    assert check_compatibility(p, c, adapter) == []
    # The adapter maps worlds both ways: 1 table metre = 80 planner metres.
    assert np.allclose(adapter.to_planner([0.05, -0.1]), [4.0, -8.0])
    assert np.allclose(adapter.to_controller(adapter.to_planner([0.03, 0.2])), [0.03, 0.2])


def test_scale_from_bounds_when_no_cell_size_is_declared():
    p, c = tiny_planner().interface(), tiny_controller(**{**TABLE, "cell_size": None}).interface()
    assert _fields(check_compatibility(p, c)) == ["subgoal.scale"]
    adapter = propose_adapter(p, c)
    assert adapter is not None and adapter.scale == 40.0
    assert check_compatibility(p, c, adapter) == []


def test_no_adapter_for_non_scale_differences():
    p = tiny_planner(frame="absolute").interface()
    assert propose_adapter(p, tiny_controller(**TABLE).interface()) is None
    assert propose_adapter(tiny_planner().interface(), tiny_controller().interface()) is None


def test_adapter_still_checks_threshold():
    p, c = tiny_planner().interface(), tiny_controller(**{**TABLE, "threshold": 0.01}).interface()
    # 0.5 m at scale 80 is 6.25 mm on the table: finer than the 1 cm the controller reaches.
    assert _fields(check_compatibility(p, c, propose_adapter(p, c))) == ["subgoal.threshold"]


def test_bad_adapter_values():
    for scale in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ArtifactError, match="positive finite"):
            Adapter(scale)
    for reach in (-0.5, float("nan"), float("inf")):
        with pytest.raises(ArtifactError, match="reach"):
            Adapter(reach=reach)
    assert Adapter.from_dict(Adapter(80.0, clearance=0.025, reach=0.1).to_dict()) == Adapter(80.0, (0.0, 0.0),
                                                                                                0.025, 0.1)
    with pytest.raises(ArtifactError, match=r"\['rotation'\] are unknown"):
        Adapter.from_dict({"type": "scale_offset", "scale": 2.0, "rotation": 0.5})
    for margin in (-1, 1.5, True, 17, "1"):
        with pytest.raises(ArtifactError, match="margin"):
            Adapter(margin=margin)
    assert Adapter.from_dict({"type": "scale_offset", "scale": 80.0, "margin": 1.0}) == Adapter(80.0, margin=1)
    assert Adapter.from_dict(Adapter(80.0, margin=2).to_dict()).margin == 2 and not Adapter(margin=1).is_identity


def test_compose_with_a_margin_plans_on_the_padded_layout(reg):
    from hide.agents.maze import Layout

    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    result = compose(reg, "ball", "ant", margin=1)
    assert result.ok and any("1 free cell(s) around the layout" in n for n in result.notes)
    assert result.agent.manifest["config"]["adapter"]["margin"] == 1
    agent = load_agent(reg, "agent/ball-ant")
    layout = Layout(("#####", "#S.G#", "#####"))
    agent.reset(layout, 4.0)
    ppc = agent.planner.interface().grid.pixels_per_cell
    assert agent._grid.shape == (5 * ppc, 7 * ppc)        # one free ring of cells around the 3 x 5 layout
    assert agent._grid[0].all() and agent._grid[:, 0].all() and not agent._grid[ppc:2 * ppc, ppc:2 * ppc].any()
    assert agent._frame.half_extent == (14.0, 10.0)         # centred as before: world positions unchanged


def test_reach_shortens_far_subgoals_along_their_direction():
    from hide.hierarchy import shorten

    far = np.array([6.0, -8.0])                         # 10 m away
    assert np.allclose(shorten(far, 4.5), [2.7, -3.6])  # 4.5 m, same direction
    near = np.array([1.0, 2.0])
    assert shorten(near, 4.5) is near and shorten(far, 0.0) is far


# ------------------------------------------------------------------------------------ with a registry
def test_compose_saves_agent_referencing_layers_by_version_and_sha(reg):
    planner, controller = tiny_planner(), tiny_controller()
    p = publish_layer(reg, "ball", planner)
    c = publish_layer(reg, "ant", controller)
    result = compose(reg, "ball", "ant")
    assert result.ok and result.agent is not None and str(result.agent.ref) == "agent/ball-ant@1"
    m = json.loads((result.agent.path / "manifest.json").read_text())
    assert m["kind"] == "agent" and m["layer_type"] == "hide.agent.hierarchical"
    assert m["layers"]["planner"] == {"ref": "planner/ball@1", "kind": "planner", "name": "ball", "version": 1,
                                      "sha256": p.sha256, "layer_type": "test.tiny.planner"}
    assert m["layers"]["controller"]["sha256"] == c.sha256
    assert m["config"] == {"horizon": 40, "adapter": None}
    assert load_artifact(result.agent.path).tensors == {}, "agents hold no weights of their own"
    assert reg.verify("agent/ball-ant").version == 1

    agent = load_agent(reg, "agent/ball-ant")
    from hide.hierarchy import HierarchicalAgent

    assert isinstance(agent, HierarchicalAgent) and agent.horizon == 40 and agent.adapter is None
    x, obs = torch.randn(4, 2), torch.randn(4, 4)
    assert torch.equal(agent.planner(x), planner(x))
    assert torch.equal(agent.controller(obs, x), controller(obs, x))


def test_compose_records_the_adapter_only_when_asked(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "arm", tiny_controller(**TABLE))
    refused = compose(reg, "ball", "arm")
    assert not refused.ok and refused.agent is None and refused.proposed_adapter == Adapter(80.0)
    assert reg.list("agent") == []
    result = compose(reg, "ball", "arm", adapter="auto", name="ball-on-table")
    assert result.ok and str(result.agent.ref) == "agent/ball-on-table@1"
    assert result.agent.manifest["config"]["adapter"] == {"type": "scale_offset", "scale": 80.0,
                                                          "offset": [0.0, 0.0]}
    agent = load_agent(reg, "agent/ball-on-table")
    assert agent.adapter == Adapter(80.0) and agent.scale == 80.0


def test_compose_with_a_reach_records_it_and_the_agent_hands_shortened_subgoals(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    result = compose(reg, "ball", "ant", reach=4.5)       # same scale: a reach-only adapter
    assert result.ok and any("subgoals cut to 4.5 m" in n for n in result.notes)
    assert result.agent.manifest["config"]["adapter"] == {"type": "scale_offset", "scale": 1.0,
                                                          "offset": [0.0, 0.0], "reach": 4.5}
    agent = load_agent(reg, "agent/ball-ant")
    assert agent.adapter == Adapter(reach=4.5) and agent.reach == 4.5 and agent.scale == 1.0
    seen = []
    agent.controller.act = lambda obs, goal: seen.append(goal) or np.zeros(2, np.float32)
    agent.subgoal, agent._since_plan = np.array([9.0, 12.0]), 0  # a subgoal 15 m away, no replanning
    agent.act({"observation": np.zeros(4, np.float32), "achieved_goal": np.zeros(2),
               "desired_goal": np.array([20.0, 20.0])})
    assert np.allclose(seen[0], [2.7, 3.6])


def test_check_only_saves_nothing(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    result = compose(reg, "planner/ball@1", "controller/ant@latest", check_only=True)
    assert result.ok and result.agent is None and reg.list("agent") == []


def test_loading_an_agent_whose_layer_changed_is_refused(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    compose(reg, "ball", "ant")
    # Someone replaces planner/ball@1 in place (weights + a matching manifest): the agent must notice.
    layer_dir = reg.root / "planner/ball/1"
    other = tiny_planner(seed=42)
    from hide.layers import export_layer
    from hide.registry import Registry as _R

    scratch = _R(reg.root.parent / "scratch")
    replaced = scratch.publish("planner", "ball", *export_layer(other, name="ball"))
    for f in ("model.safetensors", "manifest.json"):
        (layer_dir / f).write_bytes((replaced.path / f).read_bytes())
    with pytest.raises(ArtifactError, match=r"composed with planner/ball@1 sha256 [0-9a-f]{64}, but the registry"):
        load_agent(reg, "agent/ball-ant")
    with pytest.raises(ArtifactError, match="recompose"):
        reg.verify("agent/ball-ant")


def test_assemble_in_memory_refuses_misfits(reg):
    publish_layer(reg, "ball", tiny_planner(threshold=0.1))
    publish_layer(reg, "ant", tiny_controller())
    with pytest.raises(CompositionError, match="subgoal.threshold") as info:
        assemble(reg, "ball", "ant")
    assert _fields(info.value.composition.mismatches) == ["subgoal.threshold"]
    assert reg.list("agent") == []


def test_real_planner_fits_real_controller(reg):
    from hide.controllers.ddpg import Controller, ControllerConfig
    from hide.planners.planner import HiDePlanner, PlannerConfig

    torch.manual_seed(0)
    publish_layer(reg, "ball", HiDePlanner(PlannerConfig()))
    publish_layer(reg, "ball", Controller(ControllerConfig(obs_dim=4, action_dim=2), seed=0))
    result = compose(reg, "ball", "ball")
    assert result.ok, result.mismatches
    agent = load_agent(reg, "agent/ball-ball")
    assert type(agent.planner).__name__ == "HiDePlanner" and type(agent.controller).__name__ == "Controller"
    # A relative planner on an absolute-goal controller does not fit, and the diff says why.
    publish_layer(reg, "abs", Controller(ControllerConfig(obs_dim=4, action_dim=2, goal_frame="absolute")))
    bad = compose(reg, "ball", "abs")
    assert _fields(bad.mismatches) == ["subgoal.frame"]


def test_agent_sha_identifies_the_composition_and_seals_the_manifest(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    publish_layer(reg, "arm", tiny_controller(**TABLE))
    a = compose(reg, "ball", "ant").agent
    b = compose(reg, "ball", "arm", adapter="auto").agent
    c = compose(reg, "ball", "ant", horizon=20, name="short").agent
    assert len({a.sha256, b.sha256, c.sha256}) == 3, "agents with different layers/adapter/H hash apart"
    # Editing the manifest's adapter after composing (weights file untouched, so its sha256 still matches)
    path = b.path / "manifest.json"
    m = json.loads(path.read_text())
    m["config"]["adapter"]["scale"] = 40.0
    path.write_text(json.dumps(m))
    with pytest.raises(ArtifactError, match="differ from the composition sealed"):
        reg.verify("agent/ball-arm")
    with pytest.raises(ArtifactError, match="differ from the composition sealed"):
        load_agent(reg, "agent/ball-arm")


# ------------------------------------------------------------------------------------ derived adapters
def _real(planner_kw=None, controller_kw=None):
    """Interfaces of real layers built from configs (the truth the composer reads)."""
    from hide.controllers.ddpg import Controller, ControllerConfig
    from hide.planners.planner import HiDePlanner, PlannerConfig

    p = HiDePlanner(PlannerConfig(**(planner_kw or {}))).interface()
    c = Controller(ControllerConfig(obs_dim=4, action_dim=2, **(controller_kw or {})), seed=0).interface()
    return p, c


HAC_BALL = {"body": "ball", "goal_bounds": ((-18.0, 18.0), (-18.0, 18.0)), "cell_size": 4.0, "footprint_radius": 0.5}
HAC_ANT = {**HAC_BALL, "body": "ant", "footprint_radius": 1.136, "reach": 4.6}
ARM = {"body": "arm", "goal_bounds": ((-0.08, 0.08), (-0.08, 0.08)), "goal_threshold": 0.00625, "cell_size": 0.05,
       "footprint_radius": 0.025, "free_margin": 0.125}


def _values(lines):
    return {d.field: d.value for d in lines}


def test_derived_adapter_for_the_arm_comes_from_the_interfaces():
    from hide.composer import derive_adapter

    p, c = _real({"learned": ("clearance", "reach")}, ARM)
    adapter, lines = derive_adapter(p, c)
    assert adapter == Adapter(80.0, (0.0, 0.0), clearance=0.025, reach=0.08, margin=1)
    assert [d.field for d in lines] == ["scale", "clearance", "reach", "margin"]
    why = {d.field: d.why for d in lines}
    assert "4 m cells" in why["scale"] and "0.05 m cells" in why["scale"]
    assert "footprint radius (0.025 m, 2 planner px)" in why["clearance"]  # learned facts count for the ball only
    assert "0.225 m per axis" in why["reach"] and "0.08 m (trained subgoal bounds)" in why["reach"]
    assert "2.5 cells" in why["margin"]
    assert check_compatibility(p, c, adapter) == []


@pytest.mark.parametrize(("planner_kw", "controller_kw", "want"), [
    ({"body": "ball", "learned": ("clearance", "reach")}, HAC_BALL, {"scale": 1.0, "clearance": 0.0, "reach": 0.0}),
    ({"body": "ball", "learned": ("clearance", "reach")}, HAC_ANT, {"clearance": 1.136, "reach": 4.6}),
    ({"body": "ant", "learned": ("reach",)}, HAC_ANT, {"clearance": 1.136, "reach": 0.0}),
    ({"body": "ant", "learned": ("reach",)}, HAC_BALL, {"clearance": 0.5, "reach": 0.0}),
    ({"body": "ant"}, HAC_ANT, {"clearance": 1.136, "reach": 4.6}),           # nothing learned: both adapters
    ({"body": "ball"}, {"body": "ball"}, {"clearance": 0.0, "reach": 10.0}),  # no footprint; ±10 box < planner's 18
])
def test_derivation_follows_footprint_reach_and_learned_facts(planner_kw, controller_kw, want):
    from hide.composer import derive_adapter

    adapter, lines = derive_adapter(*_real(planner_kw, controller_kw))
    got = _values(lines)
    assert {k: got[k] for k in want} == want
    assert got["margin"] == 0, "a walled maze has no free floor around it"
    assert (adapter is None) == all(got[k] == (1.0 if k == "scale" else 0) for k in got)


def test_learned_facts_and_new_fields_are_published_only_when_set():
    from hide.controllers.ddpg import ControllerConfig
    from hide.planners.planner import PlannerConfig

    p, c = _real()
    assert "learned" not in p.extra and not {"reach", "free_margin", "footprint_radius"} & set(c.extra), \
        "configs without the new fields (every manifest before them) declare the interface they always did"
    p, c = _real({"learned": ["reach", "clearance", "reach"]}, HAC_ANT)
    assert p.extra["learned"] == ["clearance", "reach"] and c.extra["reach"] == 4.6
    assert PlannerConfig.from_dict(PlannerConfig(learned=("reach",)).to_dict()).learned == ("reach",)
    with pytest.raises(ValueError, match=r"unknown facts \['walls'\]"):
        PlannerConfig(learned=("walls",))
    for bad in ({"reach": 0.0}, {"free_margin": -0.1}):
        with pytest.raises(ValueError):
            ControllerConfig(obs_dim=4, action_dim=2, **bad)


def _publish_real(reg, name, planner_kw=None, controller_kw=None):
    from hide.controllers.ddpg import Controller, ControllerConfig
    from hide.planners.planner import HiDePlanner, PlannerConfig

    torch.manual_seed(0)
    if planner_kw is not None:
        return publish_layer(reg, name, HiDePlanner(PlannerConfig(**planner_kw)))
    return publish_layer(reg, name, Controller(ControllerConfig(obs_dim=4, action_dim=2, **controller_kw), seed=0))


def test_compose_records_the_derivation_flags_override_and_strict_refuses(reg):
    _publish_real(reg, "ball", {"learned": ("clearance", "reach")})
    _publish_real(reg, "arm", controller_kw=ARM)
    result = compose(reg, "ball", "arm", adapter="auto")
    assert result.ok and result.adapter == Adapter(80.0, clearance=0.025, reach=0.08, margin=1)
    manifest = result.agent.manifest
    assert [d["source"] for d in manifest["derivation"]] == ["derived"] * 4
    assert manifest["config"]["adapter"] == result.adapter.to_dict()
    flagged = compose(reg, "ball", "arm", adapter="auto", reach=0.05, margin=0, name="flagged")
    assert flagged.adapter == Adapter(80.0, clearance=0.025, reach=0.05, margin=0)
    assert {d["field"]: d["source"] for d in flagged.agent.manifest["derivation"]} == {
        "scale": "derived", "clearance": "derived", "reach": "flag", "margin": "flag"}
    strict = compose(reg, "ball", "arm", strict=True, name="strict")
    assert not strict.ok and strict.agent is None
    assert _fields(strict.mismatches) == ["grid.cell_size", "adapter.clearance", "adapter.reach", "adapter.margin"]
    assert [e.name for e in reg.list("agent")] == ["ball-arm", "flagged"]
    with pytest.raises(ArtifactError, match="--strict refuses every adapter"):
        compose(reg, "ball", "arm", strict=True, reach=0.05)


def test_strict_accepts_a_pair_that_needs_nothing(reg):
    _publish_real(reg, "ball", {"learned": ("clearance", "reach")})
    _publish_real(reg, "ball", controller_kw=HAC_BALL)
    result = compose(reg, "ball", "ball", strict=True)
    assert result.ok and result.adapter is None and result.agent is not None


def test_the_ants_declared_footprint_matches_mujoco():
    """The ant's footprint radius (its clearance in every composition) is its settled standing extent."""
    import mujoco

    from hide.agents.bodies.ant import FOOTPRINT_RADIUS
    from hide.agents.maze_env import MazeEnv, arena_layout

    env = MazeEnv(body="ant", layouts=arena_layout(), max_steps=300)
    env.reset(seed=0)
    for _ in range(200):  # 40 s of zero action: the legs rest on their ankle limits
        env.step(np.zeros(8))
    m, d = env.unwrapped.model, env.unwrapped.data
    centre = d.xpos[m.body("torso").id][:2]
    extent = 0.0
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0:
            continue  # the maze
        ends = [d.geom_xpos[g]]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
            ends = [d.geom_xpos[g] + axis, d.geom_xpos[g] - axis]
        extent = max(extent, *(float(np.linalg.norm(e[:2] - centre)) + m.geom_size[g][0] for e in ends))
    assert abs(extent - FOOTPRINT_RADIUS) < 0.01, (extent, FOOTPRINT_RADIUS)


# ------------------------------------------------------------------------------------ bare refs and stable
def test_composing_again_never_moves_a_bare_reference(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    first = compose(reg, "ball", "ant")
    assert first.agent.version == 1 and first.stable.version == 1 and reg.aliases("agent", "ball-ant") == {"stable": 1}
    second = compose(reg, "ball", "ant", reach=2.0)                # someone else composes under the default name
    assert second.agent.version == 2 and second.stable.version == 1
    assert reg.resolve("agent/ball-ant").version == 1, "a bare reference follows stable"
    assert reg.resolve("agent/ball-ant@latest").version == 2 and reg.resolve("agent/ball-ant@2").version == 2
    assert load_agent(reg, "agent/ball-ant").adapter is None       # what others load is unchanged
    promoted = compose(reg, "ball", "ant", reach=3.0, promote=True)
    assert promoted.stable.version == 3 and reg.resolve("agent/ball-ant").version == 3


def test_a_name_without_stable_is_pinned_before_a_publish(reg):
    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    layer_tensors, manifest = __import__("hide.layers", fromlist=["export_layer"]).export_layer(
        tiny_planner(seed=3), name="ball")
    reg.publish("planner", "ball", layer_tensors, manifest)         # an older registry: two versions, no alias
    assert reg.resolve("planner/ball").version == 2 and reg.aliases("planner", "ball") == {}
    with reg.keep_stable("planner", "ball"):
        reg.publish("planner", "ball", layer_tensors, manifest)
    assert reg.aliases("planner", "ball") == {"stable": 2} and reg.resolve("planner/ball").version == 2


# ------------------------------------------------------------------------------------ compat matrix
def test_compat_matrix_lists_every_pair_with_fit_adapter_and_measured_success(reg):
    from hide.composer import compat_matrix

    publish_layer(reg, "ball", tiny_planner())
    publish_layer(reg, "ant", tiny_controller())
    publish_layer(reg, "arm", tiny_controller(**TABLE))
    publish_layer(reg, "abs", tiny_controller(frame="absolute"))
    compose(reg, "ball", "ant", results={"sets": {"validation": {"episodes": 10, "success_rate": 0.9}}})
    matrix = compat_matrix(reg)
    assert matrix["planners"] == ["planner/ball@1"]
    pairs = {p["controller"]["name"]: p for p in matrix["pairs"]}
    assert sorted(pairs) == ["abs", "ant", "arm"]
    assert pairs["ant"]["fits_as_is"] and pairs["ant"]["adapter"] is None
    assert pairs["ant"]["measured"] == [{"source": "agent/ball-ant@1", "adapter": None, "command": None,
                                         "sets": {"validation": {"success_rate": 0.9, "episodes": 10}}}]
    assert not pairs["arm"]["fits_as_is"] and pairs["arm"]["fits"] and pairs["arm"]["adapter"]["scale"] == 80.0
    assert not pairs["abs"]["fits"] and [m["field"] for m in pairs["abs"]["mismatches"]] == ["subgoal.frame"]
    assert pairs["arm"]["measured"] == [] and json.loads(json.dumps(matrix)) == matrix


def test_a_reach_cut_lets_a_far_planner_drive_a_short_range_controller() -> None:
    """A controller trained on ±2 m goals in a 4 m-cell arena (the humanoid's) under a planner of ±18 m subgoals on
    the same cells: as they are the ranges differ 9× (refused); the derived adapter keeps the scale (1) and cuts
    subgoals to the 2 m the controller was trained on, which fits. A reach beyond the controller's range is still
    refused."""
    from dataclasses import replace as replace_

    from hide.composer import Adapter, check_compatibility, derive_adapter
    from hide.controllers.ddpg import Controller, ControllerConfig
    from hide.store import bundled_root

    planner = Registry(bundled_root()).load_layer("planner/ball@6").interface()
    controller = Controller(ControllerConfig(obs_dim=4, goal_dim=2, action_dim=2, action_low=-1.0, action_high=1.0,
                                             goal_bounds=((-2.0, 2.0), (-2.0, 2.0)), goal_threshold=0.5,
                                             cell_size=4.0, horizon=200, body="humanoid")).interface()
    assert [m.field for m in check_compatibility(planner, controller, Adapter())] == ["subgoal.scale"]
    adapter, _ = derive_adapter(planner, controller)
    assert adapter is not None and adapter.scale == 1.0 and adapter.reach == 2.0
    assert check_compatibility(planner, controller, adapter) == []
    too_far = replace_(adapter, reach=10.0)  # 5× the controller's range: past SCALE_TOLERANCE (4×)
    assert [m.field for m in check_compatibility(planner, controller, too_far)] == ["subgoal.scale"]
