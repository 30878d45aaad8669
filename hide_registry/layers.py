"""Known layer types and how to turn a layer into an artifact and back.

A manifest names its ``layer_type`` (``"hide.planner.mvprop"``, ``"hide.controller.ddpg"``); only the
types listed here, those added with :func:`register_layer_type`, and those that an *installed package*
declares in the entry-point group :data:`ENTRY_POINT_GROUP` (``hide.layers``) can be built. A class
path written in a manifest is never imported — a manifest is data, not code: the entry point's name
must equal the layer type, and its target is taken from the installed package's metadata.

Plugins (bring-your-own layers, ``docs/bring-your-own.md``): a package declares

.. code-block:: toml

    [project.entry-points."hide.layers"]
    "mypkg.controller.mlp" = "mypkg.layers:MyController"

Entry points are read lazily, the first time an unknown layer type is asked for. A layer of a plugin
type is exported with a ``plugin`` record in its manifest (``package``, ``version``, ``entry_point``);
loading it refuses with the ``pip install`` line when that package is missing and warns
(:class:`PluginVersionWarning`) when the installed version differs. Weights stay safetensors.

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
import warnings
from importlib import metadata
from typing import Any

import torch
from torch import nn

from hide.artifact import Artifact, ArtifactError, make_manifest
from hide.interface import InterfaceSpec

# layer_type -> "module:attribute"; imported lazily so that the CLI starts fast and a missing optional
# piece only fails when it is actually needed.
_BUILTIN: dict[str, str] = {
    "hide.planner.mvprop": "hide.planners.planner:HiDePlanner",
    "hide.controller.ddpg": "hide.controllers.ddpg:Controller",
    "hide.planner.classical": "hide.planners.classical:ClassicalPlanner",
    "hide.planner.hac": "hide.planners.flat:FlatPlanner",
    "hide.planner.mvprop3d": "hide.planners.planner3d:HiDePlanner3D",
    "hide.planner.classical3d": "hide.planners.classical3d:ClassicalPlanner3D",
    "hide.controller.scripted_pusher": "hide.agents.arm.scripted:PusherController",
    "hide.controller.joint_pd": "hide.controllers.joint_pd:JointPDController",
}
LAYER_TYPES: dict[str, type[nn.Module]] = {}
ENTRY_POINT_GROUP = "hide.layers"
"""Entry-point group of plugin layer types: name = the layer type, value = ``module:Class``."""
CONFIG_KEY = "hide.config"
"""``__metadata__`` key sealing a weightless layer's config (JSON) into its weights file, so that the file's
sha256 identifies the layer (a classical planner or the scripted pusher: the config is the whole layer)."""


class PluginVersionWarning(UserWarning):
    """A layer was exported with another version of its plugin package than the one installed."""


def register_layer_type(layer_type: str, cls: type[nn.Module]) -> None:
    """Make ``layer_type`` buildable as ``cls`` (scripts and tests; the built-ins and installed plugins are
    found without it). A layer of a type registered here, whose class no installed package provides,
    loads only where the same registration runs."""
    if not isinstance(layer_type, str) or not layer_type:
        raise ValueError(f"layer_type must be a non-empty string, got {layer_type!r}")
    LAYER_TYPES[layer_type] = cls


def plugin_entry_points() -> dict[str, metadata.EntryPoint]:
    """The installed packages' ``hide.layers`` entry points by layer type (read anew on every call)."""
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)  # first on sys.path wins, as for imports
    return found


def known_layer_types() -> list[str]:
    """Every layer type this installation can build (built-in, registered, and installed plugins)."""
    return sorted(set(_BUILTIN) | set(LAYER_TYPES) | set(plugin_entry_points()))


PLUGIN_SOURCES: dict[type, dict[str, str | None]] = {}
"""Classes loaded from entry points → their package, version and entry point (for manifests)."""


