"""scripts/codemods/one_namespace.py: what it rewrites, what it leaves, idempotence, and that this tree is done.

This file quotes the old names on purpose; the codemod skips it (``SKIP``).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("one_namespace", REPO / "scripts" / "codemods" / "one_namespace.py")
codemod = importlib.util.module_from_spec(_spec)
sys.modules["one_namespace"] = codemod
_spec.loader.exec_module(codemod)

MODULES = {"hide_registry", "hide_registry.store", "hide_registry.training", "hide_registry.training.hac",
           "hide_registry.registry", "agents", "agents.maze", "agents.maze_env", "planners", "planners.planner",
           "server", "server.app", *codemod.MOVED_MODULES}
RENAMER = codemod.Renamer(MODULES)

BEFORE = '''"""Uses :class:`agents.maze.Layout` and ``hide_registry.store.Registry``."""
import agents
import hide_registry
import hide_registry.hac
import server.app as app
from agents.maze import Layout, validate  # comment naming planners.planner
from hide_registry import hac
from hide_registry.store import Registry, default_root
from .local import thing

ENTRY = "agents.maze_env:make_maze_env"
TYPES = {"hide.planner.mvprop": "planners.planner:HiDePlanner"}


def f(server, monkeypatch):
    monkeypatch.setattr("agents.maze.validate", None)
    root = hide_registry.__file__
    trainer = hide_registry.hac.Trainer
    print(f"{server.url} agents.maze {server.app}")
    return agents.SUITES, server.app, "server.url", "an agents.maze.Layout", "agents/maze.py"
'''

AFTER = '''"""Uses :class:`hide.agents.maze.Layout` and ``hide.registry.Registry``."""
import hide.agents
import hide
import hide.training.hac
import hide.server.app as app
from hide.agents.maze import Layout, validate  # comment naming hide.planners.planner
from hide.training import hac
from hide.registry import Registry
from hide.store import default_root
from .local import thing

ENTRY = "hide.agents.maze_env:make_maze_env"
TYPES = {"hide.planner.mvprop": "hide.planners.planner:HiDePlanner"}


def f(server, monkeypatch):
    monkeypatch.setattr("hide.agents.maze.validate", None)
    root = hide.__file__
    trainer = hide.training.hac.Trainer
    print(f"{server.url} hide.agents.maze {server.app}")
    return hide.agents.SUITES, server.app, "server.url", "a hide.agents.maze.Layout", "agents/maze.py"
'''


def test_python_imports_uses_strings_and_comments() -> None:
    assert codemod.rewrite_python(BEFORE, RENAMER) == AFTER


def test_twice_changes_nothing() -> None:
    assert codemod.rewrite_python(AFTER, RENAMER) == AFTER
    text = "Run `python -m hide_registry.training.hac` or\n    from hide_registry.store import Registry, default_root\n"
    once = codemod.rewrite_text(Path("doc.md"), text, RENAMER)
    assert once == ("Run `python -m hide.training.hac` or\n    from hide.registry import Registry\n"
                    "    from hide.store import default_root\n")  # names in the order they came
    assert codemod.rewrite_text(Path("doc.md"), once, RENAMER) == once


def test_text_leaves_paths_variables_and_non_modules() -> None:
    text = ("`agents/maze.py`, tests/test_server.py, `server.url`, self.server.app, agents.nothing, "
            "`hide_registry`, agents.maze.Layout\n")
    assert codemod.rewrite_text(Path("doc.md"), text, RENAMER) == (
        "`agents/maze.py`, tests/test_server.py, `server.url`, self.server.app, agents.nothing, "
        "`hide_registry`, hide.agents.maze.Layout\n")


def test_pyproject_keys_and_maze_comments(tmp_path: Path) -> None:
    toml = '[project.scripts]\nhide = "hide_registry.cli:main"\n\n[tool.setuptools.package-data]\nagents = ["x"]\n'
    renamer = codemod.Renamer(MODULES | {"hide_registry.cli"})
    assert codemod.rewrite_text(Path("pyproject.toml"), toml, renamer) == (
        '[project.scripts]\nhide = "hide.cli:main"\n\n[tool.setuptools.package-data]\n"hide.agents" = ["x"]\n')
    maze = "; written by agents.maze\n#.agents.maze#\n"
    assert codemod.rewrite_text(Path("a.maze"), maze, RENAMER) == "; written by hide.agents.maze\n#.agents.maze#\n"


def test_a_model_card_changes_only_in_its_template_lines(tmp_path: Path) -> None:
    version = tmp_path / "planner" / "ball" / "2"
    version.mkdir(parents=True)
    (version / "manifest.json").write_text("{}")
    card = version / "README.md"
    text = ("trained with agents.maze (from the manifest)\nfrom hide_registry.store import Registry\n"
            "- `README.md`: this card, generated from the manifest (`hide_registry.cards`); not hashed\n")
    assert codemod.is_model_card(card)
    assert codemod.rewrite_text(card, text, RENAMER) == (
        "trained with agents.maze (from the manifest)\nfrom hide.registry import Registry\n"
        "- `README.md`: this card, generated from the manifest (`hide.cards`); not hashed\n")


def test_this_tree_has_no_old_name_left() -> None:
    """What the codemod would still change here: nothing (a new ``from agents.x import`` fails this test)."""
    changed, errors = codemod.run(REPO, check=True)
    assert [str(p.relative_to(REPO)) for p in changed] == [] and errors == []
