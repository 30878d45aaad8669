"""Comparison tables: rows of agents (each one or more seeds) evaluated on named sets, with 95 % intervals.

A **row** is a label and one or more **members** (seeds of the same method). A member is written as

* ``agent/NAME[@VERSION]`` — a composed agent from the registry;
* ``run:PATH`` — the layers a training run exported (``PATH/export/{planner,controller}``);
* ``PLANNER+CONTROLLER[?reach=R&clearance=C&margin=M]`` — two registry layers composed in memory
  (``planner/shortest-path+controller/ball``) with **exactly** the adapter fields named (the others 0; the
  scale is derived when the cell sizes differ), so that every row of a table says its adapter.

Every member runs every set of :mod:`hide.agents.eval_sets` asked for, on one split (``test`` or ``validation``),
with the set's episodes and seeds. A row's cell reports the mean ± std of the members' success rates, the
pooled successes / episodes with its Wilson 95 % interval, and the mean steps of successful episodes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl

from hide.agents.eval_sets import Split, get_set
from hide.registry import Registry
from hide.stats import mean_std, wilson_interval

ADAPTER_KEYS = ("reach", "clearance", "margin")


@dataclass(frozen=True)
class Row:
    label: str
    members: tuple[str, ...]


def parse_row(text: str) -> Row:
    """``"LABEL=SPEC[,SPEC...]"`` → :class:`Row` (``ValueError`` naming what is wrong)."""
    label, sep, specs = text.partition("=")
    members = tuple(s.strip() for s in specs.split(",") if s.strip())
    if not sep or not label.strip() or not members:
        raise ValueError(f"a row is LABEL=SPEC[,SPEC...], got {text!r}")
    return Row(label.strip(), members)


def build_member(registry: Registry, spec: str) -> tuple[Any, list[dict[str, Any]]]:
    """The agent a member spec names and the records (ref, version, sha256) of what it resolved to."""
    from hide.composer import assemble, open_agent

    if spec.startswith("agent/"):
        agent, resolved, layers = open_agent(registry, spec)
        return agent, [resolved.record(), *layers]
    pair, _, query = spec.partition("?")
    options = dict(parse_qsl(query, strict_parsing=bool(query)))
    unknown = sorted(set(options) - set(ADAPTER_KEYS))
    if unknown:
        raise ValueError(f"member {spec!r}: unknown adapter fields {unknown}; known: {', '.join(ADAPTER_KEYS)}")
    # exactly the adapter fields the spec names (0 otherwise), so that every row of a table gets the adapter it
    # says — not whatever the composer would derive; only the scale is derived (when the cell sizes differ)
    kwargs: dict[str, Any] = {"reach": float(options.get("reach", 0.0)),
                              "clearance": float(options.get("clearance", 0.0)),
                              "margin": int(options.get("margin", 0))}
    if pair.startswith("run:"):
        agent, manifests = load_run_agent(Path(pair[4:]), **kwargs)  # the run's own layers: same cells
        return agent, [{"run": pair[4:], "kind": k, "sha256": m["sha256"]} for k, m in manifests.items()]
    planner, plus, controller = pair.partition("+")
    if not plus or not planner or not controller:
        raise ValueError(f"member {spec!r}: expected agent/NAME, run:PATH or PLANNER+CONTROLLER[?reach=…]")
    agent, _, layers = assemble(registry, planner, controller, adapter="auto", **kwargs)
    return agent, layers


def load_run_agent(run_dir: Path, clearance: float = 0.0, reach: float = 0.0,
                   margin: int = 0) -> tuple[Any, dict[str, Any]]:
    """The hierarchical agent exported by a training run (``<run>/export/{planner,controller}``), with the
    composer's adapter fields (``clearance``: the planner's obstacles grown by that many metres, …)."""
    from hide.artifact import load_artifact
    from hide.composer import Adapter
    from hide.hierarchy import HierarchicalAgent
    from hide.layers import build_layer

    layers, manifests = {}, {}
    for kind in ("planner", "controller"):
        artifact = load_artifact(run_dir / "export" / kind)
        layers[kind], manifests[kind] = build_layer(artifact), artifact.manifest
    adapter = Adapter(clearance=clearance, reach=reach, margin=margin) if (clearance or reach or margin) else None
    return HierarchicalAgent(layers["planner"], layers["controller"], adapter=adapter), manifests


def evaluate_member(agent: Any, set_name: str, split: Split, episodes: int | None = None) -> dict[str, Any]:
    """One member on one set: the ``hide eval`` record (with ``success_ci95``) plus the set's name and split."""
    from hide.hierarchy import evaluate

    eval_set = get_set(set_name)
    layouts = eval_set.layouts(split)
    n = eval_set.episodes(split) if episodes is None else episodes
    result = evaluate(agent, agent.controller.interface().body, layouts, episodes=n, seed=eval_set.seed(split),
                      max_steps=eval_set.max_steps)
    return {"set": set_name, "split": split, **result.to_dict()}


