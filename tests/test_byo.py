"""Bring-your-own layers: plugin layer types from entry points, the wrapping API, package/version checks.

A real distribution is laid out on ``sys.path`` here (``*.dist-info`` with ``entry_points.txt`` and a
module), exactly what ``pip install`` leaves behind, so ``importlib.metadata`` finds it as installed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from hide import layers
from hide.artifact import ArtifactError
from hide.byo import ForeignLayerConfig, GridPlanner, PolicyController, controller_interface, publish_layer
from hide.registry import Registry
from hide.server.testing import make_tiny_registry

PLUGIN_SOURCE = '''
from torch import nn
from hide.byo import PolicyController


class Mlp(nn.Module):
    def __init__(self, hidden):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(6, hidden), nn.Tanh(), nn.Linear(hidden, 2))

    def forward(self, obs, goal):
        import torch
        return torch.tanh(self.net(torch.cat([obs, goal], dim=-1)))


class MlpController(PolicyController):
    LAYER_TYPE = "{layer_type}"

    @classmethod
    def build_policy(cls, options):
        return Mlp(int(options["hidden"]))


class NotALayer:
    LAYER_TYPE = "{layer_type}.bad"
'''


def install_fake_package(root: Path, package: str, version: str, layer_type: str, value: str | None = None) -> None:
    """``package`` (module ``<package>_mod``) with a ``hide.layers`` entry point, as pip would install it."""
    module = f"{package.replace('-', '_')}_mod"
    (root / f"{module}.py").write_text(PLUGIN_SOURCE.format(layer_type=layer_type))
    info = root / f"{package.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {package}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[hide.layers]\n{layer_type} = {value or module + ':MlpController'}\n")


@pytest.fixture
def plugin_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A fresh site folder on sys.path, and layer-type state restored afterwards."""
    site = tmp_path / "site"
    site.mkdir()
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(layers, "LAYER_TYPES", {})
    monkeypatch.setattr(layers, "PLUGIN_SOURCES", {})
    yield site
    for name in [m for m in sys.modules if m.endswith("_mod") and m.startswith("byo_")]:
        del sys.modules[name]


def _controller(site: Path, layer_type: str = "byo_test.mlp", version: str = "1.2.0") -> nn.Module:
    install_fake_package(site, "byo-test", version, layer_type)
    cls = layers.layer_class(layer_type)
    spec = controller_interface("ball", subgoal_bounds=((-6.0, 6.0), (-6.0, 6.0)), threshold=0.5)
    torch.manual_seed(0)
    return cls(ForeignLayerConfig(spec.to_dict(), {"hidden": 8}))


def test_entry_point_layer_publishes_with_its_package_and_rebuilds(plugin_path: Path, tmp_path: Path) -> None:
    controller = _controller(plugin_path)
    assert "byo_test.mlp" in layers.known_layer_types()
    res = publish_layer(Registry(tmp_path / "reg"), controller, "mlp")
    manifest = res.manifest
    assert manifest["layer_type"] == "byo_test.mlp"
    assert manifest["plugin"] == {"package": "byo-test", "version": "1.2.0",
                                  "entry_point": "byo_test_mod:MlpController"}
    assert manifest["config"]["options"] == {"hidden": 8}
    assert sorted(manifest["tensors"]) == ["policy.net.0.bias", "policy.net.0.weight", "policy.net.2.bias",
                                           "policy.net.2.weight"]
    layers.LAYER_TYPES.clear()  # a new process: only the entry point knows the type
    rebuilt = Registry(tmp_path / "reg").load_layer("controller/mlp")
    obs, goal = np.random.default_rng(0).normal(size=(5, 4)), np.random.default_rng(1).normal(size=(5, 2))
    assert np.array_equal(rebuilt.act(obs, goal), controller.act(obs, goal))
    assert rebuilt.act(obs[0], goal[0]).shape == (2,)
    assert rebuilt.interface() == controller.interface()


def test_missing_package_is_refused_with_the_install_line(plugin_path: Path, tmp_path: Path) -> None:
    res = publish_layer(Registry(tmp_path / "reg"), _controller(plugin_path), "mlp")
    layers.LAYER_TYPES.clear()
    for p in plugin_path.glob("byo_test-*.dist-info"):  # uninstall
        for f in p.iterdir():
            f.unlink()
        p.rmdir()
    with pytest.raises(ArtifactError, match=r"comes from the package byo-test 1\.2\.0, which is not installed; "
                                            r"install it with pip install 'byo-test==1\.2\.0'"):
        Registry(tmp_path / "reg").load_layer(str(res.ref))


