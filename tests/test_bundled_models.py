"""The bundled registry (models/): every artifact verifies, and the published agents still work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hide.agents.layouts import SUITES, complex_random
from hide.composer import open_agent
from hide.hierarchy import evaluate
from hide.registry import Registry
from hide.store import default_root

REGISTRY = Registry(default_root())
ENTRIES = [(kind, name) for kind in ("planner", "controller", "agent")
           for name in sorted(p.name for p in (REGISTRY.root / kind).glob("*") if p.is_dir())]


def test_the_bundled_registry_holds_the_published_layers() -> None:
    for kind, name in (("planner", "ball"), ("controller", "ball"), ("planner", "ant"), ("controller", "ant"),
                       ("controller", "arm"), ("agent", "ball-ball"), ("agent", "ant-ant"), ("agent", "ball-ant"),
                       ("agent", "ant-ball"), ("agent", "ball-arm")):
        assert (kind, name) in ENTRIES, (kind, name)


@pytest.mark.parametrize(("kind", "name"), ENTRIES)
def test_bundled_artifact_verifies(kind: str, name: str) -> None:
    REGISTRY.verify(f"{kind}/{name}@latest", build=True)


LAYER_VERSIONS = [(kind, name, v) for kind, name in ENTRIES if kind != "agent"
                  for v in REGISTRY.versions(kind, name)]


@pytest.mark.parametrize(("kind", "name", "version"), LAYER_VERSIONS)
def test_manifest_interface_is_what_the_layer_declares(kind: str, name: str, version: int) -> None:
    """Every published interface is the layer's own interface() from its config, never hand-edited JSON."""
    from hide.artifact import load_artifact
    from hide.layers import build_layer

    artifact = load_artifact(REGISTRY.resolve(f"{kind}/{name}@{version}").path)
    assert build_layer(artifact).interface().to_dict() == artifact.manifest["interface"]


def test_corrected_interfaces_keep_the_weights_and_are_stable() -> None:
    """Versions are immutable: corrections are new versions with the same weights file, promoted to stable."""
    corrected = {}
    for kind, name, version in LAYER_VERSIONS:
        res = REGISTRY.resolve(f"{kind}/{name}@{version}")
        if "corrects" in res.manifest:
            source = REGISTRY.resolve(res.manifest["corrects"]["from"])
            assert res.sha256 == source.sha256 and (res.path / "model.safetensors").read_bytes() == (
                source.path / "model.safetensors").read_bytes()
            corrected[f"{kind}/{name}"] = version
    assert corrected == {"planner/ball": 2, "planner/ant": 4, "controller/ball": 2, "controller/ant": 4,
                         "controller/arm": 4}
    moved = {"planner/ball": 6}  # stable moved on validation evidence (models/compatibility.json, issue 42)
    for base, version in corrected.items():
        assert REGISTRY.resolve(base).version == moved.get(base, version), f"bare {base}: its corrected version"
    arm = REGISTRY.resolve("controller/arm").manifest
    d = arm["training"]["config"]["max_displacement"]
    assert arm["interface"]["subgoal"]["bounds"] == [[-d, d], [-d, d]], "the arm declares the box it trained on"


# The README's commands name these agents by bare reference; composing or importing must not move them.
# ball-ant@5: no flags; ball-ball@6 (planner/ball@6 + controller/ball@2): moved from @1 on validation, 1600/1600
# against 1528/1600 for @1's weights (planner/ball@2 + controller/ball@2) on the 12 ball validation sets
# (models/compatibility.json, tests/test_defaults.py)
PUBLISHED = {"ball-ball": 6, "ant-ball": 3, "ant-ant": 4, "ball-ant": 5, "ball-arm": 3}


def test_bare_agent_refs_resolve_to_the_published_agents() -> None:
    for name, version in PUBLISHED.items():
        assert REGISTRY.resolve(f"agent/{name}").version == version, name


# What `hide compose --planner P --controller C` derives with no flags (docs/composition.md's table).
DERIVED = {
    "ball-ball": None,
    "ant-ball": {"clearance": 0.5},
    "ant-ant": {"clearance": 1.136},
    "ball-ant": {"clearance": 1.136, "reach": 4.6},
    "ball-arm": {"scale": 80.0, "clearance": 0.025, "reach": 0.08, "margin": 1},
}


@pytest.mark.parametrize("pair", sorted(DERIVED))
def test_no_flag_composition_of_the_published_pairs(pair: str) -> None:
    from hide.composer import check_pair

    planner, controller = pair.split("-")
    result = check_pair(REGISTRY, f"planner/{planner}", f"controller/{controller}", adapter="auto")
    assert result.ok, result.mismatches
    want = DERIVED[pair]
    got = result.adapter.to_dict() if result.adapter else None
    assert got == (None if want is None else {"type": "scale_offset", "scale": 1.0, "offset": [0.0, 0.0], **want})


