"""`hide list|show|verify|alias|import|compose|compat|eval`: the registry, the composer and evaluation.

Every command takes ``--registry DIR`` (or ``$HIDE_REGISTRY``), which must exist (``hide import`` may
create it). Without one, writes go to the user's registry (``$HIDE_HOME/models``, by default
``~/.local/share/hide/models``) and reads search it, then the bundled registry, which is never written
(:class:`hide.store.Store`).
Exit codes: 0 ok, 1 a check failed or something was not found / is corrupt, 2 a usage error (bad
reference or option). Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from hide.artifact import KINDS, ArtifactError, read_manifest
from hide.refs import STABLE, Ref, RefError, parse_ref
from hide.registry import Registry
from hide.store import Resolved

RegistryOpt = Annotated[Path | None, typer.Option(
    "--registry", envvar="HIDE_REGISTRY", show_envvar=True,
    help="registry directory, which must exist (default: yours, $HIDE_HOME/models, over the bundled one)")]
JsonFlag = Annotated[bool, typer.Option("--json", help="print JSON instead of a table")]
PromoteOpt = Annotated[bool, typer.Option("--promote", help="also point the name's `stable` alias (what a bare "
                                                            "reference resolves to) at the new version")]


def _console() -> Console:
    """Stdout at the terminal's width (80 when it is not a terminal): tables wrap their long cells instead."""
    return Console(highlight=False)


def open_registry(registry: Path | None, *, create: bool = False) -> Registry:
    """The registry a command works on: ``--registry DIR`` / ``$HIDE_REGISTRY`` must be an existing directory
    (``create``: one that does not exist yet is made, for ``hide import``); ``None`` is the user's registry
    over the bundled one."""
    if registry is not None and not registry.is_dir():
        if registry.exists() or not create:
            raise RefError(f"--registry {registry}: " + ("not a directory" if registry.exists() else
                                                          "no such directory (create it first, or leave "
                                                          "--registry out for your own registry)"))
    return Registry(registry)


def _fail(message: str, code: int = 1) -> None:
    Console(stderr=True, highlight=False, soft_wrap=True).print(f"[red]error:[/red] {message}")
    raise typer.Exit(code=code)


@contextlib.contextmanager
def _errors() -> Iterator[None]:
    """Turn library errors into one line and an exit code (2 for usage, 1 for everything else)."""
    try:
        yield
    except RefError as exc:
        _fail(str(exc), 2)
    except ArtifactError as exc:
        _fail(str(exc), 1)
    except (ValueError, OSError) as exc:
        _fail(str(exc), 1)


def _resolve_any(reg: Registry, text: str) -> Resolved:
    """Resolve ``kind/name[@sel]``; a bare ``name[@sel]`` is accepted when exactly one kind has it."""
    try:
        return reg.resolve(text)
    except RefError:
        if "/" in text:
            raise
    found = []
    for kind in KINDS:
        with contextlib.suppress(ArtifactError):
            found.append(reg.resolve(parse_ref(text, kind)))
    if len(found) == 1:
        return found[0]
    if not found:
        raise ArtifactError(f"{text!r} matches nothing in {reg.describe()}; write kind/name, e.g. planner/{text}")
    raise RefError(f"{text!r} is ambiguous: {', '.join(r.ref.base for r in found)}; add the kind")


def _short(sha: str | None) -> str:
    return (sha or "")[:12]


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value, separators=(", ", ": "))
    return "" if value is None else str(value)


