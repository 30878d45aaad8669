"""The registry store: versions, aliases, references, concurrent publishes and crashes mid-publish."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

import pytest
import torch
from test_artifact_support import PYTHON, REPO, publish_layer, register_tiny, tiny_controller, tiny_planner

from hide.artifact import ArtifactError
from hide.layers import export_layer
from hide.refs import Ref, RefError, parse_ref, validate_name
from hide.registry import Registry
from hide.store import STAGING, NotFoundError, default_root


@pytest.fixture(autouse=True)
def _tiny_types():
    register_tiny()


@pytest.fixture
def reg(tmp_path):
    return Registry(tmp_path / "models")


# ------------------------------------------------------------------------------------ references
@pytest.mark.parametrize(("text", "kind", "want"), [
    ("planner/ball@3", None, Ref("planner", "ball", 3)),
    ("controller/arm@latest", None, Ref("controller", "arm", "latest")),
    ("controller/arm@stable", None, Ref("controller", "arm", "stable")),
    ("ball", "planner", Ref("planner", "ball", "latest")),
    ("ball@2", "planner", Ref("planner", "ball", 2)),
    ("agent/ball-ant.v2_x", None, Ref("agent", "ball-ant.v2_x", "latest")),
])
def test_parse_ref(text, kind, want):
    assert parse_ref(text, kind) == want


@pytest.mark.parametrize(("text", "kind", "message"), [
    ("../etc", "planner", "unknown kind '..'"),
    ("..", "planner", "invalid name '..'"),
    ("planner/../x", None, "invalid name '../x'"),
    ("planner/a/b", None, "invalid name 'a/b'"),
    ("planner/Ball", None, "invalid name 'Ball'"),
    ("planner/ba ll", None, "invalid name 'ba ll'"),
    ("planner/.hidden", None, "invalid name '.hidden'"),
    ("planner/" + "a" * 65, None, "invalid name"),
    ("robot/ball", None, "unknown kind 'robot'"),
    ("ball", None, "needs a kind"),
    ("controller/ball", "planner", "expected a planner reference"),
    ("planner/ball@", None, "ends with '@'"),
    ("planner/ball@0", None, "version must be >= 1"),
    ("planner/ball@../x", None, "invalid alias"),
    ("", "planner", "empty reference"),
])
def test_bad_refs_are_refused(text, kind, message):
    with pytest.raises(RefError, match=re.escape(message)):
        parse_ref(text, kind)


def test_name_validation_and_publish_refuse_traversal(reg):
    for bad in ("..", "a/../../b", "x\x00", "A", "-lead"):
        with pytest.raises(RefError):
            validate_name(bad)
    tensors, manifest = export_layer(tiny_planner(), name="x")
    with pytest.raises(RefError):
        reg.publish("planner", "../escape", tensors, manifest)
    assert not (reg.root.parent / "escape").exists()


def test_default_root_and_env(monkeypatch, tmp_path):
    monkeypatch.delenv("HIDE_REGISTRY", raising=False)
    assert default_root() == REPO / "models"
    monkeypatch.setenv("HIDE_REGISTRY", str(tmp_path))
    assert default_root() == tmp_path and Registry().root == tmp_path


# ------------------------------------------------------------------------------------ versions
def test_versions_latest_and_aliases(reg):
    a = publish_layer(reg, "ball", tiny_planner(0))
    b = publish_layer(reg, "ball", tiny_planner(1))
    assert (a.version, b.version) == (1, 2)
    assert reg.resolve("planner/ball").version == 2
    assert reg.resolve("ball", "planner").version == 2
    assert reg.resolve("planner/ball@1").sha256 == a.sha256 != b.sha256
    reg.alias("planner/ball@1", "stable")
    publish_layer(reg, "ball", tiny_planner(2))
    assert reg.resolve("planner/ball@stable").version == 1, "user aliases move only when told"
    assert reg.resolve("planner/ball@latest").version == 3, "latest is always the highest version"
    reg.alias("planner/ball@3", "stable")
    assert reg.resolve("planner/ball@stable").version == 3
    assert json.loads((reg.root / "planner/ball/aliases.json").read_text()) == {"stable": 3}
    for bad in ("latest", "7"):
        with pytest.raises(RefError):
            reg.alias("planner/ball@1", bad)
    [entry] = reg.list()
    assert (entry.kind, entry.name, entry.versions, entry.aliases) == ("planner", "ball", [1, 2, 3], {"stable": 3})
    # The manifest records where it lives.
    assert reg.resolve("planner/ball@2").manifest["version"] == 2


def test_not_found_messages(reg):
    with pytest.raises(NotFoundError, match="no planners published"):
        reg.resolve("planner/ball")
    publish_layer(reg, "ball", tiny_planner())
    with pytest.raises(NotFoundError, match="versions: 1"):
        reg.resolve("planner/ball@4")
    with pytest.raises(NotFoundError, match="no alias 'stable'; aliases: latest"):
        reg.resolve("planner/ball@stable")
    with pytest.raises(NotFoundError, match="planners here: ball"):
        reg.resolve("planner/wall")


def test_load_layer_and_verify(reg):
    layer = tiny_controller()
    publish_layer(reg, "ant", layer)
    rebuilt = reg.load_layer("controller/ant@1")
    obs, goal = torch.randn(3, 4), torch.randn(3, 2)
    assert torch.equal(rebuilt(obs, goal), layer(obs, goal))
    assert reg.verify("controller/ant").version == 1


def test_copied_version_directory_is_detected(reg):
    import shutil

    publish_layer(reg, "ball", tiny_planner())
    shutil.copytree(reg.root / "planner/ball/1", reg.root / "planner/ball/2")
    with pytest.raises(ArtifactError, match="manifest says planner/ball@1 but it is stored as planner/ball@2"):
        reg.verify("planner/ball@2")


def test_import_keeps_bytes_and_sha(reg, tmp_path):
    from hide.artifact import save_artifact

    tensors, manifest = export_layer(tiny_planner(), training={"seed": 7})
    export = tmp_path / "run" / "export" / "planner"
    final = save_artifact(export, tensors, manifest)
    res = reg.import_artifact(export, "planner", "ball")
    assert res.sha256 == final["sha256"] and res.version == 1
    assert (res.path / "model.safetensors").read_bytes() == (export / "model.safetensors").read_bytes()
    assert res.manifest["training"]["seed"] == 7 and res.manifest["name"] == "ball"
    with pytest.raises(ArtifactError, match="holds a planner, not a controller"):
        reg.import_artifact(export, "controller", "ball")
    with pytest.raises(ArtifactError, match="pass --name"):
        reg.import_artifact(export, "planner")


# ------------------------------------------------------------------------------------ concurrency
_WORKER = """
import sys, time
from test_artifact_support import publish_layer, tiny_planner
from hide.registry import Registry
root, start_at, n, seed = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
reg = Registry(root)
layers = [tiny_planner(seed * 100 + i) for i in range(n)]
while time.time() < start_at:
    pass  # spin so that every process starts publishing at the same instant