def _entry_point_package(ep: metadata.EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    return (dist.metadata["Name"], dist.version) if dist is not None else (None, None)


def _load_plugin(layer_type: str, ep: metadata.EntryPoint) -> type[nn.Module]:
    package, version = _entry_point_package(ep)
    origin = f"entry point {ep.name!r} = {ep.value!r} of package {package or '?'} {version or ''}".rstrip()
    try:
        cls = ep.load()
    except Exception as exc:  # a broken plugin must not take the CLI or the server down
        raise ArtifactError(f"layer type {layer_type!r}: {origin} failed to import: "
                            f"{type(exc).__name__}: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, nn.Module)):
        raise ArtifactError(f"layer type {layer_type!r}: {origin} is {cls!r}, not an nn.Module subclass")
    if getattr(cls, "LAYER_TYPE", None) != layer_type:
        raise ArtifactError(f"layer type {layer_type!r}: {origin} names {cls.__name__}, whose LAYER_TYPE is "
                            f"{getattr(cls, 'LAYER_TYPE', None)!r}; the entry point's name must equal it")
    PLUGIN_SOURCES[cls] = {"package": package, "version": version, "entry_point": ep.value}
    return cls


def layer_class(layer_type: str) -> type[nn.Module]:
    """The class for a known ``layer_type``; :class:`ArtifactError` for unknown ones.

    Never imports a name taken from a manifest: only the built-in table, registered types and the
    entry points of installed packages (looked up only when the first two do not know the type) count.
    """
    if layer_type in LAYER_TYPES:
        return LAYER_TYPES[layer_type]
    if layer_type not in _BUILTIN:
        ep = plugin_entry_points().get(layer_type)
        if ep is None:
            raise ArtifactError(f"unknown layer type {layer_type!r}; this hide can build: "
                                f"{', '.join(known_layer_types())} (a plugin package declares more in the "
                                f"{ENTRY_POINT_GROUP!r} entry-point group; is it installed?)")
        cls = _load_plugin(layer_type, ep)
        LAYER_TYPES[layer_type] = cls
        return cls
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


def plugin_record(cls: type) -> dict[str, str] | None:
    """The manifest's ``plugin`` record for a layer class: the installed package that provides it, its
    version and the entry point; ``None`` for built-in types and classes no installed package declares."""
    layer_type = getattr(cls, "LAYER_TYPE", None)
    if layer_type in _BUILTIN:
        return None
    source = PLUGIN_SOURCES.get(cls)
    if source is None:
        ep = plugin_entry_points().get(layer_type)
        if ep is None or ep.value != f"{cls.__module__}:{cls.__qualname__}":
            return None
        package, version = _entry_point_package(ep)
        source = {"package": package, "version": version, "entry_point": ep.value}
    if not source.get("package") or not source.get("version"):
        return None
    return {k: str(v) for k, v in source.items()}


def check_plugin(manifest: dict[str, Any], source: str) -> None:
    """Refuse a plugin layer whose package is not installed (naming the ``pip install``), warn with
    :class:`PluginVersionWarning` when the installed version differs from the exporting one."""
    plugin = manifest.get("plugin")
    if not plugin:
        return
    if not isinstance(plugin, dict) or not isinstance(plugin.get("package"), str) \
            or not isinstance(plugin.get("version"), str):
        raise ArtifactError(f"{source}: manifest field 'plugin' must be an object with string 'package' and "
                            f"'version', got {plugin!r}")
    package, wanted = plugin["package"], plugin["version"]
    try:
        installed = metadata.version(package)
    except metadata.PackageNotFoundError:
        raise ArtifactError(f"{source}: layer type {manifest.get('layer_type')!r} comes from the package "
                            f"{package} {wanted}, which is not installed; install it with "
                            f"pip install '{package}=={wanted}' (weights load as safetensors; the code "
                            "comes from the package)") from None
    if installed != wanted:
        warnings.warn(f"{source}: exported with {package} {wanted}, but {package} {installed} is installed; "
                      f"the layer may behave differently (pip install '{package}=={wanted}' to match)",
                      PluginVersionWarning, stacklevel=3)


def layer_interface(layer: nn.Module) -> InterfaceSpec:
    """The layer's :class:`InterfaceSpec`, checked to be one."""
    spec = layer.interface()
    if not isinstance(spec, InterfaceSpec):
        raise ArtifactError(f"{type(layer).__name__}.interface() returned {type(spec).__name__}, "
                            "not an InterfaceSpec")
    return spec


def export_layer(layer: nn.Module, *, name: str = "", training: dict[str, Any] | None = None,
                 results: dict[str, Any] | None = None) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The (tensors, manifest) pair that :func:`~hide.artifact.save_artifact` or
    :meth:`~hide.registry.Registry.publish` writes for ``layer``.

    ``training`` should hold the training config, seed, env steps and wall-clock; ``results`` the eval.
    A plugin layer's manifest also names its package and version (:func:`plugin_record`).
    """
    layer_type = getattr(type(layer), "LAYER_TYPE", None)
    if not isinstance(layer_type, str):
        raise ArtifactError(f"{type(layer).__name__} has no LAYER_TYPE class attribute")
    spec = layer_interface(layer)
    tensors = {k: v.detach().cpu() for k, v in layer.state_dict().items()}
    plugin = plugin_record(type(layer))
    manifest = make_manifest(kind=spec.kind, name=name, layer_type=layer_type,
                             config=layer.config.to_dict(), interface=spec.to_dict(),
                             training=training, results=results, **({"plugin": plugin} if plugin else {}))
    return tensors, manifest


def load_state_strict(layer: nn.Module, tensors: dict[str, torch.Tensor], source: str = "artifact") -> None:
    """``load_state_dict`` with exact keys and shapes; the error names each missing/extra/mis-shaped key."""
    problems = _shape_problems(layer.state_dict(), tensors)
    if problems:
        raise ArtifactError(f"{source}: weights do not fit {type(layer).__name__} built from its config "
                            f"({'; '.join(problems)})")
    layer.load_state_dict(tensors, strict=True)


def _shape_problems(expected: dict[str, Any], tensors: dict[str, torch.Tensor]) -> list[str]:
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    shapes = sorted(f"{k} {list(tensors[k].shape)} vs {list(expected[k].shape)}" for k in expected
                    if k in tensors and tuple(tensors[k].shape) != tuple(expected[k].shape))
    return [p for p in (f"missing: {', '.join(missing)}" if missing else "",
                        f"unexpected: {', '.join(extra)}" if extra else "",
                        f"shape (artifact vs layer): {'; '.join(shapes)}" if shapes else "") if p]


def _check_shapes_before_building(cls: type[nn.Module], config: dict[str, Any], artifact: Artifact,
                                  source: str) -> None:
    """Build ``cls`` on torch's ``meta`` device (shapes only, no memory) and compare its tensors with the
    artifact's: a config asking for more than the weights hold is refused before anything is allocated.

    A class whose constructor cannot run on ``meta`` (a plugin that copies data while building) skips
    this check; its real build is then checked by :func:`load_state_strict` as before.
    """
    try:
        with torch.device("meta"):
            probe = construct(cls, config)
    except ArtifactError:
        raise
    except (TypeError, ValueError, KeyError) as exc:  # a config the class rejects: say which artifact and why
        raise ArtifactError(f"{source}: cannot build {cls.__name__} from its config: {exc}") from exc
    except Exception:  # e.g. NotImplementedError / RuntimeError from an operation without a meta kernel
        return
    problems = _shape_problems(probe.state_dict(), artifact.tensors)
    if problems:
        raise ArtifactError(f"{source}: weights do not fit {cls.__name__} built from its config "
                            f"({'; '.join(problems)})")


def build_layer(artifact: Artifact) -> nn.Module:
    """The layer an artifact describes, with its weights loaded strictly, in eval mode.

    Verifies the manifest against the layer its config builds: the class is built first on torch's
    ``meta`` device (no memory), so a config that asks for more than the weights hold (``hidden:
    20000``) is refused before anything is allocated; then the real layer's ``LAYER_TYPE``, kind and
    :meth:`interface` must equal what the manifest declares (a controller's weights published as a
    planner, or ``interface: "x"``, are refused).
    """
    manifest = artifact.manifest
    source = str(artifact.path or f"{manifest.get('kind')}/{manifest.get('name')}")
    if manifest["kind"] not in ("planner", "controller"):
        raise ArtifactError(f"{manifest['kind']} artifacts are not layers; load agents with "
                            "hide.composer.load_agent")
    if not isinstance(manifest.get("layer_type"), str):
        raise ArtifactError(f"{source}: layer_type must be a string, got {manifest.get('layer_type')!r}")
    check_plugin(manifest, source)
    cls = layer_class(manifest["layer_type"])
    config = manifest.get("config")
    if not isinstance(config, dict):
        raise ArtifactError(f"{source}: config must be a JSON object, got {type(config).__name__}")
    _check_shapes_before_building(cls, config, artifact, source)
    sealed = artifact.metadata.get(CONFIG_KEY)
    if sealed is not None and json.loads(sealed) != config:
        raise ArtifactError(f"{source}: the manifest's config differs from the one sealed in its weights file "
                            f"({CONFIG_KEY}); the manifest was edited")
    try:
        layer = construct(cls, config)
    except ArtifactError:
        raise
    except Exception as exc:  # a config the class rejects: say which artifact and why
        raise ArtifactError(f"{source}: cannot build {cls.__name__} from its config: {exc}") from exc
    load_state_strict(layer, artifact.tensors, source)
    layer.eval()
    check_declared_interface(layer, manifest, source)
    return layer


def check_declared_interface(layer: nn.Module, manifest: dict[str, Any], source: str) -> None:
    """The manifest's kind and ``interface`` must be exactly what ``layer`` declares (ArtifactError if not)."""
    spec = layer_interface(layer)
    if spec.kind != manifest["kind"]:
        raise ArtifactError(f"{source}: the manifest says kind {manifest['kind']!r} but its layer "
                            f"({manifest['layer_type']}) is a {spec.kind}")
    declared = manifest.get("interface")
    built = json.loads(json.dumps(spec.to_dict()))  # tuples -> lists, as in the manifest
    if declared != built:
        if not isinstance(declared, dict):
            raise ArtifactError(f"{source}: interface must be the layer's interface object, got {declared!r:.80}")
        diff = sorted(k for k in set(declared) | set(built) if declared.get(k) != built.get(k))
        raise ArtifactError(f"{source}: the manifest's interface differs from the one its layer declares "
                            f"(fields: {', '.join(diff)})")


def sealed_config(layer: nn.Module) -> dict[str, str]:
    """The weights-file metadata that seals a **weightless** layer's config (empty for layers with weights,
    whose tensors identify them)."""
    if layer.state_dict():
        return {}
    return {CONFIG_KEY: json.dumps(layer.config.to_dict(), sort_keys=True)}
