"""The reacher's layers as the registry holds them: how to publish them, under which names.

* ``planner/reacher3d`` — :class:`hide.planners.planner3d.HiDePlanner3D` trained with the reacher
  (``hide.training.reacher3d``), published only when a run reached something;
* ``planner/reacher3d-init`` — the same network at its initialisation (the untrained baseline);
* ``planner/shortest-path-3d`` — :class:`hide.planners.classical3d.ClassicalPlanner3D`, Dijkstra + line of sight;
* ``planner/direct-3d`` — the straight line (no planner);
* ``controller/reacher3d-pd`` — :class:`hide.controllers.joint_pd.JointPDController`.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from hide.layers import export_layer, sealed_config
from hide.registry import Registry
from hide.store import Resolved


def baseline_layers(seed: int = 0) -> dict[tuple[str, str], nn.Module]:
    """``{(kind, name): layer}`` of the reacher's weightless baselines and the untrained planner."""
    from hide.controllers.joint_pd import JointPDController
    from hide.planners.classical3d import Classical3DConfig, ClassicalPlanner3D
    from hide.planners.planner3d import HiDePlanner3D, Planner3DConfig

    torch.manual_seed(seed)
    pd = JointPDController()
    horizon = pd.config.horizon
    return {
        ("planner", "reacher3d-init"): HiDePlanner3D(Planner3DConfig(horizon=horizon)),
        ("planner", "shortest-path-3d"): ClassicalPlanner3D(Classical3DConfig(horizon=horizon)),
        ("planner", "direct-3d"): ClassicalPlanner3D(Classical3DConfig(method="direct", horizon=horizon)),
        ("controller", "reacher3d-pd"): pd,
    }


def publish(registry: Registry, kind: str, name: str, layer: nn.Module, *, training: dict[str, Any] | None = None,
            results: dict[str, Any] | None = None) -> Resolved:
    """Publish ``layer`` as a new version of ``kind/name`` (a weightless layer's config sealed in its file)."""
    tensors, manifest = export_layer(layer, name=name, training=training or {}, results=results)
    return registry.publish(kind, name, tensors, manifest, metadata=sealed_config(layer))
