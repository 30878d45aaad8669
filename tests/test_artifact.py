"""The artifact format: round trips, and refusal of tampered, truncated, pickled or mismatched files."""

from __future__ import annotations

import json
import pickle
import struct

import pytest
import torch
from test_artifact_support import register_tiny, tiny_controller, tiny_planner

from hide.artifact import (
    MANIFEST,
    SCHEMA,
    WEIGHTS,
    ArtifactError,
    load_artifact,
    make_manifest,
    save_artifact,
)
from hide.layers import build_layer, export_layer


@pytest.fixture(autouse=True)
def _tiny_types():
    register_tiny()


def _saved(tmp_path, layer=None):
    layer = layer or tiny_planner()
    tensors, manifest = export_layer(layer, name="p", training={"seed": 3, "env_steps": 10},
                                     results={"success_rate": 0.5})
    d = tmp_path / "art"
    save_artifact(d, tensors, manifest)
    return d, layer


@pytest.mark.parametrize("make", [tiny_planner, tiny_controller], ids=["planner", "controller"])
def test_round_trip_identical_outputs(tmp_path, make):
    d, layer = _saved(tmp_path, make())
    art = load_artifact(d)
    rebuilt = build_layer(art)
    assert type(rebuilt) is type(layer) and rebuilt.config == layer.config
    x = torch.randn(5, 2, generator=torch.Generator().manual_seed(0))
    if art.kind == "planner":
        assert torch.equal(rebuilt(x), layer(x))
    else:
        obs = torch.randn(5, 4, generator=torch.Generator().manual_seed(1))
        assert torch.equal(rebuilt(obs, x), layer(obs, x))
    for key, t in layer.state_dict().items():
        assert torch.equal(art.tensors[key], t)


def test_real_controller_round_trip(tmp_path):
    from hide.controllers.ddpg import Controller, ControllerConfig

    ctrl = Controller(ControllerConfig(obs_dim=4, action_dim=2, hidden=(16, 16), normalize=True), seed=0)
    ctrl.norm_mean.add_(0.3)  # non-default buffers must survive the trip too
    d, _ = _saved(tmp_path, ctrl)
    rebuilt = build_layer(load_artifact(d))
    obs = torch.randn(7, 4, generator=torch.Generator().manual_seed(0)).numpy()
    goal = torch.randn(7, 2, generator=torch.Generator().manual_seed(1)).numpy()
    assert (rebuilt.act(obs, goal) == ctrl.act(obs, goal)).all()
    assert rebuilt.interface() == ctrl.interface()


def test_manifest_contract_fields(tmp_path):
    d, layer = _saved(tmp_path)
    m = json.loads((d / MANIFEST).read_text())
    assert m["schema"] == SCHEMA and m["kind"] == "planner" and m["layer_type"] == "test.tiny.planner"
    as_json = lambda d: json.loads(json.dumps(d))
    assert m["interface"] == layer.interface().to_dict()
    assert m["config"] == as_json(layer.config.to_dict())
    assert m["tensors"]["net.0.weight"] == {"shape": [8, 2], "dtype": "F32"}
    assert len(m["sha256"]) == 64 and m["created"].endswith("Z")
    assert m["training"]["seed"] == 3 and m["results"]["success_rate"] == 0.5
    assert m["code_version"]["version"]
    assert not list(tmp_path.glob(".tmp-*")), "the temp dir must be gone after an atomic save"
    # safetensors __metadata__: strings only
    n = struct.unpack("<Q", (d / WEIGHTS).read_bytes()[:8])[0]
    header = json.loads((d / WEIGHTS).read_bytes()[8:8 + n])
    assert all(isinstance(v, str) for v in header["__metadata__"].values())


def test_artifacts_are_immutable(tmp_path):
    d, layer = _saved(tmp_path)
    tensors, manifest = export_layer(layer, name="p")
    with pytest.raises(ArtifactError, match="already exists"):
        save_artifact(d, tensors, manifest)


def test_non_string_metadata_refused(tmp_path):
    tensors, manifest = export_layer(tiny_planner(), name="p")
    with pytest.raises(ArtifactError, match="strings only"):
        save_artifact(tmp_path / "a", tensors, manifest, metadata={"steps": 3})
    assert not (tmp_path / "a").exists() and not list(tmp_path.glob(".tmp-*"))


def test_flipped_byte_is_refused(tmp_path):
    d, _ = _saved(tmp_path)
    data = bytearray((d / WEIGHTS).read_bytes())
    data[-3] ^= 0x01  # inside the tensor data: the framing stays valid, only the hash can tell
    (d / WEIGHTS).write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match="sha256 mismatch"):
        load_artifact(d)


def test_truncated_file_is_refused(tmp_path):
    d, _ = _saved(tmp_path)
    data = (d / WEIGHTS).read_bytes()
    (d / WEIGHTS).write_bytes(data[:-10])
    with pytest.raises(ArtifactError, match="truncated: tensor data needs"):
        load_artifact(d)
    (d / WEIGHTS).write_bytes(data[:40])
    with pytest.raises(ArtifactError, match="truncated: its header needs"):
        load_artifact(d)


