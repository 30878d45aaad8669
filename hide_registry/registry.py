"""The registry as users, the CLI and the server use it: storage that loads and verifies running pieces.

:class:`Registry` is the storage of :class:`hide.store.Store` (files, hashes, references,
aliases, atomic publishes) plus what only composition knows: how a stored planner or controller becomes an
``nn.Module`` (:mod:`hide.layers`) and a composed agent a ``HierarchicalAgent``
(:mod:`hide.composer`). The arrows run one way — this module imports the store, the layers and the
composer; none of them imports it (``docs/architecture.md``, tested by ``tests/test_import_layers.py``).

    from hide.registry import Registry

    registry = Registry()                          # $HIDE_REGISTRY, else the bundled registry
    planner = registry.load_layer("planner/ball")  # hash-checked, strict keys, never unpickled
    agent = registry.load_agent("agent/ball-ant")
    registry.verify("agent/ball-ant")              # files, sha256s, and every layer rebuilt
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hide.artifact import Artifact
from hide.refs import Ref
from hide.store import Resolved, Store

if TYPE_CHECKING:
    from torch import nn

    from hide.hierarchy import HierarchicalAgent


class Registry(Store):
    """A registry rooted at a directory whose versions load as layers and agents; an import is verified by
    rebuilding what it holds before anything is written (see :mod:`hide.store` for the storage)."""

    def load_layer(self, ref: str | Ref, kind: str | None = None) -> nn.Module:
        """The planner/controller ``nn.Module`` a reference names, weights loaded strictly."""
        from hide.layers import build_layer  # torch loads when a layer is first built

        return build_layer(self.load(ref, kind))

    def load_agent(self, ref: str | Ref) -> HierarchicalAgent:
        """The ``HierarchicalAgent`` a composed ``agent/...`` reference names (layer sha256s verified)."""
        from hide.composer import load_agent

        return load_agent(self, ref)

    def verify(self, ref: str | Ref, kind: str | None = None, *, build: bool = True) -> Resolved:
        """Check a version fully: files, sha256, schema, keys, location; with ``build`` rebuild the layer
        (strict keys); for agents, verify every referenced layer and its recorded sha256."""
        resolved, artifact = self.checked(ref, kind)
        self._verify_built(artifact, build=build)
        return resolved

    def verify_artifact(self, artifact: Artifact) -> None:
        """What an import checks beyond the files: a layer is rebuilt from its config and must declare the
        manifest's kind and interface (``hide.layers.build_layer``); an agent's layer references
        must resolve to the recorded sha256s and build."""
        self._verify_built(artifact, build=True)

    def _verify_built(self, artifact: Artifact, *, build: bool) -> None:
        if artifact.manifest["kind"] == "agent":
            from hide.composer import verify_agent

            verify_agent(self, artifact, build=build)
        elif build:
            from hide.layers import build_layer

            build_layer(artifact)