for layer in layers:
    print(publish_layer(reg, "ball", layer).version, flush=True)
"""


def _env():
    return {**os.environ, "PYTHONPATH": str(REPO / "tests")}


@pytest.mark.slow
def test_concurrent_publishes_get_distinct_versions(reg):
    procs, per = 4, 3
    start_at = time.time() + 4.0  # after every interpreter has imported torch
    ps = [subprocess.Popen([str(PYTHON), "-c", _WORKER, str(reg.root), str(start_at), str(per), str(i)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
          for i in range(procs)]
    versions = []
    for p in ps:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        versions += [int(v) for v in out.split()]
    assert sorted(versions) == list(range(1, procs * per + 1)), versions
    assert reg.versions("planner", "ball") == list(range(1, procs * per + 1))
    shas = {reg.verify(f"planner/ball@{v}").sha256 for v in versions}
    assert len(shas) == procs * per, "each version holds the weights its own publisher wrote"
    assert not any((reg.root / STAGING).iterdir())


_KILLED = """
import sys, torch
from hide.registry import Registry
from hide.artifact import make_manifest
reg = Registry(sys.argv[1])
tensors = {"w": torch.arange(4_000_000, dtype=torch.float32)}  # 16 MB
m = make_manifest(kind="planner", name="ball", layer_type="test.tiny.planner", config={}, interface=None)
reg.publish("planner", "ball", tensors, m)
print("published", flush=True)
"""


@pytest.mark.parametrize("pause_at", ["written", "staged"])
def test_kill_mid_publish_leaves_no_partial_version(reg, pause_at):
    publish_layer(reg, "ball", tiny_planner())
    env = {**_env(), "HIDE_TEST_PUBLISH_PAUSE": "60", "HIDE_TEST_PUBLISH_PAUSE_AT": pause_at}
    p = subprocess.Popen([str(PYTHON), "-c", _KILLED, str(reg.root)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = p.stderr.readline()  # blocks until the publisher is inside the critical window
        assert f"paused after {pause_at}" in line, line + p.stderr.read()
        staged = list((reg.root / STAGING).iterdir())
        assert len(staged) == 1 and (staged[0] / "model.safetensors").stat().st_size > 16_000_000
        assert reg.versions("planner", "ball") == [1]
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == -signal.SIGKILL
    # Nothing half-written is visible: still only version 1, and it verifies.
    assert reg.versions("planner", "ball") == [1]
    assert [e.versions for e in reg.list()] == [[1]]
    assert reg.verify("planner/ball").version == 1
    assert sorted(os.listdir(reg.root / "planner/ball")) == ["1"]
    # The next publish works, takes version 2 and removes the dead publisher's staging directory.
    assert publish_layer(reg, "ball", tiny_planner(5)).version == 2
    assert not any((reg.root / STAGING).iterdir())
    assert reg.verify("planner/ball@2").version == 2


def test_failed_publish_cleans_its_stage(reg):
    tensors, manifest = export_layer(tiny_planner(), name="x")
    manifest["results"] = {"bad": float("nan")}  # not JSON: refused after the weights were staged
    with pytest.raises(ArtifactError, match="not plain JSON"):
        reg.publish("planner", "ball", tensors, manifest)
    assert reg.versions("planner", "ball") == [] and not any((reg.root / STAGING).iterdir())


def test_lost_race_takes_the_next_version(reg, monkeypatch):
    """Deterministic version of the race: another publisher claims our number between scan and rename."""
    import hide.store as store

    publish_layer(reg, "ball", tiny_planner(0))
    real_rename = os.rename
    calls = []

    def rename(src, dst):
        if not calls:  # our first claim: a rival's complete version 2 lands just before ours
            calls.append("rival")
            calls.append(publish_layer(Registry(reg.root), "ball", tiny_planner(9)).version)
        calls.append(os.path.basename(dst))
        return real_rename(src, dst)

    monkeypatch.setattr(store.os, "rename", rename)
    mine = publish_layer(reg, "ball", tiny_planner(1))
    # the rival claims and gets 2; our claim of 2 then fails (ENOTEMPTY) and the retry takes 3
    assert calls == ["rival", "2", 2, "2", "3"] and mine.version == 3
    assert reg.resolve("planner/ball@3").manifest["version"] == 3
    assert reg.verify("planner/ball@2").sha256 != reg.verify("planner/ball@3").sha256
