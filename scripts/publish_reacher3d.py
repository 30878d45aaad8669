"""Publish the 3-DoF reacher's baseline layers into a registry (default: the bundled ``models/``).

    python scripts/publish_reacher3d.py [--registry DIR]

``planner/shortest-path-3d`` (26-connected Dijkstra + line of sight), ``planner/direct-3d`` (the straight line),
``planner/reacher3d-init`` (the 3-D HiDe planner at initialisation, torch seed 0) and ``controller/reacher3d-pd``
(a joint PD law) from :func:`hide.reacher3d_layers.baseline_layers`, composed into ``agent/shortest-path-3d-pd``,
``agent/direct-3d-pd`` and ``agent/reacher3d-init-pd``. Idempotent: what is published already is skipped.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COMMAND = "python scripts/publish_reacher3d.py"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--registry", type=Path, default=None, help="registry root (default: the bundled models/)")
    args = parser.parse_args(argv)

    from hide.composer import compose
    from hide.reacher3d_layers import baseline_layers, publish
    from hide.registry import Registry

    registry = Registry(args.registry)
    for (kind, name), layer in baseline_layers(seed=0).items():
        config = json.loads(json.dumps(layer.config.to_dict()))
        if any(registry.load(f"{kind}/{name}@{v}").manifest["config"] == config for v in registry.versions(kind, name)):
            print(f"{kind}/{name}: already published")
            continue
        resolved = publish(registry, kind, name, layer, training={
            "trained": False, "seed": 0, "command": COMMAND,
            "note": "a 3-DoF reacher baseline (hide_registry/reacher3d_layers.py), no training"})
        print(f"published {resolved.ref}")
    for planner in ("shortest-path-3d", "direct-3d", "reacher3d-init"):
        name = f"{planner}-pd"
        if registry.versions("agent", name):
            print(f"agent/{name}: already composed")
            continue
        result = compose(registry, f"planner/{planner}", "controller/reacher3d-pd", name=name)
        if not result.ok:
            raise SystemExit(f"agent/{name} does not compose: {[m.to_dict() for m in result.mismatches]}")
        print(f"composed {result.agent.ref}")


if __name__ == "__main__":
    main()
