"""The arrows run one way (docs/architecture.md, "Import direction"), and every module has one name.

The import graph is read from the sources (every ``import``, lazy ones inside functions and
``TYPE_CHECKING`` ones included), over the folders ``setup.py`` maps into the ``hide`` namespace. Two rules:
no import cycle anywhere, and each module imports only from its own layer or the layers below it.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def namespace_folders(setup_py: Path = REPO / "setup.py") -> dict[str, str]:
    """``FOLDERS`` of setup.py (import name -> folder), read without running setup.py."""
    for node in ast.parse(setup_py.read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "FOLDERS" for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py defines no FOLDERS")


def module_files(root: Path, folders: dict[str, str]) -> dict[str, Path]:
    """Every module of the namespace -> its file (``hide.agents.maze`` -> agents/maze.py)."""
    out: dict[str, Path] = {}
    for name, folder in folders.items():
        base = root / folder
        for path in sorted(base.rglob("*.py")):
            parts = list(path.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if "__pycache__" in parts or not all(p.isidentifier() for p in parts):
                continue
            out[".".join([name, *parts])] = path
    return out


def import_graph(root: Path, folders: dict[str, str]) -> dict[str, set[str]]:
    """module -> the namespace's modules it imports (``a.b.c`` counts as its longest prefix that is a module)."""
    files = module_files(root, folders)

    def known(dotted: str) -> str | None:
        while dotted and dotted not in files:
            dotted = dotted.rpartition(".")[0]
        return dotted or None

    graph: dict[str, set[str]] = {}
    for module, path in files.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                names = [f"{base}.{alias.name}" for alias in node.names]  # a module, else its package
            else:
                continue
            targets |= {t for t in map(known, names) if t is not None and t != module}
        graph[module] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


LAYERS: dict[str, tuple[str, ...]] = {
    "package": ("hide",),
    "leaves": ("hide.interface", "hide.configs", "hide.extras", "hide.stats", "hide.faults"),
    "storage": ("hide.artifact", "hide.refs", "hide.cards", "hide.store"),
    "bodies, planners, controllers": ("hide.agents", "hide.planners", "hide.controllers"),
    "composition": ("hide.layers", "hide.composer", "hide.hierarchy", "hide.registry", "hide.byo", "hide.hf",
                    "hide.comparison", "hide.reacher3d_layers"),
    "training": ("hide.training", "hide.sweep"),  # hide.sweep: the dist branch's Ray sweeps (train + eval grids)
    "server": ("hide.server",),
    "api": ("hide.api",),
    "cli": ("hide.cli",),
}
"""Each module's layer: a module belongs to the layer whose name is it or a package above it. The package ``hide``
itself only re-exports the Python API (``hide.load``, ...): it imports ``hide.api`` and nothing else."""
MAY_IMPORT: dict[str, set[str]] = {
    "package": {"api"},
    "leaves": set(),
    "storage": {"leaves"},
    "bodies, planners, controllers": {"leaves"},
    "composition": {"leaves", "storage", "bodies, planners, controllers"},
    "training": {"leaves", "storage", "bodies, planners, controllers", "composition"},
    "server": {"leaves", "storage", "bodies, planners, controllers", "composition"},
    "api": {"leaves", "storage", "bodies, planners, controllers", "composition"},
    "cli": {"leaves", "storage", "bodies, planners, controllers", "composition", "training", "server"},
}
"""The layers below each one (its own layer and the package ``hide`` itself are always allowed)."""


def layer_of(module: str) -> str | None:
    best: tuple[int, str] | None = None
    for layer, names in LAYERS.items():
        for name in names:
            if module == name or (name != "hide" and module.startswith(name + ".")):
                best = max(best or (0, ""), (len(name), layer))
    return best[1] if best else None


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``importer -> imported`` for every import that goes up (or sideways into another branch)."""
    bad = []
    for module, targets in sorted(graph.items()):
        own = layer_of(module)
        if own is None:  # reported by the coverage test
            continue
        for target in sorted(targets):
            other = layer_of(target)
            if other not in {own, "package"} | MAY_IMPORT[own]:
                bad.append(f"{module} ({own}) -> {target} ({other})")
    return bad


GRAPH = import_graph(REPO, namespace_folders())


def test_the_graph_sees_lazy_imports_and_the_layers_cover_every_module() -> None:
    assert "hide.store" in GRAPH and "hide.agents.maze" in GRAPH and "hide.server.app" in GRAPH
    assert {"hide.layers", "hide.composer"} <= GRAPH["hide.registry"]  # imported inside methods
    unassigned = [m for m in GRAPH if layer_of(m) is None]
    assert not unassigned, f"give these modules a layer in LAYERS (and in docs/architecture.md): {unassigned}"


def test_no_import_cycles() -> None:
    assert cycles(GRAPH) == []


def test_imports_run_down_the_layers() -> None:
    assert upward_imports(GRAPH) == []


def test_the_storage_knows_nothing_of_running_pieces() -> None:
    # The circle that was: the store built layers and agents (store -> composer -> store).
    assert not GRAPH["hide.store"] & {"hide.layers", "hide.composer", "hide.hierarchy", "hide.registry"}


def test_the_checks_fail_on_a_cycle_and_on_an_upward_import(tmp_path: Path) -> None:
    core = tmp_path / "core"
    (core / "training").mkdir(parents=True)
    (core / "__init__.py").write_text("")
    (core / "store.py").write_text("def load():\n    from hide.composer import build\n")
    (core / "composer.py").write_text("from hide.store import load\n")
    (core / "training" / "__init__.py").write_text("")
    (core / "stats.py").write_text("from .training import loop\n")  # relative, and upward: a leaf -> training
    (core / "training" / "loop.py").write_text("import hide.stats\n")
    graph = import_graph(tmp_path, {"hide": "core"})
    assert graph["hide.store"] == {"hide.composer"} and graph["hide.stats"] == {"hide.training.loop"}
    assert cycles(graph) == [["hide.composer", "hide.store"], ["hide.stats", "hide.training.loop"]]
    assert upward_imports(graph) == ["hide.stats (leaves) -> hide.training.loop (training)",
                                     "hide.store (storage) -> hide.composer (composition)"]


@pytest.mark.parametrize("folder", ["hide_registry", "agents", "planners", "controllers", "server"])
def test_a_folder_name_is_not_a_second_import_name(folder: str) -> None:
    """From a checkout's root (on sys.path), ``import agents`` would load agents/ a second time under another
    name; each package refuses, so every module has exactly one name: its ``hide.*`` one."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-c", f"import {folder}"], capture_output=True, text=True, cwd=REPO,
                          env=env, timeout=120)
    assert proc.returncode != 0
    expected = "hide" if folder == "hide_registry" else f"hide.{folder}"
    assert f"import {expected} instead" in proc.stderr.strip().splitlines()[-1]


def test_this_session_loaded_every_module_under_one_name() -> None:
    import hide.agents.maze  # noqa: F401
    import hide.server  # noqa: F401

    old = {"hide_registry", "agents", "planners", "controllers", "server"}
    assert not [name for name in sys.modules if name.split(".")[0] in old]
    files = [Path(m.__file__).resolve() for n, m in list(sys.modules.items())
             if (n == "hide" or n.startswith("hide.")) and getattr(m, "__file__", None)]
    assert len(files) == len(set(files))