def evaluate_rows(registry: Registry, rows: list[Row], sets: list[str], split: Split,
                  episodes: int | None = None, progress: Callable[[str], None] | None = None,
                  checkpoint: Path | None = None, reuse: list[Path] | None = None) -> dict[str, Any]:
    """Every member of every row on every set; see the module docstring for the record's shape.

    With ``checkpoint`` (a JSON file), each finished (member, set) result is written there atomically as it
    comes, and a rerun with the same split and episodes takes the results already there instead of evaluating
    them again — a killed comparison resumes where it stopped.

    ``reuse`` names finished records (``hide report``'s JSON, or a ``.partial.json`` checkpoint) whose
    cells are taken instead of evaluated again when they measured the same layers (sha256, with the same
    adapter fields) on the same set, split, episodes and first seed — however the member was written
    (``controller/ball@1`` and ``@2`` may be the same bytes): a table that only adds rows costs only those
    rows. A reused cell keeps the code that measured it and says where it came from (``reused_from``).

    Runs torch on one thread: a planner call is a few small convolutions, and several threads only contend
    (measured: 6x slower per episode with the default threads on a loaded 2-core machine)."""
    import torch

    from hide.artifact import code_version

    torch.set_num_threads(1)
    code = {k: v for k, v in code_version().items() if k in ("version", "git_commit", "git_dirty")}
    done = _load_checkpoint(checkpoint, split, episodes)
    reusable = _reusable_cells(reuse or [])
    out: dict[str, Any] = {"split": split, "sets": sets, "code": code, "rows": []}
    cell_codes: set[tuple[Any, ...]] = set()
    for row in rows:
        members = []
        for spec in row.members:
            agent, resolved = None, None
            results = {}
            for name in sets:
                key = f"{spec} | {name}"
                if key in done:
                    results[name] = done[key]["result"]
                    resolved = done[key]["resolved"]
                    was = results[name].get("code", {})
                    cell_codes.add(tuple(sorted(was.items())))
                    if progress is not None and was != code:
                        progress(f"{row.label:<22} {spec[:48]:<48} {name:<20} resumed: measured with code "
                                 f"{was or 'unrecorded'}, this run is {code}")
                    continue
                if agent is None:
                    agent, resolved = build_member(registry, spec)
                old = reusable.get(_reuse_key(spec, resolved, name))
                if old is not None and _same_measurement(old, name, split, episodes):
                    results[name] = old["result"]
                    note = f"reused from {old['result']['reused_from']}"
                else:
                    t0 = time.perf_counter()
                    r = results[name] = {**evaluate_member(agent, name, split, episodes), "code": code}
                    note = f"{r['successes']:>4}/{r['episodes']:<4} ({time.perf_counter() - t0:.0f} s)"
                cell_codes.add(tuple(sorted(results[name].get("code", {}).items())))
                done[key] = {"result": results[name], "resolved": resolved}
                _save_checkpoint(checkpoint, split, episodes, done)
                if progress is not None:
                    progress(f"{row.label:<22} {spec[:48]:<48} {name:<20} {note}")
            if resolved is None:
                resolved = build_member(registry, spec)[1]
            members.append({"spec": spec, "resolved": resolved, "results": results})
        out["rows"].append({"label": row.label, "members": members, "summary": summarise_row(members, sets)})
    # more than one entry: some results came from a partial record written by other code (see each cell's code)
    out["codes"] = [dict(c) for c in sorted(cell_codes, key=str)]
    return out


def _reuse_key(spec: str, resolved: list[dict[str, Any]], set_name: str) -> tuple[Any, ...]:
    """What a cell measured: the kind of member, its layers' sha256 in order, its adapter fields, the set."""
    kind = "agent" if spec.startswith("agent/") else "run" if spec.startswith("run:") else "pair"
    adapter = "" if kind == "agent" else spec.partition("?")[2]
    return kind, tuple(r.get("sha256") for r in resolved), adapter, set_name


