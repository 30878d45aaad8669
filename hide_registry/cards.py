"""Model cards: a ``README.md`` beside each published version, generated from its manifest.

:func:`render_card` turns a manifest (planner, controller or composed agent) into Markdown — what it is,
its interface, how it was trained, its recorded results with 95 % Wilson intervals, and how to use it
— with a small YAML header like the Hugging Face Hub's. :func:`write_card` writes it atomically into a
version directory; the registry calls it when it publishes, and ``hide show REF --card`` prints it.
The card is derived: the manifest (whose hashes cover the weights) stays the record, and the card is
not one of the hashed files.

A leaf module (standard library only).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from hide.stats import wilson_interval

CARD = "README.md"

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


def render_card(manifest: dict[str, Any]) -> str:
    """The Markdown model card of one published version (planner, controller or agent)."""
    m = manifest
    kind = str(m.get("kind"))
    body = (m.get("interface") or {}).get("body") or ""
    tags = ", ".join(["hide", "hierarchical-rl", kind] + ([body] if body else []))
    header = ["---", "library_name: hide", f"tags: [{tags}]",
              f"hide_ref: {_ref(m)}", f"sha256: {m.get('sha256')}", "---", ""]
    out = header + [f"# {_ref(m)}", "", f"This is {_what(m)}"
                    + (f", for the **{body}** body." if body and kind != "agent" else "."), ""]
    for title, section in (("Interface", _interface_section(m)), ("How it was trained", _training_section(m)),
                           ("Results", _results_section(m)), ("How to use it", _usage_section(m))):
        out += [f"## {title}", "", *section, ""]
    n_params = sum(math.prod(t.get("shape", [])) for t in (m.get("tensors") or {}).values())
    out += ["## Files", "", f"- `model.safetensors`: {len(m.get('tensors') or {})} tensors, {n_params:,} parameters, "
            f"sha256 `{m.get('sha256')}`", f"- `manifest.json`: schema `{m.get('schema')}`, created {m.get('created')}",
            "- `README.md`: this card, generated from the manifest (`hide.cards`); not hashed", ""]
    return "\n".join(out)


def write_cards(root: str | os.PathLike[str]) -> list[Path]:
    """(Re)generate the card of every version in the registry at ``root`` (``<kind>/<name>/<version>/``)."""
    return [write_card(manifest.parent) for manifest in sorted(Path(root).glob("*/*/[0-9]*/manifest.json"))]


def write_card(version_dir: str | os.PathLike[str], manifest: dict[str, Any] | None = None) -> Path:
    """Write ``<version_dir>/README.md`` from its manifest, atomically (temporary file, then rename);
    the artifact's own files are only read."""
    directory = Path(version_dir)
    m = manifest if manifest is not None else json.loads((directory / "manifest.json").read_text())
    path = directory / CARD
    tmp = directory / f".{CARD}.tmp"
    tmp.write_text(render_card(m))
    os.replace(tmp, path)
    return path
