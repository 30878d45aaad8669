"""The ``examples/`` package end to end: pip-installed (into a folder on PYTHONPATH, so the venv is left
alone), trained briefly with SB3's SAC + HER on the ball, then published, composed with ``planner/ball``,
evaluated through the real ``hide`` CLI and served by a real ``hide serve`` (uvicorn on loopback)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from hide.server.testing import ServerProcess, hide_executable

REPO = Path(__file__).resolve().parents[1]
ROOM = ["######", "#S...#", "#.##.#", "#...G#", "######"]

pytest.importorskip("stable_baselines3")
pytestmark = pytest.mark.slow


def run(cmd: list[str], env: dict[str, str], timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=REPO)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """pip-install the example into a target folder and train it for a few thousand steps."""
    tmp = tmp_path_factory.mktemp("byo")
    source = tmp / "src"
    shutil.copytree(REPO / "examples", source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    site = tmp / "site"
    pip = run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target",
               str(site), str(source)], dict(os.environ))
    assert pip.returncode == 0, pip.stderr
    assert (next(site.glob("hide_sb3_example-*.dist-info")) / "entry_points.txt").read_text().count("hide.layers")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(REPO)]), MUJOCO_GL="egl")
    artifact = tmp / "sb3-ball"
    trained = run([sys.executable, "-m", "hide_sb3_example.train", "--steps", "2000", "--seed", "0",
                   "--eval-episodes", "5", "--out", str(artifact)], env, timeout=600)
    assert trained.returncode == 0, trained.stderr[-3000:]
    registry = tmp / "registry"
    shutil.copytree(REPO / "models" / "planner" / "ball", registry / "planner" / "ball")
    return {"tmp": tmp, "site": site, "env": env, "artifact": artifact, "registry": registry}


def hide(args: list[str], env: dict[str, str], registry: Path) -> subprocess.CompletedProcess[str]:
    return run([*hide_executable(), *args, "--registry", str(registry)], env)


def test_publish_compose_eval_serve_through_the_cli(installed: dict, tmp_path: Path) -> None:
    env, registry, artifact = installed["env"], installed["registry"], installed["artifact"]
    manifest = json.loads((artifact / "manifest.json").read_text())
    assert manifest["layer_type"] == "hide_sb3_example.sac_her"
    assert manifest["plugin"] == {"package": "hide-sb3-example", "version": "0.1.0",
                                  "entry_point": "hide_sb3_example.layers:SACBallController"}
    assert manifest["training"]["env_steps"] == 2000 and 0.0 <= manifest["results"]["arena_reach_rate"] <= 1.0
    assert not [p for p in artifact.iterdir() if p.name not in ("model.safetensors", "manifest.json")]

    imported = hide(["import", str(artifact), "--kind", "controller", "--name", "sb3-ball"], env, registry)
    assert imported.returncode == 0, imported.stderr
    composed = hide(["compose", "--planner", "ball", "--controller", "sb3-ball", "--name", "ball-sb3", "--json"],
                    env, registry)
    assert composed.returncode == 0, composed.stdout + composed.stderr
    assert json.loads(composed.stdout)["agent"]["ref"] == "agent/ball-sb3@1"

    mazes = tmp_path / "room.maze"
    mazes.write_text("\n".join(ROOM) + "\n")
    out = tmp_path / "eval.json"
    evaluated = hide(["eval", "agent/ball-sb3", "--mazes", str(mazes), "--episodes", "2", "--max-steps", "60",
                      "--json", str(out)], env, registry)
    assert evaluated.returncode == 0, evaluated.stdout + evaluated.stderr
    record = json.loads(out.read_text())
    assert record["episodes"] == 2 and record["body"] == "ball"
    assert {r["ref"].split("@")[0] for r in record["resolved"]} >= {"controller/sb3-ball", "planner/ball"}

    # Without the package the layer is refused with the pip line, as one CLI error (no traceback).
    bare = dict(env, PYTHONPATH=str(REPO))
    refused = hide(["eval", "agent/ball-sb3", "--mazes", str(mazes), "--episodes", "1"], bare, registry)
    assert refused.returncode == 1
    assert "pip install 'hide-sb3-example==0.1.0'" in refused.stdout + refused.stderr
    assert "Traceback" not in refused.stdout + refused.stderr

    # Served: the server's action is the one the same agent computes here.
    sys.path.insert(0, str(installed["site"]))
    try:
        from hide.composer import load_agent
        from hide.registry import Registry

        local = load_agent(Registry(registry), "agent/ball-sb3")
    finally:
        sys.path.remove(str(installed["site"]))
    from hide.agents.maze import Layout

    layout = Layout(tuple(ROOM))
    local.reset(layout, 4.0)
    position = list(layout.cell_center(*layout.start, 4.0))
    goal = list(layout.cell_center(*layout.goal, 4.0))
    observation = [0.05, 0.3, -0.2, 0.0]
    expected = local.act({"observation": np.array(observation), "achieved_goal": np.array(position),
                          "desired_goal": np.array(goal)})
    with ServerProcess(registry, env=env, log=tmp_path / "server.log") as server, \
            httpx.Client(base_url=server.url, timeout=30) as client:
        session = client.post("/v1/sessions", json={"agent": "agent/ball-sb3", "grid": ROOM, "cell_size": 4.0})
        assert session.status_code == 201, session.text
        assert session.json()["observation_dim"] == 4 and session.json()["action_dim"] == 2
        acted = client.post("/v1/act", json={"session": session.json()["session"], "observation": observation,
                                             "position": position, "goal": goal})
        assert acted.status_code == 200, acted.text
        assert np.allclose(acted.json()["action"], expected, atol=1e-6)
        assert np.allclose(acted.json()["subgoal"], local.subgoal, atol=1e-9)
