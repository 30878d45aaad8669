"""`hide sweep train` and `hide sweep eval`: seeds × layouts × agents as cells, sequential or on a local Ray."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

BackendOpt = Annotated[str, typer.Option("--backend", help="sequential (this process, one cell after another), "
                                         "processes (--num-cpus single-threaded processes side by side) or ray "
                                         "(a local Ray, --num-cpus cells at a time; pip install 'hide[ray]')")]
CpusOpt = Annotated[int, typer.Option("--num-cpus", min=1, help="processes / Ray: cells at a time (one CPU each)")]
OutOpt = Annotated[Path, typer.Option("--out", help="sweep folder: cells/<id>.json per finished cell, sweep.json "
                                      "at the end; run the same command again to resume")]
SeedsOpt = Annotated[list[int], typer.Option("--seed", help="a seed (repeat for several)")]


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(2)


def _run(sweep: object, backend: str, num_cpus: int) -> None:
    from hide.sweep import Sweep, SweepError

    assert isinstance(sweep, Sweep)
    try:
        records = sweep.run(backend, num_cpus)
    except SweepError as exc:
        typer.echo(f"error: {exc}", err=True)
        typer.echo("the finished cells are kept; run the same command again to retry the others", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"wrote {sweep.out / 'sweep.json'} ({len(records)} cells)")


def register(app: typer.Typer) -> None:
    """Add ``hide sweep``."""
    sweep_app = typer.Typer(help="Run training seeds or evaluations (agents x layouts x seeds) as a sweep, "
                            "sequentially or on a local Ray; resumable.", no_args_is_help=True)
    app.add_typer(sweep_app, name="sweep")

    @sweep_app.command("train")
    def train(
        body: Annotated[str, typer.Argument(help="ball or ant")],
        out: OutOpt,
        seeds: SeedsOpt,
        maze: Annotated[str, typer.Option(help="suite whose training layout is used")] = "complex",
        episodes: Annotated[int | None, typer.Option(help="training episodes (default: the config's)")] = None,
        set_: Annotated[list[str], typer.Option("--set", help="config override, as for hide train")] = [],  # noqa: B006
        run_dir: Annotated[str | None, typer.Option("--run-dir", help="run folder per seed; {body}, {maze}, "
                                                    "{seed}, {method} are filled in (default: hide train's, "
                                                    "runs/{body}-{maze}-s{seed}, or "
                                                    "runs/{method}-{body}-{maze}-s{seed} for hac and hiro)")]
        = None,
        method: Annotated[str, typer.Option(help="hide (HiDe's trainer), or hac or hiro (the flat HRL baselines "
                                            "of the paper's Table I), as for hide train")] = "hide",
        backend: BackendOpt = "sequential",
        num_cpus: CpusOpt = 2,
    ) -> None:
        """One `hide train` per seed (each resumes from its own checkpoint if it was interrupted)."""
        from hide.cli.train import parse_overrides
        from hide.sweep import Sweep, train_cells, train_config, train_config_class

        if body not in ("ball", "ant"):
            raise _fail(f"hide sweep train runs ball or ant, not {body!r}")
        try:
            overrides = parse_overrides(set_, train_config_class(method))
            if episodes is not None:
                overrides["episodes"] = episodes
            for s in seeds:
                train_config(method, body, maze, s, overrides)  # every cell's config is valid
            sweep = Sweep(train_cells(body, maze, seeds, overrides, run_dir, method=method), out)
        except (ValueError, KeyError) as exc:
            raise _fail(str(exc).strip('"')) from None
        _run(sweep, backend, num_cpus)

    @sweep_app.command("eval")
    def eval_(
        out: OutOpt,
        seeds: SeedsOpt,
        agents: Annotated[list[str], typer.Option("--agent", help="a composed agent (repeat for several)")],
        mazes: Annotated[list[Path], typer.Option("--mazes", help="a maze file (repeat for several)")],
        episodes: Annotated[int | None, typer.Option(min=1, help="episodes per cell (default: one per layout)")]
        = None,
        max_steps: Annotated[int, typer.Option("--max-steps", min=1, help="primitive steps per episode")] = 1000,
        registry: Annotated[Path | None, typer.Option("--registry", help="registry root")] = None,
        backend: BackendOpt = "sequential",
        num_cpus: CpusOpt = 2,
    ) -> None:
        """One `hide eval` per agent x maze file x seed."""
        from hide.artifact import ArtifactError
        from hide.refs import RefError, parse_ref
        from hide.registry import Registry
        from hide.sweep import Sweep, eval_cells

        missing = [str(m) for m in mazes if not m.is_file()]
        if missing:
            raise _fail(f"--mazes: no such file: {', '.join(missing)}")
        try:
            reg = Registry(registry)
            # exact versions: a resumed sweep evaluates what the first run did, and a typo fails now, not in a worker
            exact = [str(reg.resolve(parse_ref(a, "agent"), "agent").ref) for a in agents]
            sweep = Sweep(eval_cells(exact, mazes, seeds, episodes=episodes, max_steps=max_steps,
                                     registry=reg.root), out)
        except (RefError, ArtifactError, ValueError, KeyError, OSError) as exc:
            raise _fail(str(exc).strip('"')) from None
        _run(sweep, backend, num_cpus)