def test_other_package_version_warns(plugin_path: Path, tmp_path: Path) -> None:
    res = publish_layer(Registry(tmp_path / "reg"), _controller(plugin_path), "mlp")
    info = next(plugin_path.glob("byo_test-*.dist-info"))
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: byo-test\nVersion: 1.3.0\n")
    layers.LAYER_TYPES.clear()
    with pytest.warns(layers.PluginVersionWarning, match="exported with byo-test 1.2.0, but byo-test 1.3.0"):
        layer = Registry(tmp_path / "reg").load_layer(str(res.ref))
    assert isinstance(layer, PolicyController)


@pytest.mark.parametrize(("value", "needle"), [
    ("byo_bad_mod:NotALayer", "not an nn.Module subclass"),
    ("byo_bad_mod:Missing", "failed to import: AttributeError"),
    ("no_such_module_xyz:Thing", "failed to import: ModuleNotFoundError"),
])
def test_broken_entry_points_give_clear_errors(plugin_path: Path, value: str, needle: str) -> None:
    install_fake_package(plugin_path, "byo-bad", "0.1", "byo_bad.mlp", value=value)
    with pytest.raises(ArtifactError, match=needle) as info:
        layers.layer_class("byo_bad.mlp")
    assert "byo-bad 0.1" in str(info.value)


def test_entry_point_name_must_equal_the_class_layer_type(plugin_path: Path) -> None:
    install_fake_package(plugin_path, "byo-odd", "0.1", "byo_odd.other", value="byo_odd_mod:MlpController")
    (plugin_path / "byo_odd_mod.py").write_text(PLUGIN_SOURCE.format(layer_type="byo_odd.mlp"))
    with pytest.raises(ArtifactError, match="whose LAYER_TYPE is 'byo_odd.mlp'; the entry point's name must equal"):
        layers.layer_class("byo_odd.other")


def test_unknown_layer_type_names_the_entry_point_group() -> None:
    with pytest.raises(ArtifactError, match="'hide.layers' entry-point group"):
        layers.layer_class("nobody.has.this")


def test_config_and_policy_are_checked() -> None:
    class Half(PolicyController):
        LAYER_TYPE = "test.half"

        @classmethod
        def build_policy(cls, options):
            return nn.Linear(6, 2).double()

    spec = controller_interface("ball").to_dict()
    with pytest.raises(ArtifactError, match="must be float32"):
        Half(ForeignLayerConfig(spec))
    with pytest.raises(ValueError, match="plain JSON"):
        ForeignLayerConfig(spec, {"f": object()})
    with pytest.raises(ValueError, match="invalid interface spec"):
        ForeignLayerConfig({"kind": "controller"})
    with pytest.raises(ValueError, match="unknown config fields"):
        ForeignLayerConfig.from_dict({"interface": spec, "extra": 1})
    with pytest.raises(ValueError, match="not built in"):
        controller_interface("snake")


class StraightPlanner(GridPlanner):
    """A weightless planner: a subgoal at most 4 m toward the goal (no walls considered)."""

    LAYER_TYPE = "test.straight"

    def choose(self, occupancy, frame, pos_xy, goal_xy):
        step = goal_xy - pos_xy
        n = float(np.linalg.norm(step))
        return goal_xy if n <= 4.0 else pos_xy + step * (4.0 / n)


def test_own_planner_composes_with_a_published_controller_and_runs(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from hide.agents.maze import Layout, validate
    from hide.byo import planner_interface
    from hide.composer import compose, load_agent
    from hide.hierarchy import evaluate

    monkeypatch.setattr(layers, "LAYER_TYPES", {})
    layers.register_layer_type(StraightPlanner.LAYER_TYPE, StraightPlanner)
    reg = Registry(tmp_path / "reg")
    make_tiny_registry(reg.root)
    planner = StraightPlanner(ForeignLayerConfig(planner_interface(subgoal_bounds=((-4.0, 4.0),) * 2).to_dict()))
    res = publish_layer(reg, planner, "straight")
    assert "plugin" not in res.manifest and res.manifest["tensors"] == {}  # registered by hand: no package
    result = compose(reg, "planner/straight", "controller/ball", name="straight-ball")
    assert result.ok, result.mismatches
    agent = load_agent(reg, "agent/straight-ball")
    room = validate(Layout(("#####", "#S..#", "#...#", "#..G#", "#####"), "room"))
    out = evaluate(agent, "ball", [room], episodes=1, seed=0, max_steps=30)
    assert out.episodes == 1 and agent.plans  # it planned, and the subgoal is where choose() put it
    first = agent.plans[0]
    start, goal = np.array(room.cell_center(*room.start, 4.0)), np.array(room.cell_center(*room.goal, 4.0))
    assert np.allclose(first.subgoal, start + (goal - start) * 4.0 / np.linalg.norm(goal - start))
    with pytest.raises(ValueError, match="m/px"):
        from hide.agents.grid import GridFrame
        planner.plan(np.ones((8, 8), np.float32), GridFrame(8, 8, 0.5), np.zeros(2), np.ones(2))