# ------------------------------------------------------------------------------------------------
# list / show / verify / alias / import
# ------------------------------------------------------------------------------------------------
def list_cmd(
    kind: Annotated[str | None, typer.Option("--kind", help="planner, controller or agent")] = None,
    as_json: JsonFlag = False,
    registry: RegistryOpt = None,
) -> None:
    """List published layers and agents with their versions and aliases."""
    with _errors():
        if kind is not None and kind not in KINDS:
            raise RefError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
        reg = open_registry(registry)
        rows = []
        for entry in reg.list(kind):
            latest = reg.resolve(f"{entry.kind}/{entry.name}@{entry.latest}")
            iface = latest.manifest.get("interface") or {}
            body = iface.get("body") if entry.kind != "agent" else (
                f"{iface.get('planner', {}).get('body')}→{iface.get('controller', {}).get('body')}")
            rows.append({"kind": entry.kind, "name": entry.name, "versions": entry.versions,
                         "latest": entry.latest, "aliases": entry.aliases, "body": body,
                         "layer_type": latest.manifest.get("layer_type"), "sha256": latest.sha256,
                         "created": latest.manifest.get("created")})
    if as_json:
        typer.echo(json.dumps({"registry": str(reg.root), "read_only": [str(r) for r in reg.read_only],
                               "entries": rows}, indent=2))
        return
    table = _wide_table(f"registry {reg.describe()} — {len(rows)} entr{'y' if len(rows) == 1 else 'ies'} "
                        "(layer types, dates: --json)")
    refs = [f"{r['kind']}/{r['name']}" for r in rows]
    _ref_column(table, "ref", refs)
    for col in ("versions", "aliases", "body"):
        table.add_column(col, overflow="fold", min_width=len(col))
    table.add_column("sha256", no_wrap=True)  # of the latest version
    for ref, r in zip(refs, rows, strict=True):
        aliases = ", ".join(f"{a}→{v}" for a, v in sorted(r["aliases"].items()))
        table.add_row(ref, _ranges(r["versions"]), aliases, str(r["body"]), _short(r["sha256"]))
    _console().print(table)


def _wide_table(title: str) -> Table:
    """A table of many columns for 80-column terminals: rules under the header only, no outer padding."""
    from rich import box

    return Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)


def _ref_column(table: Table, header: str, refs: list[str]) -> None:
    """A column of references: never wrapped or cut (as wide as the longest); the other columns give way."""
    table.add_column(header, no_wrap=True, min_width=max([len(header), *map(len, refs)]))


def _ranges(versions: list[int]) -> str:
    """``[1, 2, 3, 5, 7, 8]`` → ``1-3, 5, 7-8``."""
    parts: list[str] = []
    for v in versions:
        if parts and "-" in parts[-1] and int(parts[-1].split("-")[1]) == v - 1:
            parts[-1] = f"{parts[-1].split('-')[0]}-{v}"
        elif parts and "-" not in parts[-1] and int(parts[-1]) == v - 1:
            parts[-1] = f"{parts[-1]}-{v}"
        else:
            parts.append(str(v))
    return ", ".join(parts)


