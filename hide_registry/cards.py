"""Model cards: a ``README.md`` beside each published version, generated from its manifest.

:func:`render_card` turns a manifest (planner, controller or composed agent) into Markdown — what it is,
its interface, how it was trained, its recorded results with 95 % Wilson intervals, and how to use it
— with a small YAML header like the Hugging Face Hub's. :func:`write_card` writes it atomically into a
version directory; the registry calls it when it publishes, and ``hide show REF --card`` prints it.
The card is derived: the manifest (whose hashes cover the weights) stays the record, and the card is
not one of the hashed files.

Besides the manifest's own results, a card shows what the registry's **compatibility record**
(``<root>/compatibility.json``, built by :func:`hide.composer.record_from_results` from the project's result
files) measured with this version — each row with its partner layer, split, episodes, 95 % interval and the
source file — and carries them machine-readably as a Hugging Face ``model-index`` in its YAML header, with the
license, intended use, limitations and the paper's citation.

A leaf module (standard library only).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

from hide.stats import wilson_interval

CARD = "README.md"
RECORD = "compatibility.json"
"""The compatibility record's file name at a registry's root (read by the cards and the composer)."""
LICENSE = "mit"
"""The project's license (``pyproject.toml``), which the bundled layers are published under."""
PAPER = ("Christen, S., Jendele, L., Aksan, E., Hilliges, O.: Learning Functionally Decomposed Hierarchies for "
         "Continuous Control Tasks with Path Planning. IEEE Robotics and Automation Letters (RA-L), 2021.")
BIBTEX = """@article{christen2021hide,
  title   = {Learning Functionally Decomposed Hierarchies for Continuous Control Tasks with Path Planning},
  author  = {Christen, Sammy and Jendele, Lukas and Aksan, Emre and Hilliges, Otmar},
  journal = {IEEE Robotics and Automation Letters},
  year    = {2021}
}"""

WHAT = {
    "planner": "a HiDe **planning layer**: it sees only an occupancy grid, the body's world position and the goal, "
               "and proposes the next subgoal (relative to the body) for a control layer",
    "controller": "a HiDe **control layer**: a goal-conditioned policy that sees only the body's proprioception and "
                  "a relative subgoal, and outputs the body's actions",
    "agent": "a **composed HiDe agent**: a published planner and a published controller, referenced by version and "
             "sha256, with the adapter (if any) that makes them fit",
}


def _what(m: dict[str, Any]) -> str:
    """What the artifact is, for the card's first line: a layer that declares it sees more than its kind's
    usual inputs (``interface.extra["observes"]``, the flat HRL baselines) says what it sees instead."""
    kind = str(m.get("kind"))
    iface = m.get("interface") if isinstance(m.get("interface"), dict) else {}
    extra = iface.get("extra") if isinstance(iface.get("extra"), dict) else {}
    observes = extra.get("observes")
    frame = (iface.get("subgoal") or {}).get("frame", "relative")
    if kind == "planner" and not isinstance(observes, list) and frame == "absolute":  # HiDe-A's planner
        return WHAT["planner"].replace("(relative to the body)", "(as a world position: the HiDe-A ablation)")
    if not isinstance(observes, list) or kind not in ("planner", "controller"):
        return WHAT.get(kind, "a hide artifact")
    names = [f"the body's {'world ' if v == 'position' else ''}{v}" if v != "goal" else "the goal" for v in observes]
    seen = " and ".join([", ".join(names[:-1]), names[-1]]) if len(names) > 1 else "".join(names)
    if kind == "planner":
        grid = ", never the occupancy grid" if extra.get("reads_grid") is False else ""
        return (f"a **flat HRL top level** ({extra.get('method', 'flat')}): it sees {seen}{grid}, and proposes the "
                f"next subgoal ({frame}) for a control layer")
    training = m.get("training") if isinstance(m.get("training"), dict) else {}
    hide_a = (training.get("config") or {}).get("subgoals") == "absolute"
    role = ("HiDe-A's low level (HiDe's ablation with absolute subgoals)" if hide_a
            else "the flat HRL baselines' low level")
    return (f"a goal-conditioned **control layer** that sees {seen} (subgoals {frame}) — {role}, not HiDe's "
            "proprioceptive one — and outputs the body's actions")


def _ref(m: dict[str, Any]) -> str:
    return f"{m.get('kind')}/{m.get('name')}@{m.get('version')}"


