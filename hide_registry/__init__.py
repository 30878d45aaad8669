"""hide: HiDe's planners and controllers as versioned, composable safetensors artifacts.

One namespace over the repository's folders (``docs/architecture.md``, "One namespace"): this package is
the folder ``hide_registry/`` (contracts, registry, composition, training, CLI), and its sub-packages
``hide.agents``, ``hide.planners``, ``hide.controllers``, ``hide.server`` are the folders ``agents/``,
``planners/``, ``controllers/``, ``server/`` (``setup.py`` maps them). Import them only by these names::

    from hide.agents.maze import Layout
    from hide.registry import Registry

The Python API is three calls at the top (:mod:`hide.api`): ``hide.load(ref)``, ``hide.compose(planner,
controller)`` and ``hide.evaluate(agent, mazes=...)``.
"""

if __name__ != "hide":  # one name per module: never a second copy of hide under its folder's name
    raise ImportError(f"this is the package 'hide', imported here as {__name__!r} (the folder's name, from a "
                      "checkout on sys.path); import hide instead: pip install -e . (docs/architecture.md)")

from hide.api import compose, evaluate, load


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hide")
    except PackageNotFoundError:
        return "unknown"


__version__ = _version()
__all__ = ["__version__", "compose", "evaluate", "load"]
