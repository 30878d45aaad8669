"""Composition by interface alone, measured: for every published pair, the agent `hide compose` derives with
no flags against the hand-flagged published agent, on validation layouts (never the bundled test sets).

    .venv/bin/python scripts/compose_no_flags.py [--pairs ball-arm,ball-ant,...] [--publish]

Writes ``results/compose/no-flags.json`` and the table between the markers in ``docs/composition.md``.
``--publish`` also saves each no-flag agent as a new version of ``agent/<pair>`` with these results in
its manifest (the name's ``stable`` alias is not moved).

Validation layouts (the test sets are the bundled ``agents/data/*.maze`` files, made with other seeds):

- maze bodies, per suite (simple, complex): the suite's 4 fixed layouts (training, backward, flipped,
  rotated), 5 episodes each with episode seeds from 2000 (the test runs use seed 0), and 20 random layouts
  ``random_layouts(20, seed=7007, ...)`` of the suite's size as ``scripts/clearance_validation.py`` draws
  them (the bundled "Maze Random" set is seed 2020), one episode each from seed 2000: 80 episodes a pair;
- the arm: 30 table layouts of each random recipe (``random_table_layouts`` with the simple / complex set's
  density, seeds 7031 / 7032; the bundled sets are 3031 / 3032), one episode each from seed 2000.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from hide.stats import wilson_interval

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "results" / "compose" / "no-flags.json"
DOC = REPO / "docs" / "composition.md"
BEGIN, END = "<!-- no-flags table: begin (scripts/compose_no_flags.py) -->", "<!-- no-flags table: end -->"
PAIRS = ("ball-arm", "ball-ant", "ant-ball", "ant-ant", "ball-ball")
MAZE_VALIDATION = {"simple": dict(size=5, p_free=0.7, min_distance=5, max_steps=500),
                   "complex": dict(size=6, p_free=0.8, min_distance=6, max_steps=1000)}
TABLE_VALIDATION = {"simple": 7031, "complex": 7032}
EPISODE_SEED = 2000


def validation_sets(body: str) -> list[tuple[str, list, int, int]]:
    """(name, layouts, episodes, max_steps) of the body's validation sets."""
    if body == "arm":
        from hide.agents.arm.table import GRID_CELLS, RANDOM_SETS, random_table_layouts

        out = []
        for name, seed in TABLE_VALIDATION.items():
            spec = RANDOM_SETS[name]
            layouts = random_table_layouts(30, seed, GRID_CELLS, spec.p_free, spec.min_distance,
                                           prefix=f"table-{name}-validation")
            out.append((f"table/{name}-validation", layouts, len(layouts), 500))
        return out
    from hide.agents.generator import random_layouts
    from hide.agents.layouts import SUITES

    out = []
    for suite, spec in MAZE_VALIDATION.items():
        out.append((f"{suite}/fixed-validation", list(SUITES[suite].values()), 20, spec["max_steps"]))
        layouts = random_layouts(20, seed=7007, size=spec["size"], p_free=spec["p_free"],
                                 min_distance=spec["min_distance"])
        out.append((f"{suite}/random-validation", layouts, 20, spec["max_steps"]))
    return out


def run_sets(agent: Any, body: str, label: str) -> dict[str, dict[str, Any]]:
    from hide.hierarchy import evaluate

    out = {}
    for name, layouts, episodes, max_steps in validation_sets(body):
        r = evaluate(agent, body, layouts, episodes=episodes, seed=EPISODE_SEED, max_steps=max_steps)
        out[name] = {"episodes": r.episodes, "successes": r.successes, "success_rate": r.success_rate,
                     "causes": r.causes, "seed": EPISODE_SEED, "max_steps": max_steps,
                     "wall_clock_s": round(r.wall_clock_s, 1)}
        print(f"  {label:34s} {name:26s} {r.successes:3d}/{r.episodes} {r.causes} ({r.wall_clock_s:.0f} s)",
              flush=True)
    return out


def total(sets: dict[str, dict[str, Any]]) -> dict[str, Any]:
    n = sum(s["episodes"] for s in sets.values())
    k = sum(s["successes"] for s in sets.values())
    lo, hi = wilson_interval(k, n)
    return {"episodes": n, "successes": k, "success_rate": k / n, "wilson95": [round(lo, 4), round(hi, 4)]}


