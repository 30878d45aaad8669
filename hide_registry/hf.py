"""Hugging Face Hub folders: ``hide export REF --format hf DIR`` and ``hide import DIR``.

A published version leaves the registry as a folder laid out the way ``huggingface_hub``'s ``ModelHubMixin``
(and the Hub's model pages) read a model repository::

    DIR/config.json          what ModelHubMixin hands to ``__init__``: the version's identity and its full manifest
    DIR/model.safetensors    the published weights file, byte for byte (its sha256 is the manifest's)
    DIR/README.md            the model card, with YAML metadata: library_name, license, tags, model-index
    DIR/planner/, controller/   (an agent only) its two layers, each a folder like this one

Nothing here needs ``huggingface_hub`` or the network: upload the folder with ``huggingface-cli upload`` or
``HfApi().upload_folder``, download one with ``snapshot_download``, and :func:`import_hf` reads it back.
Importing verifies before it writes: the weights must hash to the sha256 that ``config.json`` and its manifest
name, and the store then checks the artifact as it checks any import (schema, tensor table). The imported
version's weights are byte-identical to the exported ones. An agent's layers are imported first (or found, when
a version with the same weights exists); if they get other version numbers than they had, the agent is
recomposed with exactly its recorded adapter and H, so its references stay true (its sha256 then differs:
the seal names the versions). The bare name's stable version never moves unless ``promote``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hide.artifact import MANIFEST, WEIGHTS, ArtifactError, read_manifest
from hide.cards import CARD, read_record, render_card
from hide.refs import STABLE, Ref
from hide.store import Resolved, Store

CONFIG = "config.json"
FORMAT = "hide.hf/1"
"""``config.json``'s ``format``: the layout above."""
ROLES = ("planner", "controller")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def hf_config(manifest: dict[str, Any]) -> dict[str, Any]:
    """``config.json`` of an exported version: identity at the top (what a Hub page or a script reads first),
    the full manifest under ``manifest`` (what :func:`import_hf` restores)."""
    return {"format": FORMAT, "library_name": "hide",
            "hide_ref": f"{manifest['kind']}/{manifest['name']}@{manifest['version']}",
            "kind": manifest["kind"], "name": manifest["name"], "version": manifest["version"],
            "layer_type": manifest.get("layer_type"), "sha256": manifest["sha256"], "manifest": manifest}


def is_hf_folder(directory: str | os.PathLike[str]) -> bool:
    """Whether ``directory`` is an exported HF folder (``config.json`` in this format, no ``manifest.json``)."""
    d = Path(directory)
    if not (d / CONFIG).is_file() or (d / MANIFEST).exists():
        return False
    try:
        return json.loads((d / CONFIG).read_text(encoding="utf-8")).get("format") == FORMAT
    except (OSError, UnicodeDecodeError, ValueError, AttributeError):
        return False


