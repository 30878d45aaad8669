"""`hide video`: record one greedy episode of a composed agent as an mp4/gif (top-down view)."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add ``hide video``."""

    @app.command("video")
    def video(
        agent: str = typer.Argument(..., help="Composed agent, e.g. agent/ball-arm."),
        mazes: Path = typer.Option(..., "--mazes", help=".maze file holding the layouts to try (or a bundled "
                                                            "one by name: complex, ...)."),
        out: Path = typer.Option(..., help="Output .mp4 or .gif."),
        find: str = typer.Option("any", help="Record the first episode (from --start) whose outcome is "
                                             "'success', 'failure' or 'any'."),
        start: int = typer.Option(0, help="First layout index to try (episode i uses layout i and seed + i)."),
        tries: int = typer.Option(50, min=1, help="How many layouts to try before giving up."),
        seed: int = typer.Option(0, help="Base seed (as in hide eval: episode i uses seed + i)."),
        max_steps: int = typer.Option(500, min=1, help="Primitive steps per episode."),
        size: int = typer.Option(360, min=64, help="Frame height and width (pixels)."),
        every: int = typer.Option(1, min=1, help="Keep every n-th frame."),
        registry: Path = typer.Option(None, envvar="HIDE_REGISTRY", help="Registry directory (default: yours, "
                                      "$HIDE_HOME/models, over the bundled one)."),
    ) -> None:
        """Episodes are run without rendering until one matches --find, then that episode is re-run
        (same layout and seed: the greedy agent is deterministic) and rendered."""
        from hide.agents.layouts import maze_file, read_layouts
        from hide.agents.maze import MazeError
        from hide.agents.render import save_video
        from hide.artifact import ArtifactError
        from hide.composer import open_agent
        from hide.hierarchy import make_env, run_episode

        if find not in ("success", "failure", "any"):
            raise typer.BadParameter(f"--find must be success, failure or any, got {find!r}")
        from hide.cli.registry import open_registry
        from hide.refs import RefError

        try:
            mazes = maze_file(mazes)
            layouts = read_layouts(mazes)
            hier, resolved, _ = open_agent(open_registry(registry), agent)
        except (ArtifactError, MazeError, FileNotFoundError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2 if isinstance(exc, RefError) else 1) from None
        body = hier.controller.interface().body
        env = make_env(body, layouts, max_steps, render_mode="rgb_array", render_size=(size, size))
        for i in range(start, min(start + tries, len(layouts))):
            record = run_episode(env, hier, layouts[i], seed + i, max_steps)
            if find == "any" or (find == "success") == record.success:
                break
        else:
            typer.echo(f"error: no {find} among layouts {start}..{start + tries - 1}", err=True)
            raise typer.Exit(1)
        frames: list = []

        def grab(e: object) -> None:
            if len(frames) == 0 or grab.count % every == 0:  # type: ignore[attr-defined]
                frames.append(env.render())
            grab.count += 1  # type: ignore[attr-defined]

        grab.count = 0  # type: ignore[attr-defined]
        again = run_episode(env, hier, layouts[i], seed + i, max_steps, on_step=grab)
        path = save_video(frames, out, fps=env.metadata["render_fps"] / every)
        info = {"agent": str(resolved.ref), "layout_index": i, "layout": layouts[i].name, "seed": seed + i,
                "success": again.success, "cause": again.cause, "steps": again.steps, "frames": len(frames),
                "video": str(path)}
        path.with_suffix(".json").write_text(json.dumps(info, indent=2))
        typer.echo(json.dumps(info))
