"""`hide report`: evaluate trained runs on the paper's test suites; write results JSON and pictures."""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from hide.artifact import write_text_atomic
from hide.cli.registry import RegistryOpt


def record_results(run_dir: Path, results: dict[str, Any]) -> None:
    """Write evaluation results into a run's exported manifests (atomically; the weights are untouched);
    a run that exported only a controller (the arm's) has only that one."""
    for kind in ("planner", "controller"):
        path = run_dir / "export" / kind / "manifest.json"
        if kind == "planner" and not path.exists():
            continue
        manifest = json.loads(path.read_text())
        manifest["results"] = results
        write_text_atomic(path, json.dumps(manifest, indent=2))


def summarise(runs: list[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Mean ± std over runs (seeds) of success rate and of mean steps in successful episodes, and the
    episode outcomes (success / flipped / stuck / timeout …) summed over runs."""
    table: dict[str, dict[str, float | None]] = {}
    for name in runs[0]["sets"]:
        rates = [r["sets"][name]["success_rate"] for r in runs]
        steps = [r["sets"][name]["mean_steps_success"] for r in runs if r["sets"][name]["mean_steps_success"]]
        table[name] = {"success_mean": statistics.fmean(rates),
                       "success_std": statistics.pstdev(rates) if len(rates) > 1 else 0.0,
                       "steps_mean": statistics.fmean(steps) if steps else None,
                       "steps_std": statistics.pstdev(steps) if len(steps) > 1 else 0.0 if steps else None,
                       "causes": _sum_causes(r["sets"][name].get("causes", {}) for r in runs)}
    return table


def _sum_causes(per_run: Any) -> dict[str, int]:
    total: dict[str, int] = {}
    for causes in per_run:
        for cause, n in causes.items():
            total[cause] = total.get(cause, 0) + int(n)
    return dict(sorted(total.items()))


def plot_learning_curves(run_dirs: list[Path], path: Path, target: float = 0.9) -> Path:
    """Greedy evaluation success over env steps, one line per run."""
    import csv

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for run in run_dirs:
        rows = list(csv.DictReader((run / "progress.csv").open()))
        ax.plot([int(r["env_steps"]) for r in rows], [float(r["eval_success"]) for r in rows], marker=".",
                label=run.name)
    ax.axhline(target, color="grey", ls="--", lw=0.8)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("greedy success (training maze)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def register(app: typer.Typer) -> None:
    """Add ``hide report``."""

    @app.command("report")
    def report(
        runs: list[Path] = typer.Argument(None, help="Training run folders (each with export/ from hide train): "
                                                     "one row, a member per run."),
        out: Path = typer.Option(..., help="Output stem, e.g. results/ball-complex → .json, .md (and -curve.png)."),
        row: list[str] = typer.Option(None, help="A table row LABEL=SPEC[,SPEC…]; SPEC is agent/NAME[@V], "
                                                 "run:PATH or PLANNER+CONTROLLER[?reach=R&clearance=C&margin=M]; "
                                                 "several specs = seeds. Repeatable."),
        label: str = typer.Option("HiDe (runs)", help="Label of the row made of RUNS."),
        sets: str = typer.Option("complex,simple", help="Evaluation sets or groups (complex, simple, harder, "
                                                        "scaling, table), comma-separated."),
        split: str = typer.Option("test", help="test, or validation (the twins choices are made on)."),
        episodes: int = typer.Option(None, help="Episodes per set (default: the set's own: 100 per fixed layout, "
                                                "one per random layout)."),
        write_manifests: bool = typer.Option(False, help="Record each run's results in its export/ manifests."),
        clearance: float = typer.Option(0.0, min=0.0, help="Grow the planner's obstacles by this many metres "
                                                            "for RUNS (the composer's clearance adapter)."),
        paper: bool = typer.Option(False, help="Add the paper's Table I rows (the ant) below ours."),
        reuse: list[Path] = typer.Option(None, help="A finished report's JSON whose cells are taken instead of "
                                                    "evaluated again where they measured the same layers "
                                                    "(sha256), set, split, episodes and seed. Repeatable."),
        registry: RegistryOpt = None,
    ) -> None:
        """Evaluate rows of agents greedily on the evaluation sets: success % (mean ± std over seeds,
        pooled 95 % Wilson interval) and steps to goal; writes STEM.json and STEM.md. Finished results are kept
        in STEM.partial.json as they come: run the same command again after a kill and it resumes."""
        from rich.console import Console
        from rich.table import Table

        from hide.agents.eval_sets import SPLITS, expand_sets
        from hide.comparison import (
            PAPER_TABLE_I,
            evaluate_rows,
            format_cell,
            markdown_table,
            parse_row,
        )
        from hide.registry import Registry

        try:
            chosen = expand_sets(sets)
            rows = [parse_row(r) for r in (row or [])]
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from exc
        if split not in SPLITS:
            raise typer.BadParameter(f"--split must be test or validation, got {split!r}")
        runs = list(runs or [])
        if runs:
            suffix = f"?clearance={clearance:g}" if clearance else ""
            rows.insert(0, parse_row(f"{label}=" + ",".join(f"run:{r}{suffix}" for r in runs)))
        if not rows:
            raise typer.BadParameter("give training run folders and/or --row LABEL=SPEC")
        if write_manifests and (clearance or len(rows) > 1):
            raise typer.BadParameter("--write-manifests records the runs' own results: no --clearance or --row")
        t0 = time.perf_counter()
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(out.name + ".partial.json")
        reuse = list(reuse or [])
        missing = [str(p) for p in reuse if not p.is_file()]
        if missing:
            raise typer.BadParameter(f"--reuse: no such record {', '.join(missing)}")
        try:
            record = evaluate_rows(Registry(registry), rows, chosen, split, episodes,  # type: ignore[arg-type]
                                   progress=lambda line: typer.echo(line, err=True), checkpoint=partial,
                                   reuse=reuse)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from exc
        command = "hide report " + " ".join(str(r) for r in runs) + f" --out {out}" + "".join(
            f" --row '{r}'" for r in (row or [])) + f" --sets {sets} --split {split}" + (
            f" --episodes {episodes}" if episodes else "") + (f" --clearance {clearance:g}" if clearance else "") + (
            f" --label '{label}'" if runs and label != "HiDe (runs)" else "") + "".join(f" --reuse {p}" for p in reuse)
        record = {"command": command.replace("  ", " "), "machine": platform.processor() or platform.machine(),
                  "eval_wall_clock_s": round(time.perf_counter() - t0, 1), **record}
        out.parent.mkdir(parents=True, exist_ok=True)
        written = [out.with_suffix(".json"), out.with_suffix(".md")]
        write_text_atomic(written[0], json.dumps(record, indent=2))
        paper_rows = PAPER_TABLE_I if paper else None
        write_text_atomic(written[1], f"Command: `{record['command']}` (split: {split})\n\nSuccess % — mean ± std over "
                      f"seeds [pooled 95 % Wilson interval]:\n\n{markdown_table(record, paper_rows)}\n\n"
                      f"Steps to goal (successful episodes):\n\n{markdown_table(record, steps=True)}\n")
        partial.unlink(missing_ok=True)
        if runs:
            written.append(plot_learning_curves(runs, out.with_name(out.name + "-curve.png")))
        if write_manifests:
            for member in record["rows"][0]["members"]:
                record_results(Path(member["spec"][4:]), {"command": record["command"], "split": split,
                                                          "sets": member["results"]})
        view = Table(title=f"success % on the {split} split: mean ± std over seeds, pooled 95 % Wilson interval "
                           "in brackets")
        view.add_column("method")
        for name in chosen:
            view.add_column(name)
        for r in record["rows"]:
            view.add_row(r["label"], *(format_cell(r["summary"][name]) for name in chosen))
        Console().print(view)
        typer.echo("wrote " + ", ".join(str(p) for p in written))

    @app.command("window-figures")
    def window_figures_cmd(
        run: Path = typer.Argument(..., help="A training run folder (with export/ and snapshots/)."),
        out: Path = typer.Option(..., help="Output stem, e.g. results/ball-window → -window-*.png and .json."),
    ) -> None:
        """Pictures of the learned window: Σ over training, and Σ in a corridor vs an open room."""
        record = window_figures(run, out)
        record["command"] = f"hide window-figures {run} --out {out}"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.with_suffix(".json").write_text(json.dumps(record, indent=2))
        typer.echo(json.dumps(record["across_layouts"], indent=2))
        typer.echo("wrote " + ", ".join(record["pictures"]))


# Probe cases for the window pictures: (title, rows north first, probe cell (row, col), goal cell).
WINDOW_CASES = [
    ("corridor (1 cell wide)", ("#########", "#.......#", "#########"), (1, 2), (1, 7)),
    ("open room", ("#########", "#.......#", "#.......#", "#.......#", "#.......#", "#.......#",
                   "#.......#", "#.......#", "#########"), (4, 2), (4, 7)),
    ("room, next to a wall", ("#########", "#.......#", "#.......#", "#.......#", "#.......#", "#.......#",
                              "#.......#", "#.......#", "#########"), (1, 2), (1, 7)),
    ("complex maze start", None, None, None),
]


def window_figures(run_dir: Path, out: Path) -> dict[str, Any]:
    """Σ over training (from the run's planner snapshots) and Σ across surroundings (final planner)."""
    from safetensors.torch import load_file

    from hide.agents.grid import GridFrame, occupancy
    from hide.agents.layouts import SUITES
    from hide.agents.maze import Layout
    from hide.comparison import load_run_agent
    from hide.planners.plots import plot_window_cases, plot_window_over_training

    agent, _ = load_run_agent(run_dir)
    planner = agent.planner
    ppc, cell = planner.config.pixels_per_cell, planner.config.cell_size
    cases = []
    for title, rows, probe, goal in WINDOW_CASES:
        if rows is None:
            layout = SUITES["complex"]["training"]
            probe, goal = layout.start, layout.goal
        else:
            layout = Layout(tuple(rows))
        cases.append((title, layout, probe, goal))

    def plan_case(layout: Any, probe: tuple[int, int], goal: tuple[int, int]) -> tuple[Any, Any, Any, Any]:
        grid, frame = occupancy(layout, ppc), GridFrame.for_layout(layout, cell, ppc)
        pos, g = layout.cell_center(*probe, cell), layout.cell_center(*goal, cell)
        return grid, planner.plan(grid, frame, pos, g), frame.world_to_pixel(pos), frame

    planned = [plan_case(layout, probe, goal) for _, layout, probe, goal in cases]
    across = plot_window_cases([p[0] for p in planned], [p[1] for p in planned], [p[2] for p in planned],
                               [c[0] for c in cases], out.with_name(out.name + "-window-layouts.png"))
    snaps = sorted((run_dir / "snapshots").glob("planner-*.safetensors"))
    episodes, sigmas = [], {c[0]: [] for c in cases}
    final_state = {k: v.clone() for k, v in planner.state_dict().items()}
    for snap in snaps:
        planner.load_state_dict(load_file(str(snap)))
        episodes.append(int(snap.stem.split("-")[1]))
        for (title, layout, probe, goal) in cases:
            sigmas[title].append(np.sqrt(np.diag(plan_case(layout, probe, goal)[1].covariance_px)))
    planner.load_state_dict(final_state)
    over = plot_window_over_training(episodes, {k: np.asarray(v) for k, v in sigmas.items()},
                                     out.with_name(out.name + "-window-training.png")) if snaps else None
    return {"across_layouts": {c[0]: np.sqrt(np.diag(p[1].covariance_px)).round(3).tolist()
                               for c, p in zip(cases, planned, strict=True)},
            "over_training": {"episodes": episodes,
                              "sigma_row_col": {k: np.asarray(v).round(3).tolist() for k, v in sigmas.items()}},
            "pictures": [str(across)] + ([str(over)] if over else [])}
