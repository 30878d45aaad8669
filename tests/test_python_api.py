"""The Python API (``hide.load``, ``hide.compose``, ``hide.evaluate``), the README's example of it, the version,
typing marker and the gymnasium ids made without importing hide first."""

from __future__ import annotations

import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

import hide
from hide.artifact import ArtifactError
from hide.refs import RefError

REPO = Path(__file__).resolve().parents[1]


def test_the_top_level_names() -> None:
    assert {"load", "compose", "evaluate", "__version__"} <= set(dir(hide)) and set(hide.__all__) <= set(dir(hide))
    assert hide.__version__ == version("hide")
    assert (Path(hide.__file__).parent / "py.typed").is_file()


def test_the_readme_example_runs_as_written() -> None:
    text = (REPO / "README.md").read_text()
    block = re.search(r"<!-- python-api -->\n```python\n(.*?)```", text, re.S)
    assert block, "the README's python-api block is missing"
    done = subprocess.run([sys.executable, "-c", block.group(1)], capture_output=True, text=True, timeout=240,
                          cwd="/")  # not the checkout: bundled mazes and models by name
    assert done.returncode == 0, done.stderr[-2000:]
    rate, steps = re.fullmatch(r"(\d+)% success, (\d+) steps\n", done.stdout).groups()
    assert 0 <= int(rate) <= 100 and int(steps) > 0


def test_load_gives_agents_and_layers_and_compose_an_agent() -> None:
    from torch import nn

    from hide.hierarchy import HierarchicalAgent

    assert isinstance(hide.load("agent/ball-ball"), HierarchicalAgent)
    planner = hide.load("ball", kind="planner")
    assert isinstance(planner, nn.Module) and planner.interface().body == "ball"
    agent = hide.compose("planner/ball@6", "controller/ball@2")
    assert isinstance(agent, HierarchicalAgent) and agent.controller.interface().body == "ball"
    result = hide.evaluate(agent, mazes="complex", episodes=2)
    assert result.episodes == 2 and 0 <= result.successes <= 2


def test_bad_input_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(RefError, match="no such directory"):
        hide.load("agent/ball-ball", registry=tmp_path / "missing")
    with pytest.raises(ArtifactError, match="not found"):
        hide.load("planner/no-such-planner")
    with pytest.raises(RefError, match="no-such-maze"):
        hide.evaluate("agent/ball-ball", mazes="no-such-maze")


def test_the_runtime_checks_its_layers_against_the_protocols() -> None:
    from hide.hierarchy import HierarchicalAgent
    from hide.interface import ControllerLayer, PlannerLayer

    agent = hide.load("agent/ball-ball")
    assert isinstance(agent.planner, PlannerLayer) and isinstance(agent.controller, ControllerLayer)
    assert not isinstance(agent.controller, PlannerLayer)  # a controller has no plan()
    with pytest.raises(TypeError, match=r"the planner must have interface\(\) and plan"):
        HierarchicalAgent(agent.controller, agent.controller)
    with pytest.raises(TypeError, match=r"the controller must have interface\(\) and act"):
        HierarchicalAgent(agent.planner, object())


def test_the_api_page_is_generated_from_the_docstrings() -> None:
    """docs/api.md is what :func:`hide.api.api_page` writes from the code as it is (rewrite it after a change:
    ``python -c "from hide.api import write_api_page; write_api_page()"``)."""
    from hide.api import api_page

    page = REPO / "docs" / "api.md"
    if not page.is_file():
        pytest.skip("docs/ is in the checkout, not in the wheel")
    assert page.read_text() == api_page()
    assert "## `hide.load`" in page.read_text() and "### `Registry.load_layer(" in page.read_text()
