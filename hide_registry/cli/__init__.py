"""The ``hide`` command line: one typer app, each command group in its own module."""

from __future__ import annotations

import typer

from hide.cli import demo, maze, registry, report, serve, sweep, train, video

app = typer.Typer(
    name="hide",
    help="Modular hierarchical RL (HiDe): train, publish, compose, evaluate and serve planners and controllers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for module in (demo, maze, train, sweep, report, registry, serve, video):
    module.register(app)


def main() -> None:
    """Run the ``hide`` command line; a missing optional extra ends it with a one-line message (exit 2)."""
    import sys

    from hide.extras import MissingExtraError, missing_extra_message

    try:
        app()
    except MissingExtraError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except ModuleNotFoundError as exc:
        message = missing_extra_message(exc.name or "")
        if message is None:
            raise
        typer.echo(f"error: {message}", err=True)
        sys.exit(2)
