"""Install: the wheel ships the bundled registry under the one ``hide`` namespace (and nothing else at the
top level), an installed copy works from any directory, the default root finds the bundled registry, missing
extras name themselves."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import hide
from hide.extras import MissingExtraError, missing_extra_message, require
from hide.store import default_root

REPO = Path(__file__).resolve().parents[1]


def test_default_root_is_the_bundled_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HIDE_REGISTRY", raising=False)
    assert default_root() == (Path(hide.__file__).parent / "bundled_models").resolve()
    assert (default_root() / "agent" / "ball-ball").is_dir()


def build_wheel(directory: Path) -> Path:
    """The wheel of a copy of this checkout without its ``build/`` (setuptools would ship stale files from
    there, e.g. the old top-level packages of an earlier build)."""
    source = directory / "source"
    shutil.copytree(REPO, source, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "runs", "results", "*.egg-info", "__pycache__", ".pytest_cache", ".ruff_cache"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation",
                           "-q", "-w", str(directory)], capture_output=True, text=True, timeout=300, cwd=directory)
    assert proc.returncode == 0, proc.stderr
    (wheel,) = directory.glob("hide-*.whl")
    return wheel


def test_the_wheel_ships_every_bundled_model_file(tmp_path: Path) -> None:
    wheel = zipfile.ZipFile(build_wheel(tmp_path))
    names = set(wheel.namelist())
    bundled = [p.relative_to(REPO / "models").as_posix() for p in (REPO / "models").rglob("*")
               if p.is_file() and not p.name.startswith(".")]  # dotfiles: local locks, never published
    assert bundled
    missing = [n for n in bundled if f"hide/bundled_models/{n}" not in names]
    assert not missing
    assert {"hide/agents/data/complex-random.maze", "hide/agents/data/validation/complex-random.maze",
            "hide/server/static/index.html", "hide/cli/__main__.py", "hide/training/hac.py",
            "hide/agents/arm/scripted.py", "hide/server/routes/planning.py"} <= names
    # One namespace: nothing but hide/ and its dist-info at the top (no generic agents/, server/, ...).
    assert {n.split("/")[0] for n in names} == {"hide", "hide-0.1.0.dist-info"}
    assert "hide = hide.cli:main" in wheel.read("hide-0.1.0.dist-info/entry_points.txt").decode()


INSTALLED_CHECK = """
import importlib.util, json, pathlib, sys
import gymnasium
import hide, hide.agents, hide.agents.maze, hide.controllers, hide.planners, hide.server.app, hide.cli
from hide.agents.layouts import suite_file
from hide.registry import Registry
from hide.store import default_root
site = pathlib.Path(sys.argv[1]).resolve()
modules = [m for m in sys.modules.values() if getattr(m, "__file__", None)]
ours = [m for m in modules if m.__name__ == "hide" or m.__name__.startswith("hide.")]
registry = Registry()
planner = registry.load_layer("planner/shortest-path")
print(json.dumps({
    "files": sorted({str(pathlib.Path(m.__file__).resolve().is_relative_to(site)) for m in ours}),
    "old_names": [n for n in ("agents", "planners", "controllers", "server", "hide_registry")
                  if importlib.util.find_spec(n) is not None],
    "root": str(default_root().relative_to(site)),
    "verified": str(registry.verify("agent/ball-ball").ref),
    "layer_module": type(planner).__module__,
    "maze": str(suite_file("complex").relative_to(site)),
    "env": type(gymnasium.make("hide/BallMaze-complex-v0").unwrapped).__module__,
    "static": (site / "hide" / "server" / "static" / "index.html").is_file(),
    "typed": all((site / "hide" / sub / "py.typed").is_file() for sub in ("", "agents", "planners", "controllers",
                                                                         "server")),
}))
"""


@pytest.mark.slow
def test_a_non_editable_install_works_from_any_directory(tmp_path: Path) -> None:
    """The wheel installed into a folder of its own (a non-editable install), used from an unrelated directory:
    every hide module comes from there, the old generic names are not importable, and the bundled registry,
    maze data, gymnasium ids, built-in layer types and the viewer's files are found as package data."""
    site = tmp_path / "site"
    wheel = build_wheel(tmp_path)
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site),
                          str(wheel)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert pip.returncode == 0, pip.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("HIDE_REGISTRY", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)  # ahead of the venv's own (editable) hide
    proc = subprocess.run([sys.executable, "-c", INSTALLED_CHECK, str(site)], capture_output=True, text=True,
                          timeout=300, cwd=elsewhere, env=env)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got == {"files": ["True"], "old_names": [], "root": "hide/bundled_models",
                   "verified": "agent/ball-ball@6", "layer_module": "hide.planners.classical",
                   "maze": "hide/agents/data/complex.maze", "env": "hide.agents.maze_env", "static": True,
                   "typed": True}


def test_a_missing_extra_names_the_pip_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "robosuite", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'hide\[arm\]'"):
        require("robosuite")
    from hide.agents.arm.push_env import ArmPushEnv

    with pytest.raises(MissingExtraError, match=r"hide\[arm\]"):
        ArmPushEnv()
    assert "hide[viz]" in missing_extra_message("matplotlib.pyplot")
    assert missing_extra_message("numpy") is None