def test_pickle_file_offered_as_artifact_is_refused(tmp_path):
    path = tmp_path / "model.pkl"
    path.write_bytes(pickle.dumps({"w": [1, 2, 3]}, protocol=4))
    with pytest.raises(ArtifactError, match=r"Python pickle.*never loads pickles"):
        load_artifact(path)
    pt = tmp_path / "model.pt"
    torch.save({"w": torch.zeros(2)}, pt)
    with pytest.raises(ArtifactError, match="zip archive"):
        load_artifact(pt)


@pytest.mark.parametrize("payload", ["pickle", "torch.save"])
def test_pickle_renamed_to_safetensors_is_refused(tmp_path, payload):
    d, _ = _saved(tmp_path)
    weights = d / WEIGHTS
    if payload == "pickle":
        weights.write_bytes(pickle.dumps({"net.0.weight": [0.0]}, protocol=2))
        expected = "Python pickle"
    else:
        weights.unlink()
        torch.save({"net.0.weight": torch.zeros(8, 2)}, weights)
        expected = "zip archive"
    with pytest.raises(ArtifactError, match=f"{expected}.*refusing to load it"):
        load_artifact(d)


def test_directory_with_only_a_checkpoint_is_refused(tmp_path):
    d, _ = _saved(tmp_path)
    (d / WEIGHTS).unlink()
    torch.save({}, d / "model.pt")
    with pytest.raises(ArtifactError, match=r"no model.safetensors \(found model.pt"):
        load_artifact(d)


def test_unknown_schema_is_refused(tmp_path):
    d, _ = _saved(tmp_path)
    m = json.loads((d / MANIFEST).read_text())
    m["schema"] = "hide.artifact/99"
    (d / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(ArtifactError, match="unknown manifest schema 'hide.artifact/99'"):
        load_artifact(d)


def test_missing_and_extra_keys_are_named(tmp_path):
    layer = tiny_planner()
    tensors, manifest = export_layer(layer, name="p")
    # The weights lack net.2.bias and carry a stray tensor; the manifest describes the real layer.
    bad = {k: v for k, v in tensors.items() if k != "net.2.bias"}
    bad["stray"] = torch.zeros(3)
    d = tmp_path / "a"
    save_artifact(d, bad, manifest)
    m = json.loads((d / MANIFEST).read_text())
    m["tensors"] = {k: {"shape": list(v.shape), "dtype": "F32"} for k, v in tensors.items()}
    (d / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(ArtifactError, match=r"missing from the weights: net.2.bias; not in the manifest: stray"):
        load_artifact(d)


def test_strict_build_names_missing_keys(tmp_path):
    """Weights consistent with their manifest but not with the layer the config builds: strict load fails."""
    tensors, manifest = export_layer(tiny_planner(), name="p")
    tensors.pop("net.0.bias")
    save_artifact(tmp_path / "a", tensors, manifest)
    with pytest.raises(ArtifactError, match="missing: net.0.bias"):
        build_layer(load_artifact(tmp_path / "a"))


def test_unknown_layer_type_is_never_imported(tmp_path):
    tensors, _ = export_layer(tiny_planner(), name="p")
    manifest = make_manifest(kind="planner", name="p", layer_type="os:system", config={}, interface=None)
    save_artifact(tmp_path / "a", tensors, manifest)
    with pytest.raises(ArtifactError, match="unknown layer type 'os:system'"):
        build_layer(load_artifact(tmp_path / "a"))


def test_real_planner_round_trip(tmp_path):
    import numpy as np

    from hide.agents.grid import GridFrame, occupancy
    from hide.agents.maze import parse_maze_text
    from hide.planners.planner import HiDePlanner, PlannerConfig

    torch.manual_seed(0)
    planner = HiDePlanner(PlannerConfig())
    with torch.no_grad():  # move the weights off their init so the check means something
        for p in planner.parameters():
            p.add_(0.01 * torch.randn_like(p))
    d, _ = _saved(tmp_path, planner)
    rebuilt = build_layer(load_artifact(d))
    assert isinstance(rebuilt, HiDePlanner) and rebuilt.config == planner.config
    layout = parse_maze_text("#####\n#S..#\n#.#.#\n#..G#\n#####\n")[0]
    frame = GridFrame.for_layout(layout, 4.0, 4)
    occ = occupancy(layout, 4)
    start, goal = layout.cell_center(*layout.start, 4.0), layout.cell_center(*layout.goal, 4.0)
    a = planner.plan(occ, frame, np.array(start), np.array(goal))
    b = rebuilt.plan(occ, frame, np.array(start), np.array(goal))
    assert np.array_equal(a.absolute, b.absolute) and np.array_equal(a.value_map, b.value_map)
    assert np.array_equal(a.covariance, b.covariance)
    assert rebuilt.interface() == planner.interface()
