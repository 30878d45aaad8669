"""Known layer types and how to turn a layer into an artifact and back.

A manifest names its ``layer_type`` (``"hide.planner.mvprop"``, ``"hide.controller.ddpg"``); only the
types listed here (or added with :func:`register_layer_type`) can be built. A class path written in a
manifest is never imported — a manifest is data, not code.

The layer protocol (``docs/architecture.md``): an ``nn.Module`` with a ``LAYER_TYPE`` class attribute,
a frozen ``config`` dataclass with ``to_dict()``/``from_dict()``, ``interface() -> InterfaceSpec`` and a
float32 ``state_dict()``. The class is rebuilt with ``cls.from_config(dict)`` when it has one, else
``cls(ConfigClass.from_dict(dict))`` where ``ConfigClass`` is ``cls.CONFIG_CLASS`` / ``cls.config_class``
or the annotation of the constructor's first parameter.
"""

from __future__ import annotations

import importlib
import inspect
import json
import typing
from typing import Any

import torch
from torch import nn

from hide_registry.artifact import Artifact, ArtifactError, make_manifest
from hide_registry.interface import InterfaceSpec

# layer_type -> "module:attribute"; imported lazily so that the CLI starts fast and a missing optional
# piece only fails when it is actually needed.
_BUILTIN: dict[str, str] = {
    "hide.planner.mvprop": "planners.planner:HiDePlanner",
    "hide.controller.ddpg": "controllers.ddpg:Controller",
    "hide.planner.classical": "planners.classical:ClassicalPlanner",
    "hide.controller.scripted_pusher": "agents.arm.scripted:PusherController",
}
LAYER_TYPES: dict[str, type[nn.Module]] = {}
CONFIG_KEY = "hide.config"
"""``__metadata__`` key sealing a weightless layer's config (JSON) into its weights file, so that the file's
sha256 identifies the layer (a classical planner or the scripted pusher: the config is the whole layer)."""


def register_layer_type(layer_type: str, cls: type[nn.Module]) -> None:
    """Make ``layer_type`` buildable as ``cls`` (plugins and tests; the built-ins are known already)."""
    if not isinstance(layer_type, str) or not layer_type:
        raise ValueError(f"layer_type must be a non-empty string, got {layer_type!r}")
    LAYER_TYPES[layer_type] = cls


def known_layer_types() -> list[str]:
    """Every layer type this installation can build."""
    return sorted(set(_BUILTIN) | set(LAYER_TYPES))


def layer_class(layer_type: str) -> type[nn.Module]:
    """The class for a known ``layer_type``; :class:`ArtifactError` for unknown ones.

    Never imports a name taken from a manifest: only the built-in table and registered types count.
    """
    if layer_type in LAYER_TYPES:
        return LAYER_TYPES[layer_type]
    if layer_type not in _BUILTIN:
        raise ArtifactError(f"unknown layer type {layer_type!r}; this hide can build: "
                            f"{', '.join(known_layer_types())}")
    module_name, attr = _BUILTIN[layer_type].split(":")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ArtifactError(f"layer type {layer_type!r} needs {_BUILTIN[layer_type]}, which is not "
                            f"available: {exc}") from exc
    LAYER_TYPES[layer_type] = cls
    return cls


def _config_class(cls: type) -> type | None:
    for attr in ("CONFIG_CLASS", "config_class", "Config"):
        if isinstance(getattr(cls, attr, None), type):
            return getattr(cls, attr)
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # unresolvable forward references: fall through to the error below
        hints = {}
    params = [p for p in inspect.signature(cls.__init__).parameters.values() if p.name != "self"]
    if not params:
        return None
    hint = hints.get(params[0].name)
    # `config: PlannerConfig | None = None` → the non-None member of the union
    candidates = [hint] if isinstance(hint, type) else [a for a in typing.get_args(hint) if a is not type(None)]
    found = [c for c in candidates if isinstance(c, type) and hasattr(c, "from_dict")]
    return found[0] if len(found) == 1 else None


