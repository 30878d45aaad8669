"""`hide demo`: the main job on the bundled models — evaluate a composed agent and draw what it did."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add ``hide demo``."""

    @app.command("demo")
    def demo(
        agent: str = typer.Option("agent/ball-ball", help="Composed agent to run (from the registry)."),
        suite: str = typer.Option("complex", help="Maze suite: simple or complex (its four layouts)."),
        out: Path = typer.Option(Path("out/demo"), help="Folder for the pictures and the JSON summary."),
        seed: int = typer.Option(0, help="Seed of the episodes' reset noise."),
        registry: Path = typer.Option(None, envvar="HIDE_REGISTRY", help="Registry directory (default: yours, "
                                      "$HIDE_HOME/models, over the bundled one)."),
    ) -> None:
        """Run the bundled agent greedily on each layout of a suite; save trajectory and value-map pictures.

        Each layout's outcome is printed on stderr as it finishes."""
        from rich.console import Console
        from rich.table import Table

        from hide.agents.grid import GridFrame, occupancy
        from hide.agents.layouts import SUITES
        from hide.agents.render import plot_trajectory
        from hide.artifact import ArtifactError
        from hide.cli.registry import open_registry
        from hide.composer import open_agent
        from hide.hierarchy import evaluate
        from hide.planners.plots import plot_plan
        from hide.refs import RefError

        console, log = Console(), Console(stderr=True, highlight=False)
        if suite not in SUITES:
            raise typer.BadParameter(f"unknown suite {suite!r}; expected one of {sorted(SUITES)}")

        def fail(message: str, code: int = 1) -> typer.Exit:
            typer.echo(f"error: {message}", err=True)
            return typer.Exit(code)

        try:
            hier, resolved, layers = open_agent(open_registry(registry), agent)
        except ArtifactError as exc:
            raise fail(str(exc), 2 if isinstance(exc, RefError) else 1) from None
        body = hier.controller.interface().body
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise fail(f"--out {out}: cannot create it: {exc.strerror}", 2) from None
        n = len(SUITES[suite])
        log.print(f"demo: {resolved.ref} ({body}) on the {n} layouts of the {suite} maze suite -> {out}/")
        table = Table(title=f"{resolved.ref} ({body}) on the {suite} maze suite")
        for col in ("layout", "success", "steps", "subgoals", "picture"):
            table.add_column(col)
        summary = []
        for i, (variant, layout) in enumerate(SUITES[suite].items(), start=1):
            started = time.monotonic()
            log.print(f"[{i}/{n}] {suite}/{variant}: running ...")
            result = evaluate(hier, body, [layout], episodes=1, seed=seed, keep_trajectories=True)
            record = result.records[0]
            log.print(f"[{i}/{n}] {suite}/{variant}: {'success' if record.success else record.cause} in "
                      f"{record.steps} steps ({time.monotonic() - started:.1f} s)")
            picture = plot_trajectory(layout, 4.0, record.trajectory, out / f"{suite}-{variant}.png",
                                      subgoals=record.subgoals,
                                      title=f"{resolved.ref}: {suite}/{variant} — "
                                            f"{'success' if record.success else record.cause} in {record.steps} steps")
            table.add_row(variant, "yes" if record.success else f"no ({record.cause})", str(record.steps),
                          str(len(record.subgoals)), str(picture))
            summary.append({"layout": f"{suite}/{variant}", "success": record.success, "steps": record.steps,
                            "cause": record.cause})
        # The planner's view at the start of the training layout: value map, window, chosen subgoal.
        layout = SUITES[suite]["training"]
        planner = hier.planner
        ppc = planner.interface().grid.pixels_per_cell
        grid, frame = occupancy(layout, ppc), GridFrame.for_layout(layout, 4.0, ppc)
        start, goal = (layout.cell_center(*layout.start, 4.0), layout.cell_center(*layout.goal, 4.0))
        plan = planner.plan(grid, frame, start, goal)
        plan_png = plot_plan(grid, plan, out / f"{suite}-plan.png", frame.world_to_pixel(start),
                             frame.world_to_pixel(goal), title=f"{resolved.ref}: value map and window")
        console.print(table)
        console.print(f"planner view: {plan_png}")
        (out / "summary.json").write_text(json.dumps({"agent": resolved.record(), "layers": layers,
                                                      "episodes": summary}, indent=2))
        console.print(f"summary: {out / 'summary.json'}")