def _reusable_cells(records: list[Path]) -> dict[tuple[Any, ...], dict[str, Any]]:
    """:func:`_reuse_key` → the cell's result, marked with the record it came from."""
    import json

    cells: dict[tuple[Any, ...], dict[str, Any]] = {}
    for path in records:
        record = json.loads(Path(path).read_text())
        if isinstance(record, dict) and isinstance(record.get("done"), dict):  # a report's resume checkpoint
            found = [(key.rpartition(" | ")[0], cell["resolved"], cell["result"])
                     for key, cell in record["done"].items()]
        elif isinstance(record, dict) and isinstance(record.get("rows"), list):
            found = [(member["spec"], member["resolved"], result) for row in record["rows"]
                     for member in row["members"] for result in member["results"].values()]
        else:
            raise ValueError(f"{path} is neither a `hide report` record (rows) nor its checkpoint (done)")
        for spec, resolved, result in found:
            cells[_reuse_key(spec, resolved, result["set"])] = {"result": {**result, "reused_from": str(path)}}
    return cells


def _same_measurement(old: dict[str, Any], set_name: str, split: Split, episodes: int | None) -> bool:
    """Whether an earlier cell of the same layers measured what this one would: the same set, split, episodes
    and first seed (the set's own episodes and seed where ``episodes`` is None)."""
    eval_set, result = get_set(set_name), old["result"]
    expected = eval_set.episodes(split) if episodes is None else episodes
    return (result.get("set") == set_name and result.get("split") == split
            and result.get("episodes") == expected and result.get("seed") == eval_set.seed(split))


def _load_checkpoint(path: Path | None, split: str, episodes: int | None) -> dict[str, Any]:
    if path is None or not path.exists():
        return {}
    import json

    saved = json.loads(path.read_text())
    if saved.get("split") != split or saved.get("episodes") != episodes:
        return {}
    return dict(saved.get("done", {}))


def _save_checkpoint(path: Path | None, split: str, episodes: int | None, done: dict[str, Any]) -> None:
    if path is None:
        return
    import json

    from hide.artifact import write_text_atomic

    write_text_atomic(path, json.dumps({"split": split, "episodes": episodes, "done": done}))


def summarise_row(members: list[dict[str, Any]], sets: list[str]) -> dict[str, dict[str, Any]]:
    """Per set: mean ± std of the members' success rates, pooled counts with a Wilson interval, mean steps."""
    table = {}
    for name in sets:
        cells = [m["results"][name] for m in members]
        rate_mean, rate_std = mean_std([c["success_rate"] for c in cells])
        successes, episodes = sum(c["successes"] for c in cells), sum(c["episodes"] for c in cells)
        lo, hi = wilson_interval(successes, episodes)
        steps = [c["mean_steps_success"] for c in cells if c["mean_steps_success"] is not None]
        causes: dict[str, int] = {}
        for c in cells:
            for cause, count in c.get("causes", {}).items():
                causes[cause] = causes.get(cause, 0) + int(count)
        table[name] = {"seeds": len(cells), "success_mean": rate_mean, "success_std": rate_std,
                       "successes": successes, "episodes": episodes, "ci95": [round(lo, 4), round(hi, 4)],
                       "steps_mean": mean_std(steps)[0] if steps else None,
                       "steps_std": mean_std(steps)[1] if steps else None, "causes": dict(sorted(causes.items()))}
    return table


# The paper's Table I (ant; success %, mean ± std over seeds), by our set names.
_T1_SETS = ("simple/training", "simple/backward", "simple/flipped", "simple/rotated", "complex/training",
            "complex/random", "complex/backward", "complex/flipped", "complex/rotated")
_T1 = {
    "HAC": "82 ± 16, 0 ± 0, 0 ± 0, 0 ± 0, 0 ± 0, 0 ± 0, 0 ± 0, 0 ± 0, 0 ± 0",
    "HIRO": "91 ± 2, 0 ± 0, 0 ± 0, 0 ± 0, 68 ± 8, 36 ± 5, 0 ± 0, 0 ± 0, 0 ± 0",
    "HIRO-LR": "83 ± 8, 0 ± 0, 0 ± 0, 0 ± 0, 20 ± 21, 15 ± 7, 0 ± 0, 0 ± 0, 0 ± 0",
    "RRT+LL": "25 ± 13, 22 ± 12, 29 ± 10, 24 ± 7, 13 ± 9, 48 ± 3, 7 ± 4, 5 ± 5, 8 ± 8",
    "RRT-S+LL": "47 ± 16, 37 ± 18, 47 ± 17, 46 ± 6, 32 ± 13, 62 ± 5, 20 ± 12, 11 ± 10, 19 ± 17",
    "RRT-S+LL*": "77 ± 7, 74 ± 9, 61 ± 12, 79 ± 5, 69 ± 5, 79 ± 6, 54 ± 13, 63 ± 11, 59 ± 10",
    "HiDe": "94 ± 2, 85 ± 9, 93 ± 2, 84 ± 8, 87 ± 2, 85 ± 3, 79 ± 8, 79 ± 12, 78 ± 17",
}


