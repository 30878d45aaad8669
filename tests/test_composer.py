"""The composer: semantic compatibility checks, explicit adapters, composed-agent manifests and loading."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_artifact_support import publish_layer, register_tiny, tiny_controller, tiny_planner

from hide_registry.artifact import ArtifactError, load_artifact
from hide_registry.composer import (
    Adapter,
    CompositionError,
    assemble,
    check_compatibility,
    compose,
    load_agent,
    propose_adapter,
)
from hide_registry.store import Registry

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
    from agents.maze import Layout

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
    from hide_registry.hierarchy import shorten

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
    from hide_registry.hierarchy import HierarchicalAgent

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
    from hide_registry.layers import export_layer
    from hide_registry.store import Registry as _R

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
    from controllers.ddpg import Controller, ControllerConfig
    from planners.planner import HiDePlanner, PlannerConfig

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
