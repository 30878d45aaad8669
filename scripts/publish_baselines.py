"""Publish the baseline layers into a registry (default: the bundled ``models/``).

    python scripts/publish_baselines.py [--registry DIR]

* classical planners (no weights): ``planner/shortest-path``, ``planner/rrt``, ``planner/rrt-s`` (RRT with a
  1 m safety margin), ``planner/direct`` (the subgoal is the goal, cut to 10 m: the ball's and the ant's
  controllers declare subgoal bounds of ±10 m);
* the learned planners at initialisation: ``planner/ball-init`` and ``planner/ant-init``, versions 1, 2, 3 =
  torch seeds 0, 1, 2, each with the config of the published ``planner/ball@1`` / ``planner/ant@3``;
* ``controller/arm-pusher``: the hand-written pusher (``agents/arm/scripted.py``) as a controller layer.

Idempotent: a layer whose config (and, for the initialised planners, seed) is already published is skipped.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import torch

COMMAND = "python scripts/publish_baselines.py"
CLASSICAL = {
    "shortest-path": {"method": "shortest_path", "radius_px": 12.0},
    "rrt": {"method": "rrt", "radius_px": 12.0},
    "rrt-s": {"method": "rrt", "radius_px": 12.0, "margin": 1.0},
    "direct": {"method": "direct", "radius_px": 10.0},
}
INIT_FROM = {"ball-init": "planner/ball@1", "ant-init": "planner/ant@3"}
INIT_SEEDS = (0, 1, 2)


def _published(registry: Any, kind: str, name: str) -> list[dict[str, Any]]:
    return [registry.load(f"{kind}/{name}@{v}").manifest for v in registry.versions(kind, name)]


def _publish(registry: Any, layer: Any, name: str, training: dict[str, Any]) -> None:
    from hide.layers import export_layer, sealed_config

    kind = layer.interface().kind
    config = layer.config.to_dict()
    for manifest in _published(registry, kind, name):
        # compared as read back today: a field added to the config class since (at its default) is no change
        published = type(layer.config).from_dict(manifest["config"]).to_dict()
        if published == config and manifest.get("training", {}).get("seed") == training.get("seed"):
            print(f"{kind}/{name}@{manifest['version']}: already published")
            return
    tensors, manifest = export_layer(layer, name=name, training=training)
    resolved = registry.publish(kind, name, tensors, manifest, metadata=sealed_config(layer))
    print(f"published {resolved.ref}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--registry", type=Path, default=None, help="registry root (default: the bundled models/)")
    args = parser.parse_args(argv)

    from hide.agents.arm.scripted import PusherConfig, PusherController
    from hide.planners.classical import ClassicalConfig, ClassicalPlanner
    from hide.planners.planner import HiDePlanner, PlannerConfig
    from hide.registry import Registry

    registry = Registry(args.registry)
    for name, config in CLASSICAL.items():
        _publish(registry, ClassicalPlanner(ClassicalConfig(**config)), name,
                 {"trained": False, "command": COMMAND, "note": "classical planner: no learned weights"})
    for name, source in INIT_FROM.items():
        config = PlannerConfig.from_dict(registry.load(source).manifest["config"])
        for seed in INIT_SEEDS:
            torch.manual_seed(seed)
            _publish(registry, HiDePlanner(config), name,
                     {"trained": False, "seed": seed, "config_from": source, "command": COMMAND,
                      "note": f"{source}'s config at initialisation (torch.manual_seed({seed})), no training"})
    _publish(registry, PusherController(PusherConfig()), "arm-pusher",
             {"trained": False, "command": COMMAND, "note": "the hand-written pusher of agents/arm/scripted.py"})


if __name__ == "__main__":
    main()