def _paper_rows(sets: tuple[str, ...], rows: dict[str, str]) -> dict[str, dict[str, str]]:
    """A paper table written as ``label: "a, b, …"`` (one entry per set) → label → set → text."""
    return {label: dict(zip(sets, (v.strip() for v in values.split(",")), strict=True))
            for label, values in rows.items()}


PAPER_TABLE_I: dict[str, dict[str, str]] = _paper_rows(_T1_SETS, _T1)
"""The paper's Table I (the ant, both suites), keyed by method and our set names."""

# The paper's Table III (the ablations; the ant on the simple suite; its "Flipped" column is our simple/flipped).
_T3_SETS = ("simple/training", "simple/backward", "simple/flipped")
_T3 = {
    "HiDe-A": "88 ± 2, 17 ± 15, 36 ± 16",
    "HiDe-3x3": "46 ± 32, 2 ± 3, 31 ± 28",
    "HiDe-5x5": "92 ± 4, 41 ± 35, 82 ± 18",
    "HiDe-9x9": "93 ± 4, 16 ± 27, 79 ± 7",
    "HiDe-RRT": "77 ± 9, 53 ± 13, 72 ± 6",
    "HiDe": "94 ± 2, 85 ± 9, 93 ± 2",
}
PAPER_TABLE_III: dict[str, dict[str, str]] = _paper_rows(_T3_SETS, _T3)
"""The paper's Table III (the ablations of HiDe, the ant's simple suite), keyed by method and our set names."""


def format_cell(cell: dict[str, Any]) -> str:
    """``"99.2 ± 0.4 [98.6, 99.6]"`` (per cent; ± only with several seeds; the interval pools the seeds)."""
    pm = f" ± {100 * cell['success_std']:.1f}" if cell["seeds"] > 1 else ""
    lo, hi = cell["ci95"]
    return f"{100 * cell['success_mean']:.1f}{pm} [{100 * lo:.1f}, {100 * hi:.1f}]"


def markdown_table(record: dict[str, Any], paper: dict[str, dict[str, str]] | None = None,
                   steps: bool = False, sets: list[str] | None = None) -> str:
    """The success table (or, with ``steps``, the steps-to-goal table) as markdown; ``paper`` adds rows of the
    paper's numbers (label → set → text) below ours; ``sets`` picks columns (default: all of the record's). A row
    without a set's cell shows "not run" there."""
    sets = list(record["sets"]) if sets is None else [name for name in sets if name in record["sets"]]
    lines = ["| method | " + " | ".join(sets) + " |", "|---|" + "---|" * len(sets)]
    for row in record["rows"]:
        cells = []
        for name in sets:
            cell = row["summary"].get(name)
            if cell is None:  # a row joined from a record that did not measure this set
                cells.append("not run")
            elif steps:
                cells.append("–" if cell["steps_mean"] is None else
                             f"{cell['steps_mean']:.0f}" + (f" ± {cell['steps_std']:.0f}" if cell["seeds"] > 1 else ""))
            else:
                cells.append(format_cell(cell))
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    for label, values in (paper or {}).items():
        lines.append(f"| *paper: {label}* | " + " | ".join(values.get(name, "") for name in sets) + " |")
    return "\n".join(lines)


def paper_markdown(paper: dict[str, dict[str, str]]) -> str:
    """The paper's rows (label → set → text) as a table of their own, in the paper's columns: for a record
    whose sets are not the paper's (an ablation of the ball, the paper's of the ant)."""
    sets = list(dict.fromkeys(name for values in paper.values() for name in values))
    lines = ["| method (paper) | " + " | ".join(sets) + " |", "|---|" + "---|" * len(sets)]
    lines += [f"| {label} | " + " | ".join(values.get(name, "") for name in sets) + " |"
              for label, values in paper.items()]
    return "\n".join(lines)