def _interface_rows(iface: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    sub = iface.get("subgoal", {})
    rows = [(f"{prefix}body", _fmt(iface.get("body"))),
            (f"{prefix}subgoal",
             f"dims {_fmt(sub.get('dims'))}, frame {sub.get('frame')}, units {sub.get('units')}"),
            (f"{prefix}subgoal bounds", _fmt(sub.get("bounds"))),
            (f"{prefix}reach threshold", _fmt(sub.get("threshold"))),
            (f"{prefix}horizon H", _fmt(iface.get("horizon")))]
    if iface.get("grid"):
        rows.append((f"{prefix}grid", ", ".join(f"{k} {_fmt(v)}" for k, v in iface["grid"].items())))
    if iface.get("observation"):
        obs = iface["observation"]
        rows.append((f"{prefix}observation", f"{sum(f['size'] for f in obs)}: "
                     + ", ".join(f"{f['name']}({f['size']})" for f in obs)))
    if iface.get("action"):
        a = iface["action"]
        rows.append((f"{prefix}action", f"{a['dim']} in [{_fmt(a['low'])}, {_fmt(a['high'])}]"))
    if iface.get("control_period") is not None:
        rows.append((f"{prefix}control period (s)", _fmt(iface["control_period"])))
    if iface.get("extra"):
        rows.append((f"{prefix}extra", _fmt(iface["extra"])))
    return rows


def show_cmd(
    ref: Annotated[str, typer.Argument(help="kind/name[@version|@alias], e.g. planner/ball@3")],
    as_json: JsonFlag = False,
    registry: RegistryOpt = None,
    card: Annotated[bool, typer.Option("--card", help="print the model card (README.md) instead")] = False,
) -> None:
    """Show one version's manifest: interface, training, results, weights hash (--card: its model card)."""
    with _errors():
        reg = open_registry(registry)
        res = _resolve_any(reg, ref)
    m = res.manifest
    if card:
        from hide.cards import CARD, render_card

        stored = res.path / CARD
        typer.echo(stored.read_text() if stored.is_file() else render_card(m))
        return
    if as_json:
        typer.echo(json.dumps({"resolved": res.record(), "path": str(res.path), "manifest": m}, indent=2))
        return
    table = Table(title=f"{res.ref}  ({res.path})", title_justify="left", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value", overflow="fold")
    n_params = sum(_numel(t["shape"]) for t in m.get("tensors", {}).values())
    for key, value in (("ref", str(res.ref)), ("schema", m.get("schema")),
                       ("layer type", m.get("layer_type")),
                       ("created", m.get("created")),
                       ("code version", _fmt(m.get("code_version"))),
                       ("tensors", f"{len(m.get('tensors', {}))} tensors, {n_params:,} parameters")):
        table.add_row(key, _fmt(value))
    if res.kind == "agent":
        for role in ("planner", "controller"):
            rec = m.get("layers", {}).get(role, {})
            table.add_row(role, f"{rec.get('ref')}  sha256 {_short(rec.get('sha256'))}")
        cfg = m.get("config", {})
        table.add_row("adapter", _fmt(cfg.get("adapter")) or "none")
        for d in m.get("derivation") or []:
            table.add_row(f"adapter.{d.get('field')}", f"{_fmt(d.get('value'))} ({d.get('source')}): {d.get('why')}")
        table.add_row("horizon H", _fmt(cfg.get("horizon")))
        for role in ("planner", "controller"):
            for k, v in _interface_rows(m.get("interface", {}).get(role, {}), f"{role} "):
                table.add_row(k, v)
    else:
        for k, v in _interface_rows(m.get("interface") or {}):
            table.add_row(k, v)
        table.add_row("config", _fmt(m.get("config")))
    for section in ("training", "results"):
        for k, v in (m.get(section) or {}).items():
            table.add_row(f"{section}.{k}", _fmt(v))
    aliases = [a for a, v in reg.aliases(res.kind, res.name).items() if v == res.version]
    if aliases:
        table.add_row("aliases", ", ".join(sorted(aliases)))
    _console().print(table)
    typer.echo(f"sha256 {m.get('sha256')}")  # outside the table: a hash is never wrapped or cut


def _numel(shape: list[int]) -> int:
    n = 1
    for s in shape:
        n *= int(s)
    return n


def verify_cmd(
    ref: Annotated[str, typer.Argument(help="kind/name[@version|@alias]")],
    registry: RegistryOpt = None,
) -> None:
    """Verify a version: sha256, schema, tensor keys, rebuild (strict); agents also check their layers."""
    with _errors():
        reg = open_registry(registry)
        res = _resolve_any(reg, ref)
        reg.verify(res.ref)
    typer.echo(f"ok {res.ref} sha256 {res.sha256}")


def alias_cmd(
    ref: Annotated[str, typer.Argument(help="kind/name@version to point at")],
    name: Annotated[str, typer.Argument(help="the alias, e.g. stable")],
    registry: RegistryOpt = None,
) -> None:
    """Point an alias (e.g. stable) at a version; `latest` is always the highest version."""
    with _errors():
        reg = open_registry(registry)
        res = reg.alias(_resolve_any(reg, ref).ref, name)
    typer.echo(f"{res.ref.base}@{name} -> {res.version}")


def import_cmd(
    directory: Annotated[Path, typer.Argument(help="an exported artifact directory (model.safetensors + "
                                                   "manifest.json), e.g. runs/ball-s0/export/planner")],
    kind: Annotated[str | None, typer.Option("--kind", help="planner, controller or agent "
                                                            "(must match the manifest)")] = None,
    name: Annotated[str | None, typer.Option("--name", help="registry name (default: the manifest's)")]
    = None,
    promote: PromoteOpt = False,
    registry: RegistryOpt = None,
) -> None:
    """Publish an exported artifact directory as the next version of kind/name (weights byte-identical).

    The bare kind/name keeps resolving to its stable version unless --promote."""
    with _errors():
        if kind is not None and kind not in KINDS:
            raise RefError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
        manifest = read_manifest(directory)
        reg = open_registry(registry, create=True)
        target = name or manifest.get("name")
        if not isinstance(target, str):
            raise RefError(f"{directory}: the manifest has no name; pass --name")
        with reg.keep_stable(kind or manifest["kind"], target):
            res = reg.import_artifact(directory, kind, name)
        if promote:
            reg.alias(res.ref, STABLE)
        stable = reg.resolve(Ref(res.kind, res.name, STABLE))
    typer.echo(f"published {res.ref} sha256 {res.sha256}")
    typer.echo(_stable_line(res, stable))


def _stable_line(published: Resolved, stable: Resolved) -> str:
    if stable.version == published.version:
        return f"bare {published.ref.base} -> @{published.version} (stable)"
    return (f"bare {published.ref.base} still -> @{stable.version} (stable); use it as {published.ref} or move "
            f"stable with --promote / hide alias {published.ref} stable")


# ------------------------------------------------------------------------------------------------
# compose
# ------------------------------------------------------------------------------------------------
def _adapter_option(adapter: str) -> str:
    if adapter not in ("auto", "none"):
        raise RefError(f"--adapter must be 'auto' or 'none', got {adapter!r} (or override a field: --scale X)")
    return adapter


AdapterOpt = Annotated[str, typer.Option("--adapter", help="auto (default): derive the adapter (scale, "
                                                           "clearance, reach, margin) from the two interfaces; "
                                                           "none: no adapter")]
StrictOpt = Annotated[bool, typer.Option("--strict", help="refuse any adapter: fail unless the layers fit "
                                                          "as they are")]
ScaleOpt = Annotated[float | None, typer.Option("--scale", help="adapter scale: planner metres per controller "
                                                                "metre (overrides the derived one)")]
ReachOpt = Annotated[float | None, typer.Option("--reach", min=0.0, help="adapter reach: the longest "
                                                                     "subgoal (controller metres) the "
                                                                     "controller is handed; farther ones "
                                                                     "are shortened")]
MarginOpt = Annotated[int | None, typer.Option("--margin", min=0, max=16, help="adapter margin: free cells "
                                                                           "around the layout the planner "
                                                                           "may plan on (the arm's table "
                                                                           "extends past its grid)")]
ClearanceOpt = Annotated[float | None, typer.Option("--clearance", min=0.0, help="adapter clearance: grow "
                                                                             "the planner's obstacles by "
                                                                             "this many controller metres "
                                                                             "(a body that is not a point)")]
HorizonOpt = Annotated[int | None, typer.Option("--horizon", min=1, help="steps per subgoal H (default: "
                                                                         "the controller's)")]


def _compat_table(result: Any) -> Table:
    p, c = result.planner_interface, result.controller_interface
    bad = {m.field.split("[")[0]: m for m in result.mismatches}
    cell = c.extra.get("cell_size")
    rows = [("subgoal.dims", list(p.subgoal.dims), list(c.subgoal.dims)),
            ("subgoal.frame", p.subgoal.frame, c.subgoal.frame),
            ("subgoal.units", p.subgoal.units, c.subgoal.units),
            ("subgoal.bounds", [list(b) for b in p.subgoal.bounds], [list(b) for b in c.subgoal.bounds]),
            ("subgoal.threshold", p.subgoal.threshold, c.subgoal.threshold),
            ("grid.cell_size", p.grid.cell_size if p.grid else None, cell),
            ("horizon", p.horizon, c.horizon), ("body", p.body, c.body)]
    ok = "[green]ok[/green]" if result.ok else "[red]does not fit[/red]"
    table = Table(title=f"{result.planner.ref} → {result.controller.ref}: {ok}", title_justify="left")
    for col in ("field", "planner", "controller", "status"):
        table.add_column(col, overflow="fold")
    seen = set()
    for fld, pv, cv in rows:
        if fld in bad:
            m = bad[fld]
            seen.add(fld)
            table.add_row(f"[red]{m.field}[/red]", _fmt(m.planner_value), _fmt(m.controller_value),
                          f"[red]✗[/red] {m.why}")
        else:
            # horizon/body are informative; a field only one side declares was not compared
            compared = fld not in ("horizon", "body") and pv is not None and cv is not None
            table.add_row(fld, _fmt(pv), _fmt(cv), "✓" if compared else "")
    for m in result.mismatches:  # fields outside the summary rows (kind, grid, action, scale, ...)
        if m.field.split("[")[0] not in seen:
            table.add_row(f"[red]{m.field}[/red]", _fmt(m.planner_value), _fmt(m.controller_value),
                          f"[red]✗[/red] {m.why}")
    return table


def compose_cmd(
    planner: Annotated[str, typer.Option("--planner", help="planner ref: ball = planner/ball (its stable version)")],
    controller: Annotated[str, typer.Option("--controller",
                                            help="controller ref: ant = controller/ant (its stable version)")],
    check: Annotated[bool, typer.Option("--check", help="only check compatibility; save nothing")] = False,
    name: Annotated[str | None, typer.Option("--name", help="agent name (default <planner>-<controller>)")]
    = None,
    adapter: AdapterOpt = "auto",
    strict: StrictOpt = False,
    scale: ScaleOpt = None,
    horizon: HorizonOpt = None,
    reach: ReachOpt = None,
    margin: MarginOpt = None,
    clearance: ClearanceOpt = None,
    promote: PromoteOpt = False,
    as_json: JsonFlag = False,
    registry: RegistryOpt = None,
) -> None:
    """Check that a planner fits a controller and save the composed agent (agent/<name>).

    With no flags the adapter is derived from the two interfaces and printed field by field, with why;
    flags override single fields, --strict refuses any adapter. Saving never changes what the bare
    agent name resolves to (its stable version) unless --promote. Prints a structured diff and exits 1
    when the layers do not fit; --check makes no change.
    """
    from hide.composer import compose

    with _errors():
        reg = open_registry(registry)
        result = compose(reg, parse_ref(planner, "planner"), parse_ref(controller, "controller"), name=name,
                         adapter=_adapter_option(adapter), check_only=check, horizon=horizon,
                         reach=reach, margin=margin, clearance=clearance, strict=strict, promote=promote,
                         scale=scale)
    if as_json:
        typer.echo(json.dumps(result.to_dict(), indent=2))
    else:
        console = _console()
        console.print(_compat_table(result))
        _print_derivation(console, result)
        for note in result.notes:
            console.print(f"note: {note}")
        if result.proposed_adapter is not None:
            console.print("hint: the layers need an adapter; drop --strict/--adapter none to insert the derived "
                          "one, or give --scale X")
        if result.agent is not None:
            console.print(f"saved {result.agent.ref} (planner {result.planner.ref}, controller "
                          f"{result.controller.ref})")
            console.print(_stable_line(result.agent, result.stable))
        elif result.ok:
            console.print("fits (--check: nothing saved)")
    if not result.ok:
        raise typer.Exit(code=1)


def _print_derivation(console: Console, result: Any) -> None:
    """One line per adapter field: inserted (value, source, why) or not."""
    if not result.derivation:
        return
    inserted = result.adapter is not None
    console.print("adapter " + ("inserted:" if inserted else "— none inserted:"))
    for d in result.derivation:
        console.print(f"  {d.line()}")


def compat_cmd(
    as_json: JsonFlag = False,
    registry: RegistryOpt = None,
) -> None:
    """The matrix of every planner x controller: fits (as is / with the derived adapter), the adapter it
    would insert, and the success rates manifests record for the pair."""
    from hide.composer import compat_matrix

    with _errors():
        matrix = compat_matrix(open_registry(registry))
    if as_json:
        typer.echo(json.dumps(matrix, indent=2))
        return
    table = _wide_table(f"compatibility in {matrix['registry']} — {len(matrix['pairs'])} pairs (every set and "
                        "source: --json)")
    # planner over controller in one cell: two references side by side would not leave 80 columns room
    _ref_column(table, "planner → controller", [r for p in matrix["pairs"]
                                                for r in (p["planner"]["ref"] + " →", p["controller"]["ref"])])
    for col in ("fits", "adapter", "measured"):
        table.add_column(col, overflow="fold", min_width=len(col))
    for pair in matrix["pairs"]:
        fits = "as is" if pair["fits_as_is"] else ("adapter" if pair["fits"] else
                                                  "[red]no[/red]: " + ", ".join(m["field"] for m in pair["mismatches"]))
        adapter = "\n".join(f"{d['field']} {d['value']:.4g}" for d in pair["derivation"]
                             if d["value"] != (1.0 if d["field"] == "scale" else 0)) or "none"
        table.add_row(f"{pair['planner']['ref']} →\n{pair['controller']['ref']}", fits, adapter,
                      _measured(pair["measured"]), end_section=True)
    _console().print(table)


def _measured(measured: list[dict[str, Any]]) -> str:
    """The success rates manifests record for a pair, in brief: the range over every set, and how many."""
    rates = [v["success_rate"] for m in measured for v in m["sets"].values()]
    if not rates:
        return "-"
    low, high = 100 * min(rates), 100 * max(rates)
    span = f"{low:.1f} %" if low == high else f"{low:.1f}-{high:.1f} %"
    return f"{span} ({len(rates)} set{'s' if len(rates) != 1 else ''})"


# ------------------------------------------------------------------------------------------------
# eval
# ------------------------------------------------------------------------------------------------
def eval_cmd(
    mazes: Annotated[Path | None, typer.Option("--mazes", help=".maze file (or a bundled one by name: complex, "
                                                               "random-8x8, validation/random-8x8, ...), maze_map "
                                                               "JSON, ROS map_server YAML or OccupancyGrid JSON to "
                                                               "evaluate on (maze agents)")]
    = None,
    tasks_file: Annotated[Path | None, typer.Option("--tasks", help="reacher task file (3-D agents; e.g. "
                                                                    "agents/data/validation/reacher3d.json)")]
    = None,
    ref: Annotated[str | None, typer.Argument(help="a composed agent, e.g. agent/ball-ant "
                                                   "(or give --planner and --controller)")] = None,
    episodes: Annotated[int | None, typer.Option("--episodes", min=1,
                                                 help="episodes, one per layout in turn (default: one each)")]
    = None,
    seed: Annotated[int, typer.Option("--seed", help="base seed; episode i uses seed + i")] = 0,
    max_steps: Annotated[int | None, typer.Option("--max-steps", min=1, help="primitive steps per episode "
                                                  "(default: 1000 in mazes, 300 for the reacher)")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the results as JSON to this file")]
    = None,
    planner: Annotated[str | None, typer.Option("--planner", help="planner ref (instead of REF)")] = None,
    controller: Annotated[str | None, typer.Option("--controller", help="controller ref (instead of REF)")]
    = None,
    adapter: AdapterOpt = "auto",
    strict: StrictOpt = False,
    scale: ScaleOpt = None,
    horizon: HorizonOpt = None,
    reach: ReachOpt = None,
    margin: MarginOpt = None,
    clearance: ClearanceOpt = None,
    map_cell: Annotated[float, typer.Option("--map-cell", min=0.001, help="ROS/OccupancyGrid maps: map metres "
                                            "per maze cell (a cell is a wall if any map cell in it is)")] = 1.0,
    registry: RegistryOpt = None,
) -> None:
    """Greedy evaluation on a maze file: success rate, steps; --json writes the contract's record.

    A 3-D (joint-space) agent such as agent/reacher3d runs on reacher tasks instead: --tasks FILE (the first
    --episodes of it), or --episodes N tasks drawn from --seed. With --planner/--controller the adapter is derived
    from their interfaces as `hide compose` does."""
    from hide.composer import CompositionError, assemble, open_agent

    with _errors():
        if (ref is None) == (planner is None and controller is None):
            raise RefError("give either an agent REF or both --planner and --controller")
        if ref is None and (planner is None or controller is None):
            raise RefError("--planner and --controller go together")
        if mazes is not None and tasks_file is not None:
            raise RefError("give --mazes (maze agents) or --tasks (3-D agents), not both")
        if mazes is not None:
            from hide.agents.layouts import maze_file

            try:
                mazes = maze_file(mazes)  # a file, or a bundled one by name: --mazes complex
            except FileNotFoundError as exc:
                raise RefError(f"--mazes {exc}") from None
        if tasks_file is not None and not tasks_file.is_file():
            raise RefError(f"--tasks {tasks_file}: no such file")
        if json_out is not None:
            _check_writable_file("--json", json_out)
        reg = open_registry(registry)
        if ref is not None:
            agent, res, resolved = open_agent(reg, parse_ref(ref, "agent"))
            label = str(res.ref)
        else:
            try:
                agent, comp, resolved = assemble(reg, parse_ref(planner, "planner"),
                                                 parse_ref(controller, "controller"),
                                                 _adapter_option(adapter), horizon, reach, margin,
                                                 clearance, strict, scale)
            except CompositionError as exc:
                _console().print(_compat_table(exc.composition))
                raise
            label = f"{comp.planner.ref} + {comp.controller.ref}"
            _print_derivation(_console(), comp)
        body = agent.controller.interface().body
        rank = agent.planner.interface().grid.rank
        if max_steps is None:
            from hide.agents.reacher3d.env import EPISODE_STEPS

            max_steps = EPISODE_STEPS if rank == 3 else 1000
        if rank == 3:
            result, source, count = _evaluate_tasks(agent, tasks_file, mazes, episodes, seed, max_steps, label)
            where = {"tasks": source, "layouts": count}
        else:
            if mazes is None:
                raise RefError(f"{label} plans on mazes: give --mazes FILE" + (" (--tasks is for 3-D agents)"
                                                                              if tasks_file is not None else ""))
            from hide.agents.layouts import read_layouts

            layouts = read_layouts(mazes, map_cell)
            n = episodes or len(layouts)
            result = _evaluate_with_progress(agent, body, layouts, n, seed, max_steps, label)
            source, where = str(mazes), {"mazes": str(mazes), "layouts": len(layouts)}
    record = result.to_dict(with_records=True)
    from hide.artifact import code_version

    record.update({"seed": seed, "resolved": resolved, **where, "code": code_version(),
                   "max_steps": max_steps, "body": body, "horizon": agent.horizon,
                   "adapter": getattr(agent.adapter, "to_dict", lambda: None)()})
    table = Table(title=f"eval {label} on {source} ({body})", title_justify="left", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value", overflow="fold")
    rate = record["success_rate"]
    for k, v in (("episodes", record["episodes"]), ("successes", record["successes"]),
                 ("success rate", f"{rate:.3f}"),
                 ("mean steps (successes)", _fmt(record["mean_steps_success"])),
                 ("causes", _fmt(record.get("causes"))), ("seed", seed), ("max steps", max_steps),
                 ("wall clock (s)", f"{record.get('wall_clock_s', 0.0):.1f}")):
        table.add_row(k, _fmt(v))
    for r in resolved:
        table.add_row("resolved", f"{r['ref']}  sha256 {_short(r['sha256'])} (in full: --json)")
    _console().print(table)
    if json_out is not None:
        with _errors():
            json_out.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
        typer.echo(f"wrote {json_out}")


def _check_writable_file(option: str, path: Path) -> None:
    """Before any work: ``path``'s folder exists and is writable and ``path`` is not a folder (nothing is
    created here, no parent folders ever)."""
    import os

    parent = path.parent
    if not parent.is_dir():
        raise RefError(f"{option} {path}: no such folder {parent} (create it first)")
    if path.is_dir():
        raise RefError(f"{option} {path}: is a folder; give a file name")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise RefError(f"{option} {path}: not writable")


def _evaluate_with_progress(agent: Any, body: str, layouts: list, episodes: int, seed: int, max_steps: int,
                            label: str) -> Any:
    from hide.hierarchy import evaluate

    with _progress_bar(label, episodes) as progress:
        return evaluate(agent, body, layouts, episodes=episodes, seed=seed, max_steps=max_steps,
                        progress=progress)


@contextlib.contextmanager
def _progress_bar(label: str, episodes: int) -> Any:
    """A stderr progress bar (episodes done, success so far) yielding the ``progress(done, total, record)``
    callback the evaluation loops call."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("success {task.fields[rate]}"), TimeElapsedColumn()]
    console = Console(stderr=True)
    with Progress(*columns, console=console, disable=not sys.stderr.isatty(), transient=True) as bar:
        task = bar.add_task(f"eval {label}", total=episodes, rate="-")
        wins = [0]

        def progress(done: int, total: int, record: Any) -> None:
            wins[0] += bool(record.success)
            bar.update(task, completed=done, rate=f"{wins[0] / done:.2f}")

        yield progress


def _evaluate_tasks(agent: Any, tasks_file: Path | None, mazes: Path | None, episodes: int | None, seed: int,
                    max_steps: int, label: str) -> tuple[Any, str, int]:
    """A 3-D agent on reacher tasks: ``(EvalResult, where the tasks came from, how many)``."""
    from hide.agents.reacher3d.env import Reacher3DEnv
    from hide.agents.reacher3d.tasks import generate_tasks, load_tasks
    from hide.hierarchy import evaluate_tasks

    if mazes is not None:
        raise RefError(f"{label} plans on 3-D joint-space grids: evaluate it on reacher tasks (--tasks FILE, or "
                       "--episodes N --seed S), not --mazes")
    if tasks_file is not None:
        try:
            tasks = load_tasks(tasks_file)
        except ValueError as exc:
            raise RefError(str(exc)) from None
        tasks, source = tasks[:episodes] if episodes else tasks, str(tasks_file)
    elif episodes:
        Console(stderr=True).print(f"drawing {episodes} reacher tasks from seed {seed} (collision checks) ...")
        tasks, source = generate_tasks(episodes, seed), f"generated from seed {seed}"
    else:
        raise RefError("a 3-D agent needs --tasks FILE or --episodes N (tasks drawn from --seed)")
    with _progress_bar(label, len(tasks)) as progress:
        result = evaluate_tasks(agent, tasks, seed=seed, max_steps=max_steps, env=Reacher3DEnv(max_steps=max_steps),
                                progress=progress)
    return result, source, len(tasks)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the app."""
    app.command("list")(list_cmd)
    app.command("show")(show_cmd)
    app.command("verify")(verify_cmd)
    app.command("alias")(alias_cmd)
    app.command("import")(import_cmd)
    app.command("compose")(compose_cmd)
    app.command("compat")(compat_cmd)
    app.command("eval")(eval_cmd)
