"""The ``hide`` command line: one typer app, each command group in its own module."""

from __future__ import annotations

import os

# One BLAS thread per process, set before numpy loads (an explicit OPENBLAS_NUM_THREADS wins): numpy's small
# products (a controller's act) split over OpenBLAS threads that spin on the other core, 1.1-1.4x slower end to
# end; trainers use more cores as processes (`hide sweep --backend processes`) or the collector's threads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import typer  # noqa: E402

from hide.cli import demo, hf, maze, registry, report, serve, sweep, train, video

app = typer.Typer(
    name="hide",
    help="Modular hierarchical RL (HiDe): train, publish, compose, evaluate and serve planners and controllers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

for module in (demo, maze, train, sweep, report, registry, serve, video, hf):  # hf after registry: wraps import
    module.register(app)


def package_version() -> str:
    """The installed distribution's version (``pyproject.toml``): :data:`hide.__version__`."""
    from hide import __version__

    return __version__


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"hide {package_version()}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """Modular hierarchical RL (HiDe): train, publish, compose, evaluate and serve planners and controllers."""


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
