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

# The paper's test sets with the reference's step caps (simple/random mazes 500, complex 1000).
TEST_SETS: dict[str, tuple[str, str | None, int]] = {
    "complex/training": ("complex", "training", 1000),
    "complex/backward": ("complex", "backward", 1000),
    "complex/flipped": ("complex", "flipped", 1000),
    "complex/rotated": ("complex", "rotated", 1000),
    "complex/random": ("complex-random", None, 500),
    "simple/training": ("simple", "training", 500),
    "simple/backward": ("simple", "backward", 500),
    "simple/flipped": ("simple", "flipped", 500),
    "simple/rotated": ("simple", "rotated", 500),
}


def _layouts(name: str) -> tuple[list[Any], int]:
    from agents.layouts import SUITES, complex_random

    suite, variant, cap = TEST_SETS[name]
    return ([SUITES[suite][variant]] if variant else complex_random()), cap


def load_run_agent(run_dir: Path, clearance: float = 0.0) -> tuple[Any, dict[str, Any]]:
    """The hierarchical agent exported by a training run (``<run>/export/{planner,controller}``);
    ``clearance`` (metres): the planner plans on the maze with its obstacles grown by that much (the
    composer's adapter field of that name)."""
    from hide_registry.artifact import load_artifact
    from hide_registry.composer import Adapter
    from hide_registry.hierarchy import HierarchicalAgent
    from hide_registry.layers import build_layer

    layers, manifests = {}, {}
    for kind in ("planner", "controller"):
        artifact = load_artifact(run_dir / "export" / kind)
        layers[kind], manifests[kind] = build_layer(artifact), artifact.manifest
    adapter = Adapter(clearance=clearance) if clearance else None
    return HierarchicalAgent(layers["planner"], layers["controller"], adapter=adapter), manifests


def evaluate_run(run_dir: Path, test_sets: list[str], episodes: int, seed: int,
                 clearance: float = 0.0) -> dict[str, Any]:
    from hide_registry.hierarchy import evaluate

    agent, manifests = load_run_agent(run_dir, clearance)
    body = agent.controller.interface().body
    out: dict[str, Any] = {"run_dir": str(run_dir), "training": manifests["planner"].get("training", {}),
                           "sha256": {k: m["sha256"] for k, m in manifests.items()}, "sets": {}}
    if clearance:
        out["adapter"] = {"clearance": clearance}
    for name in test_sets:
        layouts, cap = _layouts(name)
        n = max(episodes, len(layouts)) if len(layouts) > 1 else episodes
        result = evaluate(agent, body, layouts, episodes=n, seed=seed, max_steps=cap)
        out["sets"][name] = result.to_dict()
    return out


def record_results(run_dir: Path, results: dict[str, Any]) -> None:
    """Write evaluation results into a run's exported manifests (atomically; the weights are untouched);
    a run that exported only a controller (the arm's) has only that one."""
    for kind in ("planner", "controller"):
        path = run_dir / "export" / kind / "manifest.json"
        if kind == "planner" and not path.exists():
            continue
        manifest = json.loads(path.read_text())
        manifest["results"] = results
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(manifest, indent=2))
        tmp.replace(path)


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
        runs: list[Path] = typer.Argument(..., help="Training run folders (each with export/ from hide train)."),
        out: Path = typer.Option(..., help="Output stem, e.g. results/ball-complex → .json and -curve.png."),
        sets: str = typer.Option(",".join(TEST_SETS), help="Comma-separated test sets."),
        episodes: int = typer.Option(20, help="Episodes per single-layout set (the random set: one per layout)."),
        seed: int = typer.Option(0, help="Evaluation seed (reset noise)."),
        write_manifests: bool = typer.Option(False, help="Record each run's results in its export/ manifests."),
        clearance: float = typer.Option(0.0, min=0.0, help="Grow the planner's obstacles by this many metres "
                                                            "(the composer's clearance adapter)."),
    ) -> None:
        """Evaluate each run greedily on the test sets; write mean ± std over runs and a learning curve."""
        from rich.console import Console
        from rich.table import Table

        chosen = [s.strip() for s in sets.split(",") if s.strip()]
        unknown = [s for s in chosen if s not in TEST_SETS]
        if unknown:
            raise typer.BadParameter(f"unknown test sets {unknown}; known: {list(TEST_SETS)}")
        t0 = time.perf_counter()
        if write_manifests and clearance:
            raise typer.BadParameter("--write-manifests records the layers' own results; drop --clearance")
        per_run = [evaluate_run(run, chosen, episodes, seed, clearance) for run in runs]
        table = summarise(per_run)
        out.parent.mkdir(parents=True, exist_ok=True)
        curve = plot_learning_curves(runs, out.with_name(out.name + "-curve.png"))
        command = ("hide report " + " ".join(str(r) for r in runs) + f" --out {out} --episodes {episodes} "
                   f"--seed {seed}" + (f" --sets {sets}" if chosen != list(TEST_SETS) else "")
                   + (f" --clearance {clearance:g}" if clearance else ""))
        record = {"command": command, "machine": platform.processor() or platform.machine(),
                  "eval_wall_clock_s": round(time.perf_counter() - t0, 1), "summary": table, "runs": per_run}
        out.with_suffix(".json").write_text(json.dumps(record, indent=2))
        if write_manifests:
            for run, result in zip(runs, per_run, strict=True):
                record_results(run, {"command": command, "sets": result["sets"]})
        view = Table(title=f"{len(runs)} run(s): success rate and steps to goal (mean ± std over runs)")
        for col in ("test set", "success %", "steps (successes)", "outcomes (all runs)"):
            view.add_column(col)
        for name, row in table.items():
            steps = "–" if row["steps_mean"] is None else f"{row['steps_mean']:.0f} ± {row['steps_std']:.0f}"
            causes = ", ".join(f"{k} {v}" for k, v in row["causes"].items())
            view.add_row(name, f"{100 * row['success_mean']:.1f} ± {100 * row['success_std']:.1f}", steps, causes)
        Console().print(view)
        typer.echo(f"wrote {out.with_suffix('.json')} and {curve}")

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

    from agents.grid import GridFrame, occupancy
    from agents.layouts import SUITES
    from agents.maze import Layout
    from planners.plots import plot_window_cases, plot_window_over_training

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
