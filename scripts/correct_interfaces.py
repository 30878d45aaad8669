"""Publish corrected interfaces of the bundled layers as NEW versions (same weights, same sha256).

Versions are immutable, so a manifest whose interface was wrong is corrected by publishing the same
weights again with a corrected ``config``: the interface is rebuilt by the layer's own ``interface()``
from that config (never edited as JSON), the weights file is re-encoded and must hash exactly as before,
and the new version gets the ``stable`` alias (what bare references resolve to). Agents keep their
``stable`` at the versions published until now. Idempotent: a correction already published is skipped.

    .venv/bin/python scripts/correct_interfaces.py [--registry models]

What is corrected, and from what (``docs/composition.md``, "The interfaces, audited"):

- ``controller/arm``: trained subgoal box ±``training.config.max_displacement`` (0.08 m; the manifest said
  ±0.1 = 1.25 × that), the table's free floor past the grid (12.5 cm, ``hide.agents.arm.push_env.TABLE_SIZE``);
- ``controller/ball``, ``controller/ant`` (HAC): trained subgoal box = their co-trained planner's
  (its window's reach, ±18 m), the task's 4 m cells, the body's footprint radius
  (``hide.agents.bodies``); the ant also its measured reach: the 90th percentile of the subgoal distances its
  co-trained planner hands it on the complex suite it was trained on (its training layout and the
  backward/flipped/rotated variants, 40 episodes from seed 2000; ``results/compose/subgoal-distances-complex.json``);
- ``planner/ball``: learned its body's reach and clearance (99.0 % of the 500 complex random layouts with
  its ball, no adapter); ``planner/ant``: learned its body's reach (it defines it), not its clearance
  (a 1 m clearance cut the ant's flips 14 → 2 in 360 validation episodes,
  ``results/ant-clearance-validation-*.json``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

from hide.artifact import WEIGHTS, write_manifest
from hide.layers import construct, export_layer, layer_class, load_state_strict
from hide.refs import STABLE, Ref
from hide.registry import Registry
from hide.store import Resolved

REPO = Path(__file__).resolve().parents[1]
DISTANCES = REPO / "results" / "compose" / "subgoal-distances-complex.json"


def co_trained_planner(reg: Registry, controller: Resolved) -> Resolved:
    """The planner version trained in the same run as ``controller`` (same training command)."""
    command = controller.manifest["training"].get("command")
    for entry in reg.list("planner"):
        for version in entry.versions:
            p = reg.resolve(Ref("planner", entry.name, version))
            if command and p.manifest["training"].get("command") == command:
                return p
    raise SystemExit(f"no planner shares {controller.ref}'s training command {command!r}")


def measured_reach(agent: str) -> tuple[float, dict[str, Any]]:
    """The 90th percentile subgoal distance ``scripts/subgoal_distances.py`` measured for ``agent``."""
    record = json.loads(DISTANCES.read_text())
    row = next(r for r in record["agents"] if r["agent"] == agent)
    return round(float(row["percentiles_m"]["90"]), 1), {"command": record["command"], "agent": agent,
                                                          "percentiles_m": row["percentiles_m"]}


def corrections(reg: Registry) -> list[tuple[str, dict[str, Any], str]]:
    """(ref, config changes, why) for each layer whose published interface is not what it was trained on."""
    from hide.agents.arm.push_env import TABLE_SIZE
    from hide.agents.arm.table import CELL_SIZE, GRID_CELLS
    from hide.agents.bodies import get_body

    out: list[tuple[str, dict[str, Any], str]] = []
    arm = reg.resolve("controller/arm@3")
    d = float(arm.manifest["training"]["config"]["max_displacement"])
    out.append(("controller/arm@3", {"goal_bounds": [[-d, d], [-d, d]],
                                     "free_margin": round((TABLE_SIZE[0] - GRID_CELLS * CELL_SIZE) / 2, 6)},
                f"trained on subgoals drawn in ±{d:g} m (training.config.max_displacement), not the ±{1.25 * d:g} "
                "declared; the table has 12.5 cm of free floor past its 9 x 9 grid (TABLE_SIZE)"))
    reach, evidence = measured_reach("agent/ant-ant@3")
    for ref, extra, why in (
            ("controller/ball@1", {}, ""),
            ("controller/ant@3", {"reach": reach},
             f"; reach {reach:g} m: the 90th percentile distance of the subgoals its co-trained planner hands it "
             f"on its training maze ({evidence['command']}: {evidence['percentiles_m']})")):
        c = reg.resolve(ref)
        p = co_trained_planner(reg, c)
        bounds = p.manifest["interface"]["subgoal"]["bounds"]
        body = get_body(c.manifest["config"]["body"])
        out.append((ref, {"goal_bounds": bounds, "cell_size": p.manifest["interface"]["grid"]["cell_size"],
                          "footprint_radius": round(body.footprint_radius, 3), **extra},
                    f"HAC: trained on the subgoals of its co-trained {p.ref} (box {bounds}), in "
                    f"{p.manifest['interface']['grid']['cell_size']:g} m cells; the {body.name}'s footprint radius "
                    f"{body.footprint_radius:.3f} m (hide.agents.bodies){why}"))
    out.append(("planner/ball@1", {"learned": ["clearance", "reach"]},
                "trained jointly with the ball (HAC: its controller's failures train it): it reaches 99.0 % of the "
                "500 complex random layouts with the ball and no adapter (results.sets.complex/random)"))
    out.append(("planner/ant@3", {"learned": ["reach"]},
                "trained jointly with the ant: its subgoals define the ant controller's reach; not its clearance "
                "(a 1 m clearance cut flips 14 -> 2 in 360 validation episodes, "
                "results/ant-clearance-validation-*.json)"))
    return out


def republish(reg: Registry, ref: str, changes: dict[str, Any], why: str) -> Resolved:
    """Publish ``ref``'s weights again with ``changes`` in its config; stable → the new version."""
    src_res = reg.resolve(ref)
    src = reg.load(src_res.ref)
    config = {**src.manifest["config"], **changes}
    for version in reg.versions(src_res.kind, src_res.name):  # already published: nothing to do
        other = reg.resolve(Ref(src_res.kind, src_res.name, version))
        if other.sha256 == src.sha256 and other.manifest.get("corrects", {}).get("from") == str(src_res.ref):
            print(f"{ref}: already corrected as {other.ref}")
            return other
    layer = construct(layer_class(src.manifest["layer_type"]), config)
    load_state_strict(layer, src.tensors, str(src_res.ref))
    _, manifest = export_layer(layer, name=src_res.name, training=src.manifest.get("training"),
                               results=src.manifest.get("results"))
    changed = {k: [src.manifest["config"].get(k), manifest["config"].get(k)] for k in changes}
    manifest.update(tensors=src.manifest["tensors"], sha256=src.sha256,
                    corrects={"from": str(src_res.ref), "changed": changed, "why": why})
    with tempfile.TemporaryDirectory() as tmp, reg.keep_stable(src_res.kind, src_res.name):
        # The weights bytes are copied, not re-encoded: safetensors orders __metadata__ differently per
        # process, so only a copy keeps the sha256 that agents and users recorded.
        stage = Path(tmp) / f"{src_res.kind}-{src_res.name}"
        stage.mkdir()
        shutil.copyfile(src_res.path / WEIGHTS, stage / WEIGHTS)
        write_manifest(stage, manifest)
        new = reg.import_artifact(stage)
    assert new.sha256 == src.sha256, (new.sha256, src.sha256)
    reg.alias(new.ref, STABLE)
    print(f"{ref} -> {new.ref} (sha256 {new.sha256[:12]}, stable): {', '.join(changed)}")
    return new


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--registry", type=Path, default=None, help="registry root (default: the project's models/)")
    args = ap.parse_args()
    reg = Registry(args.registry)
    for entry in reg.list("agent"):  # agents: stable stays at what a bare reference meant until now
        print(f"agent/{entry.name}@stable = {reg.pin_stable('agent', entry.name)}")
    for ref, changes, why in corrections(reg):
        republish(reg, ref, changes, why)


if __name__ == "__main__":
    main()