def _write_folder(store: Store, resolved: Resolved, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    manifest = resolved.manifest
    source = resolved.path / WEIGHTS
    if _sha256(source) != manifest["sha256"]:
        raise ArtifactError(f"{resolved.ref}: {source} does not hash to its manifest's sha256; run hide verify")
    shutil.copyfile(source, out / WEIGHTS)
    (out / CONFIG).write_text(json.dumps(hf_config(manifest), indent=2) + "\n", encoding="utf-8")
    record: dict[str, Any] = {}
    for root in getattr(store, "roots", None) or [store.root]:
        record = read_record(root)
        if record:
            break
    (out / CARD).write_text(render_card(manifest, record), encoding="utf-8")
    return [out / CONFIG, out / WEIGHTS, out / CARD]


def export_hf(store: Store, ref: str | Ref, directory: str | os.PathLike[str]) -> list[Path]:
    """Write the version ``ref`` names as an HF folder at ``directory`` (which must not exist, or be empty).

    The folder is complete or absent: it is written beside ``directory`` and renamed into place. Returns the
    files written. An agent's folder holds its layers in ``planner/`` and ``controller/``."""
    resolved = store.resolve(ref)
    target = Path(directory)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise ArtifactError(f"{target} exists and is not an empty folder; export into a new one")
    if not target.parent.is_dir():
        raise ArtifactError(f"{target.parent} is not a folder")
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        written = _write_folder(store, resolved, stage)
        if resolved.kind == "agent":
            for role in ROLES:
                rec = (resolved.manifest.get("layers") or {}).get(role) or {}
                layer = store.resolve(Ref(role, str(rec.get("name")), int(rec.get("version", 0))))
                if layer.sha256 != rec.get("sha256"):
                    raise ArtifactError(f"{resolved.ref}: its {role} {layer.ref} no longer has the sha256 it was "
                                        "composed with")
                written += _write_folder(store, layer, stage / role)
        if target.exists():
            target.rmdir()
        os.replace(stage, target)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return [target / p.relative_to(stage) for p in written]


@dataclass
class Imported:
    """What :func:`import_hf` did: the version it published (or found), and for an agent its layers."""

    resolved: Resolved
    created: bool
    stable: Resolved
    layers: dict[str, Resolved] = field(default_factory=dict)
    recomposed: bool = False
    """An agent whose layers got other version numbers: recomposed with its recorded adapter and H."""


def read_hf_folder(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest an HF folder carries, after checking that its weights hash to it (nothing is written)."""
    d = Path(directory)
    if not d.is_dir():
        raise ArtifactError(f"{d} is not a folder")
    for name in (CONFIG, WEIGHTS):
        if not (d / name).is_file():
            raise ArtifactError(f"{d} has no {name}: not an exported Hugging Face folder (hide export --format hf)")
    try:
        config = json.loads((d / CONFIG).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ArtifactError(f"{d / CONFIG} is not valid JSON: {exc}") from exc
    if not isinstance(config, dict) or config.get("format") != FORMAT or not isinstance(config.get("manifest"), dict):
        raise ArtifactError(f"{d / CONFIG}: not a hide export (format {FORMAT!r} with a manifest)")
    manifest = config["manifest"]
    sha = _sha256(d / WEIGHTS)
    if not (sha == manifest.get("sha256") == config.get("sha256")):
        raise ArtifactError(f"{d / WEIGHTS} hashes to {sha}, but {CONFIG} names {config.get('sha256')} (manifest: "
                            f"{manifest.get('sha256')}); the folder was changed after export")
    return manifest


def _import_one(store: Store, directory: Path, kind: str | None, name: str | None,
                find: bool) -> tuple[Resolved, bool]:
    manifest = read_hf_folder(directory)
    with tempfile.TemporaryDirectory(prefix=".hide-hf-") as tmp:
        stage = Path(tmp)
        shutil.copyfile(directory / WEIGHTS, stage / WEIGHTS)
        (stage / MANIFEST).write_text(json.dumps(manifest, indent=2), encoding="utf-8")
        read_manifest(stage)  # the schema, before the store sees it
        target = name or manifest.get("name")
        with store.keep_stable(kind or manifest["kind"], str(target)):
            if find:
                return store.import_or_find(stage, kind, name)
            return store.import_artifact(stage, kind, name), True


def import_hf(store: Store, directory: str | os.PathLike[str], kind: str | None = None, name: str | None = None,
              promote: bool = False) -> Imported:
    """Publish an HF folder (:func:`export_hf`) into ``store`` as the next version of kind/name (weights
    byte-identical); an agent's layers first (found by sha256 where the registry has them)."""
    d = Path(directory)
    manifest = read_hf_folder(d)
    layers: dict[str, Resolved] = {}
    recomposed = False
    if manifest.get("kind") == "agent":
        recorded = manifest.get("layers") or {}
        for role in ROLES:
            if not (d / role).is_dir():
                raise ArtifactError(f"{d} is an agent without its {role}/ folder; export it with hide export")
            layers[role], _ = _import_one(store, d / role, role, str((recorded.get(role) or {}).get("name")), True)
        same = all(layers[r].version == int((recorded.get(r) or {}).get("version", -1))
                   and layers[r].sha256 == (recorded.get(r) or {}).get("sha256") for r in ROLES)
        if same:
            resolved, created = _import_one(store, d, kind, name, False)
        else:  # the seal names layer versions: recompose with exactly the recorded adapter and H
            from hide.composer import Adapter, compose

            config = manifest.get("config") or {}
            adapter = Adapter.from_dict(config["adapter"]) if config.get("adapter") else "none"
            result = compose(store, layers["planner"].ref, layers["controller"].ref, name=name or manifest["name"],
                             adapter=adapter, horizon=config.get("horizon"), results=manifest.get("results") or {},
                             pick=False)
            if result.agent is None:
                raise ArtifactError(f"{d}: its layers do not fit as recorded: "
                                    f"{', '.join(m.field for m in result.mismatches)}")
            resolved, created, recomposed = result.agent, True, True
    else:
        resolved, created = _import_one(store, d, kind, name, False)
    if promote:
        store.alias(resolved.ref, STABLE)
    stable = store.resolve(Ref(resolved.kind, resolved.name, STABLE))
    return Imported(resolved, created, stable, layers, recomposed)