# Each published agent's short check: how many steps an episode may take and the least success rate
# on the check's layouts. The minimums sit well below the agents' measured rates (README), so evaluation
# noise passes and a broken artifact (wrong weights, wrong adapter, wrong interface) fails.
CHECKS: dict[str, tuple[int, float]] = {
    "ball-ball": (500, 0.8),    # measured 1.0 on these layouts
    "ant-ball": (500, 0.8),     # 1.0
    "ant-ant": (1000, 0.5),     # 1.0 (@4: ant@3 layers, clearance 1 m; @3 without it: 0.9, 1 flipped)
    "ball-ant": (1000, 0.6),    # 1.0 (@5: the no-flag composition, clearance 1.136 m, reach 4.6 m, controller/ant@4)
    "ball-arm": (500, 0.6),     # 0.9375 (15 of 16; @3: controller/arm@3, margin 1, reach 8 cm)
    # the reacher's baseline agents, on the first 8 validation tasks (docs/reacher3d.md)
    "shortest-path-3d-pd": (300, 0.75),  # 8 of 8
    "reacher3d-init-pd": (300, 0.6),     # 8 of 8 (untrained 3-D planner)
    "direct-3d-pd": (300, 0.25),         # 4 of 8: every second task is blocked on the straight line
    "reacher3d": (300, 0.6),             # @5 (seed 0, episode 600: 95.4 % on all 500 validation tasks)
    # the flat HRL baselines (docs/baselines-hrl.md) do not reach these goals: the check only runs them, so a
    # layer that no longer builds, composes or acts (its declared position / proprioception inputs) fails
    "hac-ball": (200, 0.0),              # fails most test episodes (results/baselines/hac-ball-test.md)
    "hac-ball-simple": (200, 0.0),
    "hac-ball-simple-long": (200, 0.0),
    "hiro-ball": (200, 0.0),             # @4: 0 % on the fixed layouts (results/baselines/hiro-ball-v4-test.md)
    "hiro-ball-simple": (200, 0.0),      # @4 (seed 0): 0 %; seed 2 (@6) 100 % on simple/training only
    "hiro-ant": (200, 0.0),              # @1 (seed 0, HIRO's own update schedule): 0 of 10 at every training eval
    # the ablations of HiDe (docs/ablations.md), seed 0 (@1, stable), composed with no adapter (as trained)
    "ball-absolute": (500, 0.7),         # 9 of 10 (1 timeout)
    "ball-fixed3": (500, 0.7),           # 9 of 10
    "ball-fixed5": (500, 0.7),           # 9 of 10
    "ball-fixed9": (500, 0.5),           # 7 of 10 (2 stuck, 1 timeout)
    "ball-rrt": (500, 0.8),              # 10 of 10 (planner/rrt@1 + controller/ball-rrt@1)
}


def _check_layouts(body: str) -> list:
    """The body's complex maze suite + 6 random layouts; for the arm, 16 simple random table layouts."""
    if body == "arm":
        from hide.agents.arm.table import load_random_set

        return load_random_set("simple")[:16]
    return [*SUITES["complex"].values(), *complex_random()[:6]]


SLOW_CHECKS = {"ball-arm"}
"""Agents whose check takes over 10 s (robosuite episodes: ~40 s on 2 cores)."""


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CHECKS else n
                                  for k, n in ENTRIES if k == "agent"])
def test_published_agent_reaches_goals(name: str) -> None:
    """A short greedy evaluation of every published agent on its body's check layouts."""
    assert name in CHECKS, f"agent/{name} is published but has no entry in CHECKS"
    max_steps, minimum = CHECKS[name]
    agent, resolved, _ = open_agent(REGISTRY, f"agent/{name}")
    body = agent.controller.interface().body
    if body == "reacher3":
        from hide.agents.reacher3d.tasks import VALIDATION_FILE, load_tasks
        from hide.hierarchy import evaluate_tasks

        result = evaluate_tasks(agent, load_tasks(VALIDATION_FILE)[:8], seed=0, max_steps=max_steps)
    else:
        result = evaluate(agent, body, _check_layouts(body), seed=0, max_steps=max_steps)
    assert result.success_rate >= minimum, (resolved.ref, result.success_rate, result.causes)


@pytest.mark.slow
def test_demo_runs_on_the_bundled_models(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "hide.cli", "demo", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "COLUMNS": "200"})
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["episodes"]) == 4
    assert sum(e["success"] for e in summary["episodes"]) >= 3
    for variant in ("training", "backward", "flipped", "rotated"):
        assert (out / f"complex-{variant}.png").stat().st_size > 5000
    assert (out / "complex-plan.png").stat().st_size > 5000