def _code(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return f"`{text}`" if text not in ("", None) else ""


def _interface_section(m: dict[str, Any]) -> list[str]:
    spec = m.get("interface") or {}
    if m.get("kind") == "agent":
        lines = ["| role | ref | sha256 | layer type |", "|---|---|---|---|"]
        for role, rec in (m.get("layers") or {}).items():
            lines.append(f"| {role} | `{rec.get('ref')}` | `{str(rec.get('sha256', ''))[:12]}…` | "
                         f"`{rec.get('layer_type')}` |")
        adapter = (m.get("config") or {}).get("adapter")
        lines += ["", f"Adapter: {_code(adapter) if adapter else 'none (the layers fit as they are)'}."]
        horizon = (m.get("config") or {}).get("horizon")
        if horizon:
            lines.append(f"Steps per subgoal H: {horizon}.")
        return lines
    lines = [f"Body: **{spec.get('body')}** · layer type `{m.get('layer_type')}`", ""]
    rows = [("input", t) for t in spec.get("inputs", [])] + [("output", t) for t in spec.get("outputs", [])]
    if rows:
        lines += ["| | name | shape | dtype | meaning |", "|---|---|---|---|---|"]
        lines += [f"| {io} | `{t.get('name')}` | {t.get('shape')} | {t.get('dtype')} | {t.get('description', '')} |"
                  for io, t in rows]
        lines.append("")
    sub = spec.get("subgoal") or {}
    if sub:
        lines.append(f"- subgoal: dims {sub.get('dims')}, frame **{sub.get('frame')}**, units {sub.get('units')}, "
                     f"bounds {sub.get('bounds')}, reached when within {sub.get('threshold')} {sub.get('units')}")
    if spec.get("grid"):
        lines.append(f"- grid: {spec['grid'].get('cell_size')} m cells, {spec['grid'].get('pixels_per_cell')} "
                     "pixels per cell")
    if spec.get("observation"):
        fields = ", ".join(f"{f.get('name')} ({f.get('size')})" for f in spec["observation"])
        lines.append(f"- observation: {fields}")
    if spec.get("action"):
        lines.append(f"- action: {_code(spec['action'])}")
    if spec.get("control_period"):
        lines.append(f"- control period: {spec['control_period']} s")
    if spec.get("horizon"):
        lines.append(f"- H (steps per subgoal): {spec['horizon']}")
    return lines


def _training_section(m: dict[str, Any]) -> list[str]:
    t = m.get("training") or {}
    lines: list[str] = []
    if not t:
        lines.append("Not trained as one piece: " + ("composed from the layers above with `hide compose`."
                                                     if m.get("kind") == "agent" else "no training record."))
    else:
        if t.get("command"):
            lines += ["```bash", str(t["command"]), "```", ""]
        for key, label in (("seed", "seed"), ("episodes", "episodes"), ("env_steps", "environment steps"),
                           ("wall_clock_s", "wall-clock (s)"), ("controller_updates", "controller updates"),
                           ("planner_updates", "planner updates")):
            if t.get(key) not in (None, 0, ""):
                value = f"{t[key]:,}" if isinstance(t[key], int) else t[key]
                lines.append(f"- {label}: {value}")
        if t.get("reached_target_at"):
            lines.append(f"- first greedy evaluation at the target success: {_code(t['reached_target_at'])}")
        lines.append("- the full training config is in `manifest.json` → `training.config`")
    if m.get("imported"):
        lines.append(f"- imported into the registry at {m['imported'].get('at')}")
    code = m.get("code_version") or {}
    if code:
        dirty = " (uncommitted changes)" if code.get("git_dirty") else ""
        lines.append(f"- code: {code.get('package')} {code.get('version')}, commit `{code.get('git_commit')}`{dirty}")
    return lines


def _results_section(m: dict[str, Any]) -> list[str]:
    r = m.get("results") or {}
    sets = r.get("sets") or {}
    if not sets:
        return ["No results are recorded in this manifest" + (
            "; see the layers' cards and the project's docs/results/." if m.get("kind") == "agent" else ".")]
    lines = []
    if r.get("under"):
        lines.append(f"Evaluated under: {r['under']}")
    if r.get("command"):
        lines += ["", f"Command: `{r['command']}`"]
    lines += ["", "| test set | episodes | successes | success rate | 95 % interval (Wilson) "
              "| mean steps (successes) |", "|---|---|---|---|---|---|"]
    for name, s in sets.items():
        n = int(s.get("episodes", 0))
        k = int(s.get("successes", round(s.get("success_rate", 0) * n)))
        lo, hi = wilson_interval(k, n) if 0 <= k <= n else (0.0, 1.0)
        steps = s.get("mean_steps_success")
        steps_text = f"{steps:.1f}" if isinstance(steps, int | float) and math.isfinite(steps) else "–"
        rate = 100 * k / n if n else 0.0
        lines.append(f"| {name} | {n} | {k} | {rate:.1f} % | {100 * lo:.1f} – {100 * hi:.1f} % | {steps_text} |")
    return lines


# ------------------------------------------------------------------------------------------------
# the compatibility record: what was measured with a version outside its manifest
# ------------------------------------------------------------------------------------------------
def adapter_key(adapter: Any) -> str:
    """An adapter record as a comparable string: ``"none"`` for no adapter or an identity one; floats to 9 digits.
    (Fields: scale, offset, clearance, reach, margin — :class:`hide.composer.Adapter`.)"""
    if not isinstance(adapter, dict) or not adapter:
        return "none"
    a = {"scale": float(adapter.get("scale", 1.0)), "offset": [float(x) for x in adapter.get("offset") or []],
         "clearance": float(adapter.get("clearance") or 0.0), "reach": float(adapter.get("reach") or 0.0),
         "margin": int(adapter.get("margin") or 0)}
    if a["scale"] == 1.0 and not any(a["offset"]) and not (a["clearance"] or a["reach"] or a["margin"]):
        return "none"
    a["offset"] = [round(x, 9) for x in a["offset"]] if any(a["offset"]) else []
    return json.dumps({k: (round(v, 9) if isinstance(v, float) else v) for k, v in a.items()}, sort_keys=True)


def read_record(root: str | os.PathLike[str]) -> dict[str, Any]:
    """The compatibility record at registry ``root`` (``{}`` where there is none or it is unreadable)."""
    path = Path(root) / RECORD
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) and isinstance(data.get("entries"), list) else {}


