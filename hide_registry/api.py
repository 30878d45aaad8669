"""The Python API in three calls: :func:`load`, :func:`compose` and :func:`evaluate` (re-exported as ``hide.load``,
``hide.compose``, ``hide.evaluate``)::

    import hide

    agent = hide.load("agent/ball-ball")                      # a composed agent, its layers' hashes verified
    result = hide.evaluate(agent, mazes="complex")            # the bundled complex-maze suite, greedy
    print(f"{result.success_rate:.0%} in {result.mean_steps_success:.0f} steps")
    mixed = hide.compose("planner/ball", "controller/ant")    # any pair: the adapter is derived, nothing saved
    planner = hide.load("planner/ball@6")                     # a layer: a torch module

Every call takes ``registry=`` (a directory; default: your registry, ``$HIDE_HOME/models``, over the bundled one,
as the CLI). References are the CLI's (``kind/name[@version|@alias]``); errors are the CLI's exceptions
(:class:`hide.refs.RefError` for a bad reference or option, :class:`hide.artifact.ArtifactError` for what a
registry holds, :class:`hide.composer.CompositionError` for a pair that does not fit).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, overload

from hide.refs import Ref, RefError, parse_ref

if TYPE_CHECKING:
    from typing import Literal

    from torch import nn

    from hide.agents.maze import Layout
    from hide.hierarchy import EvalResult, HierarchicalAgent
    from hide.registry import Registry

__all__ = ["compose", "evaluate", "load"]


def _registry(registry: str | os.PathLike[str] | Registry | None) -> Registry:
    from hide.registry import Registry

    if isinstance(registry, Registry):
        return registry
    if registry is not None and not Path(registry).is_dir():
        raise RefError(f"registry {registry}: no such directory")
    return Registry(registry)


@overload
def load(ref: str, registry: str | os.PathLike[str] | Registry | None = None, *,
         kind: Literal["agent"]) -> HierarchicalAgent: ...


@overload
def load(ref: str | Ref, registry: str | os.PathLike[str] | Registry | None = None, *,
         kind: str | None = None) -> HierarchicalAgent | nn.Module: ...


def load(ref: str | Ref, registry: str | os.PathLike[str] | Registry | None = None, *,
         kind: str | None = None) -> HierarchicalAgent | nn.Module:
    """What ``ref`` names, ready to run: an ``agent/…`` as a :class:`~hide.hierarchy.HierarchicalAgent` (its
    layers' sha256s checked against the agent's record), a ``planner/…`` or ``controller/…`` as its torch module
    (weights loaded strictly, sha256 verified). ``kind`` fills in a reference without one (``load("ball",
    kind="planner")``)."""
    parsed = ref if isinstance(ref, Ref) else parse_ref(ref, kind)
    reg = _registry(registry)
    if parsed.kind == "agent":
        return reg.load_agent(parsed)
    return reg.load_layer(parsed)


def compose(planner: str | Ref, controller: str | Ref, registry: str | os.PathLike[str] | Registry | None = None,
            *, adapter: str | None = "auto", horizon: int | None = None,
            strict: bool = False) -> HierarchicalAgent:
    """A planner and a controller as one agent, in memory (nothing is published; ``hide compose`` publishes).
    The adapter between their interfaces is derived as ``hide compose`` derives it (``adapter="none"`` or
    ``strict`` for none); bare references get the versions with the best recorded validation result for the
    pair, as in ``hide compose``. :class:`~hide.composer.CompositionError` says why a pair does not fit."""
    from hide.composer import assemble, pick_pair

    reg = _registry(registry)
    p_ref = planner if isinstance(planner, Ref) else parse_ref(planner, "planner")
    c_ref = controller if isinstance(controller, Ref) else parse_ref(controller, "controller")
    picked = pick_pair(reg, p_ref, c_ref, adapter=adapter, horizon=horizon, strict=strict)
    if picked is not None:
        p_ref, c_ref = picked.planner, picked.controller
    agent, _, _ = assemble(reg, p_ref, c_ref, adapter, horizon, None, None, None, strict, None)
    return agent


def evaluate(agent: HierarchicalAgent | str, mazes: str | os.PathLike[str] | Sequence[Layout] = "complex", *,
             episodes: int | None = None, seed: int = 0, max_steps: int = 1000,
             registry: str | os.PathLike[str] | Registry | None = None) -> EvalResult:
    """Greedy episodes of ``agent`` (or the agent a reference names) on ``mazes``: a bundled layout file by name
    (``"complex"``, ``"random-8x8"``, ``"validation/random-8x8"``), a path (``.maze``, maze_map JSON, a ROS map),
    or layouts. One episode per layout unless ``episodes``; episode *i* is seeded ``seed + i``, as ``hide eval``.
    """
    from hide.agents.layouts import maze_file, read_layouts
    from hide.hierarchy import evaluate as run

    if isinstance(agent, str | Ref):
        loaded = load(agent, registry, kind="agent")
        agent = loaded  # type: ignore[assignment]
    if isinstance(mazes, str | os.PathLike):
        try:
            layouts = read_layouts(maze_file(mazes))
        except FileNotFoundError as exc:
            raise RefError(f"mazes: {exc}") from None
    else:
        layouts = list(mazes)
    body = agent.controller.interface().body  # type: ignore[union-attr]
    return run(agent, body, layouts, episodes=episodes, seed=seed, max_steps=max_steps)  # type: ignore[arg-type]


# --- the API page ------------------------------------------------------------------------------------------------
API_PAGE_OBJECTS = ("hide.api:load", "hide.api:compose", "hide.api:evaluate", "hide.registry:Registry",
                    "hide.hierarchy:HierarchicalAgent", "hide.hierarchy:EvalResult", "hide.interface:PlannerLayer",
                    "hide.interface:ControllerLayer", "hide.interface:InterfaceSpec")
"""What ``docs/api.md`` documents, in order: the three calls, then the types they take and give."""


def _signature(obj: object) -> str:
    """``(a: int, *, b: str = 'x') -> T`` with the annotations as written (strings under postponed evaluation)."""
    import inspect

    def text(annotation: object) -> str:
        return annotation if isinstance(annotation, str) else inspect.formatannotation(annotation)

    try:
        sig = inspect.signature(obj)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return "(...)"
    parts, star = [], False
    for p in sig.parameters.values():
        if p.kind is p.KEYWORD_ONLY and not star:
            parts.append("*")
            star = True
        name = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name
        star = star or p.kind is p.VAR_POSITIONAL
        if p.annotation is not p.empty:
            name += f": {text(p.annotation)}"
        if p.default is not p.empty:
            name += f" = {p.default!r}"
        parts.append(name)
    out = f"({', '.join(parts)})"
    return out + (f" -> {text(sig.return_annotation)}" if sig.return_annotation is not sig.empty else "")


def api_page() -> str:
    """``docs/api.md``: the signature and docstring of each of :data:`API_PAGE_OBJECTS` (a class with its public
    methods and properties, inherited ones included), as Markdown. ``tests/test_python_api.py`` checks the
    committed page against it; write it with ``python -c "from hide.api import write_api_page; write_api_page()"``.
    """
    import importlib
    import inspect

    lines = ["# Python API", "", "Generated from the docstrings by `hide.api.api_page()`; an overview and an example "
             "are in the", "[README](../README.md#a-one-minute-tour).", ""]
    for spec in API_PAGE_OBJECTS:
        module, _, name = spec.partition(":")
        obj = getattr(importlib.import_module(module), name)
        kind = "class" if inspect.isclass(obj) else "def"
        shown = "hide" if module == "hide.api" else module
        lines += [f"## `{shown}.{name}`", "", "```python", f"{kind} {name}{_signature(obj)}", "```", "",
                  inspect.getdoc(obj) or "", ""]
        if not inspect.isclass(obj):
            continue
        for attr in sorted(dir(obj)):
            if attr.startswith("_"):
                continue
            member = inspect.getattr_static(obj, attr)
            if isinstance(member, property):
                target, sig = member.fget, ""
            elif isinstance(member, staticmethod | classmethod) or inspect.isfunction(member):
                target = getattr(member, "__func__", member)
                sig = _signature(target)
            else:
                continue
            doc = inspect.getdoc(target)
            if doc:
                lines += [f"### `{name}.{attr}{sig}`", "", doc, ""]
    return "\n".join(lines).rstrip() + "\n"


def write_api_page(path: str | os.PathLike[str] = "docs/api.md") -> Path:
    """Write :func:`api_page` to ``path`` (atomically)."""
    out = Path(path)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(api_page(), encoding="utf-8")
    tmp.replace(out)
    return out
