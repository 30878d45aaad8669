"""`hide export REF --format hf DIR` and `hide import DIR` for Hugging Face folders (:mod:`hide.hf`).

``hide import`` stays the registry module's command: :func:`register` wraps it, adding ``--format`` (``auto``
by default: a folder with ``config.json`` in hide's HF format and no ``manifest.json`` is read as one), and
passes every other folder, and every other option, to it unchanged.
"""

from __future__ import annotations

import functools
import inspect
from pathlib import Path
from typing import Annotated, Any, get_type_hints

import typer

from hide.artifact import KINDS
from hide.cli.registry import RegistryOpt, _errors, _resolve_any, open_registry
from hide.refs import RefError

FORMATS = ("hf",)
IMPORT_FORMATS = ("auto", "hide", "hf")


def export_cmd(
    ref: Annotated[str, typer.Argument(help="what to export, e.g. planner/ball@6 or agent/ball-ant")],
    directory: Annotated[Path, typer.Argument(help="a new (or empty) folder to write")],
    fmt: Annotated[str, typer.Option("--format", help="hf: config.json + model.safetensors + README.md (model "
                                                      "card with a model-index), as huggingface_hub reads")] = "hf",
    registry: RegistryOpt = None,
) -> None:
    """Export a published version as a Hugging Face model folder (weights byte-identical; an agent with its
    two layers in planner/ and controller/). Read it back with `hide import DIR`."""
    from hide.hf import export_hf

    with _errors():
        if fmt not in FORMATS:
            raise RefError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        reg = open_registry(registry)
        resolved = _resolve_any(reg, ref)
        files = export_hf(reg, resolved.ref, directory)
    typer.echo(f"exported {resolved.ref} sha256 {resolved.sha256} to {directory} ({len(files)} files)")


def _import_hf(directory: Path, kind: str | None, name: str | None, promote: bool, registry: Path | None) -> None:
    from hide.hf import import_hf

    with _errors():
        if kind is not None and kind not in KINDS:
            raise RefError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
        reg = open_registry(registry, create=True)
        done = import_hf(reg, directory, kind, name, promote)
    for role, layer in done.layers.items():
        typer.echo(f"{role}: {layer.ref} sha256 {layer.sha256}")
    verb = "published" if done.created else "found"
    typer.echo(f"{verb} {done.resolved.ref} sha256 {done.resolved.sha256}"
               + (" (recomposed: its layers got other version numbers here)" if done.recomposed else ""))
    if done.stable.version == done.resolved.version:
        typer.echo(f"bare {done.resolved.ref.base} -> @{done.resolved.version} (stable)")
    else:
        typer.echo(f"bare {done.resolved.ref.base} still -> @{done.stable.version} (stable); use it as "
                   f"{done.resolved.ref} or move stable with --promote / hide alias {done.resolved.ref} stable")


def _with_format(original: Any) -> Any:
    """``hide import`` with ``--format``: HF folders here, everything else to ``original`` as it was."""
    hints = get_type_hints(original, include_extras=True)
    sig = inspect.signature(original)
    fmt_type = Annotated[str, typer.Option("--format", help="auto (default): an HF folder (config.json, "
                                                            "hide export --format hf) or an exported artifact "
                                                            "(manifest.json); hide; hf")]

    @functools.wraps(original)
    def wrapper(*args: Any, fmt: str = "auto", **kwargs: Any) -> Any:
        from hide.hf import is_hf_folder

        bound = sig.bind_partial(*args, **kwargs).arguments
        directory = Path(bound.get("directory", ""))
        with _errors():
            if fmt not in IMPORT_FORMATS:
                raise RefError(f"--format must be one of {', '.join(IMPORT_FORMATS)}, got {fmt!r}")
        if fmt == "hf" or (fmt == "auto" and is_hf_folder(directory)):
            return _import_hf(directory, bound.get("kind"), bound.get("name"), bool(bound.get("promote")),
                              bound.get("registry"))
        return original(*args, **kwargs)

    params = [p.replace(annotation=hints.get(p.name, p.annotation)) for p in sig.parameters.values()]
    params.append(inspect.Parameter("fmt", inspect.Parameter.KEYWORD_ONLY, default="auto", annotation=fmt_type))
    wrapper.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
    wrapper.__annotations__ = {**hints, "fmt": fmt_type}
    wrapper.__doc__ = (original.__doc__ or "").rstrip() + ("\n\n    A Hugging Face folder (hide export --format hf) "
                                                            "is read as one: --format hf, or auto.")
    return wrapper


def register(app: typer.Typer) -> None:
    """Add `hide export`, and `--format` to `hide import` (registered by the registry module before this)."""
    app.command("export")(export_cmd)
    for info in app.registered_commands:
        if info.name == "import" and info.callback is not None:
            info.callback = _with_format(info.callback)