def measure(pair: str, publish: bool) -> dict[str, Any]:
    from hide.composer import assemble, compose, open_agent
    from hide.registry import Registry

    reg = Registry()
    planner, controller = pair.split("-")
    agent, comp, _ = assemble(reg, f"planner/{planner}", f"controller/{controller}", adapter="auto")
    published, pub_res, pub_layers = open_agent(reg, f"agent/{pair}")  # bare: the stable, hand-flagged agent
    pub_adapter = (pub_res.manifest.get("config") or {}).get("adapter")
    derived = comp.adapter.to_dict() if comp.adapter else None
    body = agent.controller.interface().body
    same = (derived == pub_adapter and comp.horizon == published.horizon
            and [comp.planner.sha256, comp.controller.sha256] == [r["sha256"] for r in pub_layers[1:]])
    print(f"{pair}: derived {derived} | published {pub_res.ref} {pub_adapter}" + (" (identical)" if same else ""),
          flush=True)
    t0 = time.perf_counter()
    no_flag = run_sets(agent, body, f"no flags ({comp.planner.ref} + {comp.controller.ref})")
    hand = no_flag if same else run_sets(published, body, f"published {pub_res.ref}")
    row = {"pair": pair, "body": body,
           "no_flags": {"planner": comp.planner.record(), "controller": comp.controller.record(), "adapter": derived,
                        "derivation": [d.to_dict() for d in comp.derivation], "sets": no_flag, "total": total(no_flag)},
           "published": {"agent": pub_res.record(), "adapter": pub_adapter, "sets": hand, "total": total(hand)},
           "identical_agent": same, "wall_clock_s": round(time.perf_counter() - t0, 1)}
    row["at_least_as_good"] = row["no_flags"]["total"]["successes"] >= row["published"]["total"]["successes"]
    if publish:
        saved = compose(reg, f"planner/{planner}", f"controller/{controller}", adapter="auto",
                        results={"command": "python scripts/compose_no_flags.py", "sets": no_flag,
                                 "published_agent_on_the_same_sets": {"agent": str(pub_res.ref), "sets": hand}})
        row["saved"] = str(saved.agent.ref)
        print(f"  saved {saved.agent.ref}; bare agent/{pair} still -> @{saved.stable.version}", flush=True)
    return row


def _pct(t: dict[str, Any]) -> str:
    lo, hi = t["wilson95"]
    return f"{100 * t['success_rate']:.1f} % ({t['successes']}/{t['episodes']}; {100 * lo:.0f}–{100 * hi:.0f})"


def _adapter(adapter: dict[str, Any] | None) -> str:
    if not adapter:
        return "none"
    parts = [f"scale {adapter['scale']:g}"] if adapter.get("scale", 1.0) != 1.0 else []
    parts += [f"{k} {adapter[k]:g}" for k in ("clearance", "reach", "margin") if adapter.get(k)]
    return ", ".join(parts) or "none"


def _causes(causes: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(causes.items(), key=lambda kv: -kv[1]))


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| pair | adapter derived (no flags) | published agent · its flags | validation episodes | "
             "success, no flags (95 % Wilson) | success, published | at least as good |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        nf, pub = r["no_flags"], r["published"]
        lines.append(f"| {r['pair']} | {_adapter(nf['adapter'])} | {pub['agent']['ref']} · "
                     f"{_adapter(pub['adapter'])} | {nf['total']['episodes']} | {_pct(nf['total'])} | "
                     + ("same agent" if r["identical_agent"] else _pct(pub["total"]))
                     + f" | {'✓' if r['at_least_as_good'] else '✗'} |")
    lines += ["", "| pair | validation set | no flags | published | outcomes, no flags / published |",
              "|---|---|---|---|---|"]
    for r in rows:
        for name, s in r["no_flags"]["sets"].items():
            p = r["published"]["sets"][name]
            lines.append(f"| {r['pair']} | {name} | {s['successes']}/{s['episodes']} | "
                         + ("same agent" if r["identical_agent"] else f"{p['successes']}/{p['episodes']}")
                         + f" | {_causes(s['causes'])} / {_causes(p['causes'])} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", default=",".join(PAIRS), help=f"comma-separated, from {', '.join(PAIRS)}")
    ap.add_argument("--publish", action="store_true", help="save each no-flag agent as a new (unpromoted) version")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--table-only", action="store_true", help="measure nothing: rewrite the table from --out")
    args = ap.parse_args()
    pairs = [] if args.table_only else [p for p in args.pairs.split(",") if p]
    unknown = sorted(set(pairs) - set(PAIRS))
    if unknown:
        raise SystemExit(f"unknown pairs {unknown}; choose from {', '.join(PAIRS)}")
    previous = json.loads(args.out.read_text()) if args.out.is_file() else {"rows": []}
    rows = {r["pair"]: r for r in previous["rows"]}
    ordered = [rows[p] for p in PAIRS if p in rows]
    for pair in pairs:
        rows[pair] = measure(pair, args.publish)
        ordered = [rows[p] for p in PAIRS if p in rows]
        record = {"command": "python scripts/compose_no_flags.py --pairs " + ",".join(pairs)
                  + (" --publish" if args.publish else ""),
                  "validation": {"maze": MAZE_VALIDATION, "maze_random_seed": 7007, "table_seeds": TABLE_VALIDATION,
                                 "episode_seed": EPISODE_SEED}, "rows": ordered}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record, indent=2) + "\n")
        tmp.replace(args.out)  # each finished pair survives a kill
    table = markdown(ordered)
    print(table)
    if DOC.is_file() and BEGIN in DOC.read_text():
        text = DOC.read_text()
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        DOC.write_text(f"{head}{BEGIN}\n{table}\n{END}{tail}")
        print(f"updated {DOC}")
    if pairs:
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
