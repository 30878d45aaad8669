"""Optional extras: which ``pip install 'hide[EXTRA]'`` provides a module, and the error that says so.

The core install runs planners, controllers, composition, evaluation and training of the ball and the
ant. The arm (robosuite), the HTTP service and pictures/videos are extras (``pyproject.toml``).
"""

from __future__ import annotations

import importlib
from types import ModuleType

EXTRA_OF_MODULE: dict[str, str] = {
    "robosuite": "arm",
    "fastapi": "serve",
    "uvicorn": "serve",
    "httpx": "serve",
    "matplotlib": "viz",
    "imageio": "viz",
    "imageio_ffmpeg": "viz",
    "tensorboard": "tensorboard",
    "ray": "ray",
    "redis": "redis",
}
"""Top-level module → the optional extra of ``hide`` that installs it."""


class MissingExtraError(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def missing_extra_message(module: str) -> str | None:
    """``"... pip install 'hide[arm]'"`` for a module that belongs to an extra, else ``None``."""
    top = module.split(".")[0]
    extra = EXTRA_OF_MODULE.get(top)
    if extra is None:
        return None
    return f"this needs the optional dependency {top!r}: install it with  pip install 'hide[{extra}]'"


def require(module: str) -> ModuleType:
    """Import ``module``, or raise :class:`MissingExtraError` naming the extra that provides it."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        message = missing_extra_message(exc.name or module)
        if message is None:
            raise
        raise MissingExtraError(message) from exc
