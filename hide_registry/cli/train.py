"""`hide train`: joint HiDe training, resumable (run the same command again to continue)."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import typer


def _parse_overrides(items: list[str], config_cls: type) -> dict[str, object]:
    """``key=value`` pairs → typed overrides of a training config dataclass (types from its fields)."""
    types = {f.name: f.type for f in fields(config_cls)}
    out: dict[str, object] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in types:
            raise typer.BadParameter(f"{item!r}: expected key=value with key one of {sorted(types)}")
        parse = {"int": int, "float": float, "str": str, "bool": lambda r: r.lower() in ("1", "true", "yes"),
                 "tuple[int, ...]": lambda r: tuple(int(v) for v in r.split(","))}[str(types[key])]
        try:
            out[key] = parse(raw)
        except ValueError as exc:
            raise typer.BadParameter(f"{item!r}: {exc}") from exc
    return out


def register(app: typer.Typer) -> None:
    """Add ``hide train``."""

    @app.command("train")
    def train(
        body: str = typer.Argument(..., help="Body to train: ball or ant (planner and controller, jointly), "
                                                 "or arm (the push controller, on the empty table)."),
        maze: str = typer.Option("complex", help="Suite whose training layout is used: simple or complex."),
        seed: int = typer.Option(0, help="Random seed (numpy, torch, environment)."),
        episodes: int = typer.Option(None, help="Training episodes (default: the config's)."),
        run_dir: Path = typer.Option(None, help="Where checkpoints and logs go (default runs/<body>-<maze>-s<seed>)."),
        set_: list[str] = typer.Option([], "--set", help="Override any TrainConfig field: --set planner_updates=20."),
        stop_after: float = typer.Option(None, help="Stop (after checkpointing) after this many minutes."),
        until_episode: int = typer.Option(None, min=1, help="Pause (after checkpointing) at this episode; run "
                                                            "again with a larger value, or without, to go on."),
        progress: bool = typer.Option(True, help="Show a progress bar."),
    ) -> None:
        """Train planner and controller jointly (HAC hindsight, resumable checkpoints, periodic evaluation);
        for ``arm``, the push controller alone (HER with scripted demonstrations, no obstacles)."""
        from hide_registry.training.hac import TrainConfig, Trainer
        from hide_registry.training.push_training import PushTrainConfig, PushTrainer
        from hide_registry.training.export import export_run

        if body not in ("ball", "ant", "arm"):
            raise typer.BadParameter(f"unknown body {body!r}; expected ball, ant or arm")
        overrides = _parse_overrides(set_, PushTrainConfig if body == "arm" else TrainConfig)
        if episodes is not None:
            overrides["episodes"] = episodes
        if body == "arm":
            config = PushTrainConfig(seed=seed, **overrides)
            run_dir = run_dir or Path("runs") / f"arm-table-s{seed}"
        else:
            config = TrainConfig(body=body, maze=maze, seed=seed, **overrides)
            run_dir = run_dir or Path("runs") / f"{body}-{maze}-s{seed}"
        try:
            trainer = PushTrainer(config, run_dir) if body == "arm" else Trainer(config, run_dir)
        except ValueError as exc:  # e.g. the run folder holds a run with another config
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from exc
        if trainer.counters.episode:
            typer.echo(f"resuming {run_dir} at episode {trainer.counters.episode} "
                       f"({trainer.counters.env_steps:,} env steps)")
        counters = trainer.train(progress=progress, stop_after_s=None if stop_after is None else stop_after * 60,
                                 until_episode=until_episode)
        export = export_run(trainer)
        typer.echo(json.dumps({"run_dir": str(run_dir), "episode": counters.episode,
                               "env_steps": counters.env_steps, "wall_clock_s": round(counters.wall_clock_s, 1),
                               "reached_target_at": getattr(counters, "reached_target_at", None),
                               "export": {k: str(v) for k, v in export.items()}}, indent=2))