def recorded_for(manifest: dict[str, Any], record: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The record's entries measured with this version: for a layer, those naming it (ref and sha256); for an
    agent, those of its composition (both layers' sha256, the same adapter and H), whatever refs they ran as."""
    entries = [e for e in (record or {}).get("entries", []) if isinstance(e, dict) and isinstance(e.get("sets"), dict)]
    kind = manifest.get("kind")
    if kind in ("planner", "controller"):
        return [e for e in entries if (e.get(kind) or {}).get("ref") == _ref(manifest)
                and (e.get(kind) or {}).get("sha256") == manifest.get("sha256")]
    if kind != "agent":
        return []
    layers = manifest.get("layers") or {}
    config = manifest.get("config") or {}
    want = adapter_key(config.get("adapter"))
    own = f"{manifest.get('kind')}/{manifest.get('name')}/{manifest.get('version')}/manifest.json"
    return [e for e in entries
            if all((e.get(r) or {}).get("sha256") == (layers.get(r) or {}).get("sha256")
                   for r in ("planner", "controller"))
            and adapter_key(e.get("adapter")) == want and e.get("horizon") in (None, config.get("horizon"))
            and not str(e.get("source", "")).endswith(own)]  # its own manifest's sets are shown as such


def _record_rows(manifest: dict[str, Any], entries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (entry, set): what the card's table and its model-index show."""
    kind = manifest.get("kind")
    rows: list[dict[str, Any]] = []
    seen: set[tuple[Any, ...]] = set()
    for e in sorted(entries, key=lambda e: str(e.get("source"))):
        if kind == "agent":
            partner = f"as {e.get('evaluated_as') or '?'}"
        else:
            other = "controller" if kind == "planner" else "planner"
            partner = f"with {(e.get(other) or {}).get('ref')}"
            if adapter_key(e.get("adapter")) != "none":
                a = e["adapter"]
                fields = ", ".join(f"{k} {a[k]:g}" for k in ("scale", "clearance", "reach", "margin")
                                   if isinstance(a.get(k), int | float) and a[k] not in (0, 1.0 if k == "scale" else 0))
                partner += f" (adapter: {fields})"
        for name, r in e["sets"].items():
            n, k = int(r.get("episodes", 0)), int(r.get("successes", -1))
            if not 0 <= k <= n or n == 0:
                continue
            key = (partner, e.get("split"), name, n, k, r.get("seed"))
            if key in seen:  # the same measurement recorded in two files: listed once, from the first
                continue
            seen.add(key)
            lo, hi = wilson_interval(k, n)
            rows.append({"split": e.get("split"), "set": name, "with": partner, "episodes": n, "successes": k,
                         "success_rate": round(k / n, 4), "ci95": [round(lo, 4), round(hi, 4)],
                         "seed": r.get("seed"), "source": e.get("source")})
    return rows


def _record_section(manifest: dict[str, Any], rows: list[dict[str, Any]], notes: list[str]) -> list[str]:
    if not rows and not notes:
        return []
    lines = ["", f"### Measured with this version elsewhere (`{RECORD}`)", ""]
    if rows:
        lines += ["Taken from the result files named (validation: what choices are made on; test: what is reported). "
                  + ("A row counts for an agent if it ran the same two weight files with the same adapter and H "
                     "(*as*: the reference it ran under)." if manifest.get("kind") == "agent"
                     else "Each row names the layer this one ran *with* (and the adapter, if any)."), "",
                  "| split | run | set | episodes | successes | success rate | 95 % interval (Wilson) | source |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in sorted(rows, key=lambda r: (r["split"] != "test", r["with"], r["source"] or "", r["set"])):
            lines.append(f"| {r['split']} | `{r['with']}` | {r['set']} | {r['episodes']} | {r['successes']} | "
                         f"{100 * r['success_rate']:.1f} % | {100 * r['ci95'][0]:.1f} – {100 * r['ci95'][1]:.1f} % | "
                         f"`{r['source']}` |")
    if notes:
        lines += [""] + [f"- {n}" for n in notes]
    return lines


def _manifest_rows(m: dict[str, Any]) -> list[dict[str, Any]]:
    r = m.get("results") or {}
    rows = []
    for name, s in (r.get("sets") or {}).items():
        n = int(s.get("episodes", 0))
        k = int(s.get("successes", round(s.get("success_rate", 0) * n)))
        if n and 0 <= k <= n:
            lo, hi = wilson_interval(k, n)
            rows.append({"split": "validation" if "validation" in name else "as recorded", "set": name,
                         "with": "", "episodes": n, "successes": k, "success_rate": round(k / n, 4),
                         "ci95": [round(lo, 4), round(hi, 4)], "seed": s.get("seed"), "source": "manifest.json"})
    return rows


# ------------------------------------------------------------------------------------------------
# what it is for, what it is not, and where it comes from
# ------------------------------------------------------------------------------------------------
def _intended_use(m: dict[str, Any]) -> list[str]:
    kind = m.get("kind")
    body = (m.get("interface") or {}).get("body") or ""
    use = {
        "planner": "proposing subgoals on 2-D occupancy grids for a goal-conditioned control layer, composed with "
                   "`hide compose` (which picks the versions with the best recorded validation result for the "
                   "pair), evaluated with `hide eval`, or served by `hide serve` (`POST /v1/subgoal`)",
        "controller": f"reaching relative subgoals with the simulated **{body}** body under a planning layer, "
                      "composed with `hide compose`",
        "agent": "navigating the project's simulated mazes (or pushing the cube on the table, for the arm) from a "
                 "start to a goal, as evaluated with `hide eval`",
    }.get(str(kind), "research use")
    return [f"Research and teaching on hierarchical reinforcement learning: {use}; reproducing and extending the "
            "paper's experiments (see Citation)."]


def _limitations(m: dict[str, Any]) -> list[str]:
    lines = ["- Simulation only: trained and evaluated in this project's MuJoCo (and robosuite) tasks; never run on "
             "hardware. Not for safety-critical use.",
             "- A success rate holds for the sets, episodes and seeds it names (success: the paper's test, "
             "|goal − position|∞ ≤ 1 m in the mazes); intervals are 95 % Wilson intervals.",
             "- Results depend on what a layer is composed with: a rate measured with one partner does not carry "
             f"over to another (the registry's `{RECORD}` keeps each pair's measurements apart)."]
    if m.get("kind") == "planner":
        lines += ["- It sees only the occupancy grid, the position and the goal: obstacles missing from the grid "
                  "are invisible to it, and its subgoals assume the controller's declared reach.",
                  "- The best planner depends on the controller: on validation `planner/ball@6` reaches 1600 of 1600 "
                  "goals with `controller/ball@2`, but 55 of 100 with `controller/arm@4`, where `planner/ball@2` "
                  "reaches 64; `hide compose` picks per pair from the record."]
    return lines


# ------------------------------------------------------------------------------------------------
# the YAML header (Hugging Face model card metadata)
# ------------------------------------------------------------------------------------------------
_PLAIN = re.compile(r"[A-Za-z][A-Za-z0-9_./@+-]*\Z")
_YAML_WORDS = {"true", "false", "null", "yes", "no", "on", "off", "y", "n", "~"}


def _yaml_scalar(value: Any) -> str:
    """A scalar as YAML: plain where that cannot be misread (``hide``, ``planner/ball@6``), else JSON (a JSON
    string is a YAML double-quoted scalar)."""
    if isinstance(value, str) and _PLAIN.match(value) and value.lower() not in _YAML_WORDS:
        return value
    return json.dumps(value, ensure_ascii=False)


FLOW_WIDTH = 600
"""A mapping inside a list that fits in this many characters is written on one line (JSON flow style)."""


def yaml_lines(value: Any, indent: int = 0) -> list[str]:
    """YAML for plain JSON data (dicts, lists, strings, numbers), readable by any YAML parser: block style,
    with small mappings inside lists on one line as JSON (which YAML reads as flow style)."""
    pad = " " * indent
    out: list[str] = []
    if isinstance(value, dict):
        for k, v in value.items():
            if isinstance(v, dict | list) and v:
                out.append(f"{pad}{k}:")
                out += yaml_lines(v, indent + 2)
            else:
                out.append(f"{pad}{k}: {json.dumps(v) if isinstance(v, dict | list) else _yaml_scalar(v)}")
    elif isinstance(value, list):
        for item in value:
            flow = json.dumps(item, ensure_ascii=False) if isinstance(item, dict | list) else ""
            if isinstance(item, dict | list) and item and len(flow) > FLOW_WIDTH:
                sub = yaml_lines(item, indent + 2)
                out.append(f"{pad}- {sub[0].lstrip()}")
                out += sub[1:]
            else:
                out.append(f"{pad}- {flow if isinstance(item, dict | list) else _yaml_scalar(item)}")
    else:
        out.append(f"{pad}{_yaml_scalar(value)}")
    return out


def model_index(m: dict[str, Any], rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The card's results as a Hugging Face ``model-index``: one result per set, split and partner (task,
    dataset with its split, and in ``dataset.args`` the result file and first seed), its metrics the success rate
    in %, the successes, the episodes and the 95 % Wilson interval's bounds in %."""
    results = []
    for r in rows:
        partner = f", {r['with']}" if r["with"] else ""
        results.append({
            "task": {"type": "reinforcement-learning", "name": "goal reaching"},
            "dataset": {"type": f"hide/{r['set']}", "name": f"{r['set']} ({r['split']}){partner}",
                        "split": str(r["split"]), "args": {"source": str(r["source"]), "seed": r["seed"]}},
            "metrics": [{"type": "success_rate", "name": "success rate (%)",
                         "value": round(100 * r["success_rate"], 1)},
                        {"type": "successes", "value": r["successes"]}, {"type": "episodes", "value": r["episodes"]},
                        {"type": "success_rate_ci95_low", "value": round(100 * r["ci95"][0], 1)},
                        {"type": "success_rate_ci95_high", "value": round(100 * r["ci95"][1], 1)}]})
    return [{"name": _ref(m), "results": results}] if results else []


EVAL_MAZES = {"arm": "agents/data/table-simple-random.maze"}
"""The maze file a card's ``hide eval`` example uses, per controller body (default: the complex random set)."""


def _usage_section(m: dict[str, Any]) -> list[str]:
    ref = _ref(m)
    kind = m.get("kind")
    lines = ["```bash", f"hide show {ref} --card     # this card (without --card: the manifest)",
             f"hide verify {ref}            # hashes, schema, strict rebuild"]
    if kind == "agent":
        body = ((m.get("interface") or {}).get("controller") or {}).get("body", "")
        mazes = EVAL_MAZES.get(body, "agents/data/complex-random.maze")
        lines += [f"hide eval {ref} --mazes {mazes} --episodes 100 --max-steps 1000", "```",
                  "", "```python", "from hide.composer import open_agent",
                  "from hide.registry import Registry",
                  "", f'agent, resolved, _ = open_agent(Registry(), "{ref}")  # verified, ready to act', "```"]
    else:
        other = "controller" if kind == "planner" else "planner"
        lines += [f"hide compose --{kind} {m.get('name')}@{m.get('version')} --{other} NAME --check   # does it fit?",
                  "```", "", "```python", "from hide.registry import Registry", "",
                  f'layer = Registry().load_layer("{ref}")  # hash-checked, strict keys, never unpickled', "```"]
    return lines


def card_metadata(manifest: dict[str, Any], record: dict[str, Any] | None = None) -> dict[str, Any]:
    """The card's YAML header as data: Hugging Face model card fields (library_name, license, tags,
    pipeline_tag, model-index: the machine-readable results) plus hide's (hide_ref, sha256)."""
    m = manifest
    kind = str(m.get("kind"))
    body = (m.get("interface") or {}).get("body") or ""
    rows = _manifest_rows(m) + _record_rows(m, recorded_for(m, record))
    meta: dict[str, Any] = {"library_name": "hide", "license": LICENSE,
                            "tags": ["hide", "hierarchical-rl", kind] + ([body] if body else []),
                            "pipeline_tag": "reinforcement-learning", "hide_ref": _ref(m), "sha256": m.get("sha256")}
    index = model_index(m, rows)
    if index:
        meta["model-index"] = index
    return meta


def render_card(manifest: dict[str, Any], record: dict[str, Any] | None = None) -> str:
    """The Markdown model card of one published version (planner, controller or agent); ``record``: the
    registry's compatibility record (:func:`read_record`), whose rows measured with this version it shows."""
    m = manifest
    kind = str(m.get("kind"))
    body = (m.get("interface") or {}).get("body") or ""
    header = ["---", *yaml_lines(card_metadata(m, record)), "---", ""]
    extra = _record_rows(m, recorded_for(m, record))
    notes = [str(n) for n in ((record or {}).get("notes") or {}).get(_ref(m), [])]
    results = _results_section(m)
    if extra or notes:
        if not (m.get("results") or {}).get("sets"):
            results = ["No results are recorded in this version's manifest."]
        results += _record_section(m, extra, notes)
    out = header + [f"# {_ref(m)}", "", f"This is {_what(m)}"
                    + (f", for the **{body}** body." if body and kind != "agent" else "."), ""]
    for title, section in (("Interface", _interface_section(m)), ("How it was trained", _training_section(m)),
                           ("Results", results), ("How to use it", _usage_section(m)),
                           ("Intended use", _intended_use(m)), ("Limitations", _limitations(m)),
                           ("License", ["MIT (the project's license, `pyproject.toml`): code and published weights."]),
                           ("Citation", ["The method is the paper's:", "", PAPER, "", "```bibtex", BIBTEX, "```"])):
        out += [f"## {title}", "", *section, ""]
    n_params = sum(math.prod(t.get("shape", [])) for t in (m.get("tensors") or {}).values())
    out += ["## Files", "", f"- `model.safetensors`: {len(m.get('tensors') or {})} tensors, {n_params:,} parameters, "
            f"sha256 `{m.get('sha256')}`", f"- `manifest.json`: schema `{m.get('schema')}`, created {m.get('created')}",
            "- `README.md`: this card, generated from the manifest (`hide.cards`); not hashed", ""]
    return "\n".join(out)


def write_cards(root: str | os.PathLike[str]) -> list[Path]:
    """(Re)generate the card of every version in the registry at ``root`` (``<kind>/<name>/<version>/``), with
    the rows of the registry's compatibility record."""
    record = read_record(root)
    return [write_card(manifest.parent, record=record)
            for manifest in sorted(Path(root).glob("*/*/[0-9]*/manifest.json"))]


def write_card(version_dir: str | os.PathLike[str], manifest: dict[str, Any] | None = None,
               record: dict[str, Any] | None = None) -> Path:
    """Write ``<version_dir>/README.md`` from its manifest (and ``record``'s rows), atomically (temporary
    file, then rename); the artifact's own files are only read."""
    directory = Path(version_dir)
    m = manifest if manifest is not None else json.loads((directory / "manifest.json").read_text())
    path = directory / CARD
    tmp = directory / f".{CARD}.tmp"
    tmp.write_text(render_card(m, record))
    os.replace(tmp, path)
    return path
