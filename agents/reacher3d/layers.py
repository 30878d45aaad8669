"""The reacher's layers as the registry holds them: how to publish them, under which names.

* ``planner/reacher3d`` — :class:`planners.planner3d.HiDePlanner3D` trained with the reacher
  (``hide_registry.training.reacher3d``), published only when a run reached something;
* ``planner/reacher3d-init`` — the same network at its initialisation (the untrained baseline);
* ``planner/shortest-path-3d`` — :class:`planners.classical3d.ClassicalPlanner3D`, Dijkstra + line of sight;
* ``planner/direct-3d`` — the straight line (no planner);
* ``controller/reacher3d-pd`` — :class:`controllers.joint_pd.JointPDController`.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from hide_registry.layers import export_layer, sealed_config
from hide_registry.store import Registry, Resolved


def baseline_layers(seed: int = 0) -> dict[tuple[str, str], nn.Module]:
    """``{(kind, name): layer}`` of the reacher's weightless baselines and the untrained planner."""
    from controllers.joint_pd import JointPDController
    from planners.classical3d import Classical3DConfig, ClassicalPlanner3D
    from planners.planner3d import HiDePlanner3D, Planner3DConfig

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