def construct(cls: type[nn.Module], config: dict[str, Any]) -> nn.Module:
    """Build ``cls`` from its config dict, following the protocol described in the module docstring."""
    if hasattr(cls, "from_config"):
        return cls.from_config(config)
    config_cls = _config_class(cls)
    if config_cls is None or not hasattr(config_cls, "from_dict"):
        raise ArtifactError(f"{cls.__name__} has neither from_config() nor a config class with from_dict()")
    return cls(config_cls.from_dict(config))


def layer_interface(layer: nn.Module) -> InterfaceSpec:
    """The layer's :class:`InterfaceSpec`, checked to be one."""
    spec = layer.interface()
    if not isinstance(spec, InterfaceSpec):
        raise ArtifactError(f"{type(layer).__name__}.interface() returned {type(spec).__name__}, "
                            "not an InterfaceSpec")
    return spec


def export_layer(layer: nn.Module, *, name: str = "", training: dict[str, Any] | None = None,
                 results: dict[str, Any] | None = None) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The (tensors, manifest) pair that :func:`~hide_registry.artifact.save_artifact` or
    :meth:`~hide_registry.store.Registry.publish` writes for ``layer``.

    ``training`` should hold the training config, seed, env steps and wall-clock; ``results`` the eval.
    """
    layer_type = getattr(type(layer), "LAYER_TYPE", None)
    if not isinstance(layer_type, str):
        raise ArtifactError(f"{type(layer).__name__} has no LAYER_TYPE class attribute")
    spec = layer_interface(layer)
    tensors = {k: v.detach().cpu() for k, v in layer.state_dict().items()}
    manifest = make_manifest(kind=spec.kind, name=name, layer_type=layer_type,
                             config=layer.config.to_dict(), interface=spec.to_dict(),
                             training=training, results=results)
    return tensors, manifest


def load_state_strict(layer: nn.Module, tensors: dict[str, torch.Tensor], source: str = "artifact") -> None:
    """``load_state_dict`` with exact keys and shapes; the error names each missing/extra/mis-shaped key."""
    expected = layer.state_dict()
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    shapes = sorted(f"{k} {list(tensors[k].shape)} vs {list(expected[k].shape)}" for k in expected
                    if k in tensors and tuple(tensors[k].shape) != tuple(expected[k].shape))
    if missing or extra or shapes:
        parts = [f"missing: {', '.join(missing)}" if missing else "",
                 f"unexpected: {', '.join(extra)}" if extra else "",
                 f"shape (artifact vs layer): {'; '.join(shapes)}" if shapes else ""]
        raise ArtifactError(f"{source}: weights do not fit {type(layer).__name__} built from its config "
                            f"({'; '.join(p for p in parts if p)})")
    layer.load_state_dict(tensors, strict=True)


def build_layer(artifact: Artifact) -> nn.Module:
    """The layer an artifact describes, with its weights loaded strictly, in eval mode."""
    manifest = artifact.manifest
    if manifest["kind"] not in ("planner", "controller"):
        raise ArtifactError(f"{manifest['kind']} artifacts are not layers; load agents with "
                            "hide_registry.composer.load_agent")
    cls = layer_class(manifest["layer_type"])
    source = str(artifact.path or f"{manifest['kind']}/{manifest['name']}")
    try:
        layer = construct(cls, manifest["config"])
    except ArtifactError:
        raise
    except Exception as exc:  # a config the class rejects: say which artifact and why
        raise ArtifactError(f"{source}: cannot build {cls.__name__} from its config: {exc}") from exc
    sealed = artifact.metadata.get(CONFIG_KEY)
    if sealed is not None and json.loads(sealed) != manifest["config"]:
        raise ArtifactError(f"{source}: the manifest's config differs from the one sealed in its weights file "
                            f"({CONFIG_KEY}); the manifest was edited")
    load_state_strict(layer, artifact.tensors, source)
    layer.eval()
    return layer


def sealed_config(layer: nn.Module) -> dict[str, str]:
    """The weights-file metadata that seals a **weightless** layer's config (empty for layers with weights,
    whose tensors identify them)."""
    if layer.state_dict():
        return {}
    return {CONFIG_KEY: json.dumps(layer.config.to_dict(), sort_keys=True)}
