"""Storage of the registry: ``<root>/<kind>/<name>/<version>/`` artifact directories plus aliases.

:class:`Store` knows files, hashes, references and aliases, and nothing of what the artifacts become when
they run: it never builds a layer or an agent. :class:`hide.registry.Registry` (composition) adds
that — loading layers and agents, and verifying a version by rebuilding it (``docs/architecture.md``).

Layout::

    <root>/planner/ball/1/{model.safetensors,manifest.json}
    <root>/planner/ball/2/...
    <root>/planner/ball/aliases.json        {"stable": 1}
    <root>/.staging/<host>-<pid>-<random>/  in-flight publishes (ignored by list/resolve)

Where it lives: ``Store(DIR)`` (``--registry DIR``) or ``$HIDE_REGISTRY`` is one root, read and written.
``Store()`` with neither is the **user's registry over the bundled one**: writes (publish, import, compose,
alias) go to :func:`user_root` (``$HIDE_HOME/models``, ``$HIDE_HOME`` defaulting to the user's data folder,
``~/.local/share/hide``), and reads search it, then the bundled registry (:func:`bundled_root`), which is
never written — neither ``site-packages/hide/bundled_models`` nor a checkout's git-tracked ``models/``. The
two are one version space: a version published into the user's registry takes the next number after the
bundled ones, and an alias set there (``hide alias planner/ball@6 stable``) overrides the bundled alias.

Versions are integers, immutable once published. ``latest`` always means the highest published
version (it is computed, never stored, so it cannot go stale); user aliases such as ``stable`` move only
through :meth:`Store.alias`. A bare reference (``agent/ball-arm``, no ``@``) resolves to ``@stable``
where the name has that alias, else to the highest version; :meth:`Store.keep_stable` wraps a publish
so that it never changes what a bare reference resolves to (``docs/composition.md``).

Publishing is atomic and safe under concurrency without a lock: the artifact is fully written into a
private staging directory inside the root, then moved into place with one ``os.rename`` onto the next
version number. ``rename`` onto an existing (non-empty) version directory fails, so two publishers that
race for the same number see exactly one winner; the loser rewrites its manifest with the next number
and tries again. A process killed at any point leaves either nothing or a complete version — at most a
stale staging directory, which the next publish removes (its owner's pid is gone).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hide.artifact import (
    KINDS,
    MANIFEST,
    WEIGHTS,
    Artifact,
    ArtifactError,
    load_artifact,
    read_manifest,
    utc_now,
    write_artifact_files,
    write_manifest,
)
from hide.cards import write_card
from hide.faults import pause_point
from hide.refs import LATEST, NAME_RE, STABLE, Ref, parse_ref, validate_alias, validate_name

if TYPE_CHECKING:
    import torch

ENV_VAR = "HIDE_REGISTRY"
HOME_VAR = "HIDE_HOME"
STAGING = ".staging"
ALIASES = "aliases.json"
STALE_AFTER_S = 24 * 3600.0
"""Staging dirs of another host (shared filesystem) whose pid cannot be checked count as stale after this."""


class NotFoundError(ArtifactError):
    """A reference that names nothing in the registry (exit code 1 in the CLI)."""


def bundled_root() -> Path:
    """The bundled registry: ``hide_registry/bundled_models``, which is the repository's ``models/`` (a
    symbolic link in a checkout, package data in an installed wheel). Read-only for :class:`Store`."""
    return (Path(__file__).parent / "bundled_models").resolve()  # beside this module, in hide/


def hide_home() -> Path:
    """``$HIDE_HOME``, else ``$XDG_DATA_HOME/hide``, else ``~/.local/share/hide``."""
    env = os.environ.get(HOME_VAR)
    if env:
        return Path(env).expanduser()
    data = os.environ.get("XDG_DATA_HOME")
    return (Path(data).expanduser() if data else Path.home() / ".local" / "share") / "hide"


def user_root() -> Path:
    """The user's registry, where a default :class:`Store` writes: ``hide_home() / "models"``."""
    return hide_home() / "models"


def default_root() -> Path:
    """``$HIDE_REGISTRY`` if set, else the bundled registry (what a default :class:`Store` reads last)."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    return bundled_root()


@dataclass(frozen=True)
class Resolved:
    """A reference resolved to one exact version."""

    ref: Ref
    """With an integer ``selector``: ``planner/ball@3``."""
    path: Path
    manifest: dict[str, Any] = field(compare=False, repr=False)
    requested: str = ""
    """What the user asked for (``planner/ball@stable``)."""

    @property
    def kind(self) -> str:
        return self.ref.kind

    @property
    def name(self) -> str:
        return self.ref.name

    @property
    def version(self) -> int:
        assert isinstance(self.ref.selector, int)
        return self.ref.selector

    @property
    def sha256(self) -> str:
        return self.manifest["sha256"]

    def record(self) -> dict[str, Any]:
        """The exact identity of this version, as written into agent manifests and eval JSON."""
        return {"ref": str(self.ref), "kind": self.kind, "name": self.name, "version": self.version,
                "sha256": self.sha256, "layer_type": self.manifest.get("layer_type")}


@dataclass
class Entry:
    """One ``kind/name`` in the registry."""

    kind: str
    name: str
    versions: list[int]
    aliases: dict[str, int]

    @property
    def latest(self) -> int | None:
        return max(self.versions) if self.versions else None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


class Store:
    """The registry's storage rooted at a directory (see the module docstring for the layout and guarantees).

    Users and the CLI use its composition-side subclass :class:`hide.registry.Registry`; a bare
    :class:`Store` checks only files (framing, schema, sha256, location) on load and import.
    """

    def __init__(self, root: str | os.PathLike[str] | None = None) -> None:
        self.read_only: tuple[Path, ...] = ()
        """Registries searched after :attr:`root`, never written (the bundled one, for a default store)."""
        if root is not None:
            self.root = Path(root).expanduser()
        elif os.environ.get(ENV_VAR):
            self.root = default_root()
        else:
            self.root = user_root()
            bundled = bundled_root()
            if self.root.resolve() != bundled:
                self.read_only = (bundled,)

    def __repr__(self) -> str:
        extra = "".join(f", read_only={str(r)!r}" for r in self.read_only)
        return f"{type(self).__name__}({str(self.root)!r}{extra})"

    @property
    def roots(self) -> tuple[Path, ...]:
        """Every registry a read searches, in order: :attr:`root` (written), then :attr:`read_only`."""
        return (self.root, *self.read_only)

    def describe(self) -> str:
        """The roots as one phrase for messages: ``/a`` or ``/a (then /b, read-only)``."""
        rest = ", ".join(map(str, self.read_only))
        return f"{self.root} (then {rest}, read-only)" if rest else str(self.root)

    # ---------------------------------------------------------------------------------------------
    # reading
    # ---------------------------------------------------------------------------------------------
    def _name_dir(self, kind: str, name: str) -> Path:
        """Where ``kind/name`` is written: under :attr:`root`."""
        if kind not in KINDS:
            raise ArtifactError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
        return self.root / kind / validate_name(name)

    def _name_dirs(self, kind: str, name: str) -> list[Path]:
        """Where ``kind/name`` is read, in search order (every root)."""
        first = self._name_dir(kind, name)
        return [first, *(r / kind / name for r in self.read_only)]

    @staticmethod
    def _dir_versions(d: Path) -> list[int]:
        if not d.is_dir():
            return []
        return [int(p.name) for p in d.iterdir() if p.name.isdigit() and (p / MANIFEST).is_file()]

    def _version_dir(self, kind: str, name: str, version: int) -> Path:
        """The directory of one version: in the first root that has it."""
        for d in self._name_dirs(kind, name):
            if (d / str(version) / MANIFEST).is_file():
                return d / str(version)
        return self._name_dir(kind, name) / str(version)

    def versions(self, kind: str, name: str) -> list[int]:
        """Published versions of ``kind/name`` in every root, ascending (empty if none)."""
        return sorted({v for d in self._name_dirs(kind, name) for v in self._dir_versions(d)})

    @staticmethod
    def _read_aliases(path: Path) -> dict[str, int]:
        if not path.is_file():
            return {}
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ArtifactError(f"{path} is not valid JSON: {exc}") from exc
        return {str(k): int(v) for k, v in data.items()}

    def aliases(self, kind: str, name: str) -> dict[str, int]:
        """User aliases of ``kind/name`` (``latest`` is computed, not listed here); an alias set in
        :attr:`root` overrides the same alias of a read-only registry."""
        merged: dict[str, int] = {}
        for d in reversed(self._name_dirs(kind, name)):
            merged.update(self._read_aliases(d / ALIASES))
        return merged

    def resolve(self, ref: str | Ref, kind: str | None = None) -> Resolved:
        """The exact version a reference names; :class:`NotFoundError` listing what exists otherwise."""
        parsed = ref if isinstance(ref, Ref) else parse_ref(ref, kind)
        versions = self.versions(parsed.kind, parsed.name)
        if not versions:
            known = [e.name for e in self.list(parsed.kind)]
            hint = f"; {parsed.kind}s here: {', '.join(known)}" if known else f"; no {parsed.kind}s published"
            raise NotFoundError(f"{parsed.base} not found in registry {self.describe()}{hint}")
        sel = parsed.selector
        if parsed.bare and sel == LATEST:
            sel = STABLE if STABLE in self.aliases(parsed.kind, parsed.name) else LATEST
        if sel == LATEST:
            version = versions[-1]
        elif isinstance(sel, int):
            if sel not in versions:
                raise NotFoundError(f"{parsed.base}@{sel} not found; versions: "
                                    f"{', '.join(map(str, versions))}")
            version = sel
        else:
            aliases = self.aliases(parsed.kind, parsed.name)
            if sel not in aliases:
                names = ", ".join([LATEST, *sorted(aliases)])
                raise NotFoundError(f"{parsed.base} has no alias {sel!r}; aliases: {names}")
            version = aliases[sel]
            if version not in versions:
                raise NotFoundError(f"alias {parsed.base}@{sel} points at version {version}, which is "
                                    "missing")
        path = self._version_dir(parsed.kind, parsed.name, version)
        return Resolved(Ref(parsed.kind, parsed.name, version), path, read_manifest(path),
                        requested=str(ref))

    def list(self, kind: str | None = None) -> list[Entry]:
        """Every ``kind/name`` with at least one version, sorted; ``kind`` filters."""
        if kind is not None and kind not in KINDS:
            raise ArtifactError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
        out = []
        for k in [kind] if kind else KINDS:
            names = {d.name for root in self.roots if (root / k).is_dir() for d in (root / k).iterdir()
                     if d.is_dir() and NAME_RE.match(d.name)}  # staging/temp dirs start with '.'
            for name in sorted(names):
                versions = self.versions(k, name)
                if versions:
                    out.append(Entry(k, name, versions, self.aliases(k, name)))
        return out

    def load(self, ref: str | Ref, kind: str | None = None) -> Artifact:
        """The verified artifact a reference names (sha256, schema and keys checked: :meth:`checked`)."""
        return self.checked(ref, kind)[1]

    def checked(self, ref: str | Ref, kind: str | None = None) -> tuple[Resolved, Artifact]:
        """The version a reference names and its artifact, checked as storage can: files, sha256, schema,
        tensor table, and that it is stored where its manifest says."""
        resolved = self.resolve(ref, kind)
        artifact = load_artifact(resolved.path)
        self._check_location(resolved, artifact.manifest)
        return resolved, artifact

    @staticmethod
    def _check_location(resolved: Resolved, manifest: dict[str, Any]) -> None:
        # A directory copied by hand under another name/version would otherwise pass every hash check.
        got = (manifest.get("kind"), manifest.get("name"), manifest.get("version"))
        want = (resolved.kind, resolved.name, resolved.version)
        if got != want:
            raise ArtifactError(f"{resolved.path}: manifest says {got[0]}/{got[1]}@{got[2]} but it is stored "
                                f"as {want[0]}/{want[1]}@{want[2]}")

    # ---------------------------------------------------------------------------------------------
    # writing
    # ---------------------------------------------------------------------------------------------
    def publish(self, kind: str, name: str, tensors: dict[str, torch.Tensor], manifest: dict[str, Any],
                metadata: dict[str, str] | None = None) -> Resolved:
        """Publish a new version of ``kind/name``; returns the version it got (atomic, concurrent-safe)."""
        def fill(stage: Path, base: dict[str, Any]) -> dict[str, Any]:
            return write_artifact_files(stage, tensors, base, metadata)

        return self._publish(kind, name, manifest, fill)

    def import_artifact(self, directory: str | os.PathLike[str], kind: str | None = None,
                        name: str | None = None) -> Resolved:
        """Publish an exported (unversioned) artifact directory as a new version, byte for byte.

        The weights file is copied unchanged, so the sha256 a training run reported stays valid. Verified
        before anything is written (files, then :meth:`verify_artifact`).
        """
        src = Path(directory)
        artifact, mkind, target_name = self._verified_import(src, kind, name)
        return self._import_bytes(src, artifact, mkind, target_name)

    def import_or_find(self, directory: str | os.PathLike[str], kind: str | None = None,
                       name: str | None = None) -> tuple[Resolved, bool]:
        """:meth:`import_artifact`, unless a version with the same weights (sha256) exists: then that one.

        Returns ``(version, created)``. Idempotent under concurrency (processes included): the check and
        the publish hold the name's lock, so N identical uploads make exactly one version.
        """
        src = Path(directory)
        artifact, mkind, target_name = self._verified_import(src, kind, name)
        name_dir = self._name_dir(mkind, target_name)
        name_dir.mkdir(parents=True, exist_ok=True)
        with _locked(name_dir / ".publish.lock"):
            for v in reversed(self.versions(mkind, target_name)):
                res = self.resolve(Ref(mkind, target_name, v))
                if res.sha256 == artifact.sha256:
                    return res, False
            return self._import_bytes(src, artifact, mkind, target_name), True

    def _verified_import(self, src: Path, kind: str | None, name: str | None) -> tuple[Artifact, str, str]:
        artifact = load_artifact(src)  # framing, schema, sha256, tensor table: before anything is written
        mkind = artifact.manifest["kind"]
        if kind is not None and kind != mkind:
            raise ArtifactError(f"{src} holds a {mkind}, not a {kind}")
        target_name = name or artifact.manifest.get("name")
        if not target_name or not isinstance(target_name, str):
            raise ArtifactError(f"{src}: the manifest has no name; pass --name")
        validate_name(target_name)
        self.verify_artifact(artifact)
        return artifact, mkind, target_name

    def verify_artifact(self, artifact: Artifact) -> None:
        """What an import checks beyond the files, before anything is written: nothing here (storage knows
        no layer types); :class:`hide.registry.Registry` rebuilds the layer or verifies the agent."""

    @contextlib.contextmanager
    def staging(self) -> Iterator[Path]:
        """A private directory inside the registry's staging area, removed afterwards — and, if this process
        is killed first, by the next publish or :meth:`clean_staging` (its pid is in the name)."""
        stage = self._new_stage()
        try:
            yield stage
        finally:
            shutil.rmtree(stage, ignore_errors=True)

    def _import_bytes(self, src: Path, artifact: Artifact, mkind: str, target_name: str) -> Resolved:
        data = (src / WEIGHTS).read_bytes()

        def fill(stage: Path, base: dict[str, Any]) -> dict[str, Any]:
            with open(stage / WEIGHTS, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            base["imported"] = {"from": str(src.resolve()), "at": utc_now()}
            return base

        return self._publish(mkind, target_name, dict(artifact.manifest), fill)

    def _publish(self, kind: str, name: str, manifest: dict[str, Any],
                 fill: Callable[[Path, dict[str, Any]], dict[str, Any]]) -> Resolved:
        name_dir = self._name_dir(kind, name)
        self.clean_staging()
        stage = self._new_stage()
        try:
            base = dict(manifest, kind=kind, name=name, version=None)
            final = fill(stage, base)
            name_dir.mkdir(parents=True, exist_ok=True)
            pause_point("staged")
            below = max((v for d in self._name_dirs(kind, name)[1:] for v in self._dir_versions(d)), default=0)
            for _ in range(10_000):
                existing = [int(p.name) for p in name_dir.iterdir() if p.name.isdigit()]
                version = max([*existing, below]) + 1
                final["version"] = version
                write_manifest(stage, final)
                write_card(stage, final)  # the model card (README.md), generated from the manifest
                try:
                    os.rename(stage, name_dir / str(version))
                except OSError as exc:
                    if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
                        continue  # another publisher took this number first: take the next
                    raise ArtifactError(f"could not publish into {name_dir}: {exc.strerror}") from exc
                _fsync_dir(name_dir)
                return Resolved(Ref(kind, name, version), name_dir / str(version), final,
                                requested=f"{kind}/{name}")
            raise ArtifactError(f"could not claim a version number in {name_dir}")
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            raise

    def _new_stage(self) -> Path:
        staging = self.root / STAGING
        staging.mkdir(parents=True, exist_ok=True)
        stage = staging / f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:12]}"
        stage.mkdir()
        return stage

    def clean_staging(self) -> list[Path]:
        """Remove staging dirs whose publisher is gone (dead pid on this host, or older than a day)."""
        staging = self.root / STAGING
        removed: list[Path] = []
        if not staging.is_dir():
            return removed
        host = socket.gethostname()
        for d in staging.iterdir():
            owner_host, _, rest = d.name.rpartition("-")[0].rpartition("-")
            try:
                pid = int(rest)
            except ValueError:
                pid = -1
            try:
                age = time.time() - d.stat().st_mtime
            except FileNotFoundError:
                continue  # its publisher just finished
            stale = (owner_host == host and pid > 0 and not _pid_alive(pid)) or age > STALE_AFTER_S
            if stale:
                shutil.rmtree(d, ignore_errors=True)
                removed.append(d)
        return removed

    def alias(self, ref: str | Ref, alias: str, kind: str | None = None) -> Resolved:
        """Point ``alias`` (e.g. ``stable``) at the version ``ref`` resolves to; returns that version."""
        validate_alias(alias)
        resolved = self.resolve(ref, kind)
        self._set_alias(resolved.kind, resolved.name, alias, resolved.version)
        return resolved


    @contextlib.contextmanager
    def keep_stable(self, kind: str, name: str) -> Iterator[None]:
        """Publish inside this block without changing what bare ``kind/name`` resolves to.

        Before: a name with versions but no ``stable`` alias gets ``stable`` → its current highest version
        (what a bare reference meant until now). After: a name created by the block gets ``stable`` → its
        first version. A name that has ``stable`` keeps it where it is; only :meth:`alias` moves it.
        """
        self.pin_stable(kind, name)
        yield
        self.pin_stable(kind, name)

    def pin_stable(self, kind: str, name: str) -> int | None:
        """Give ``kind/name`` a ``stable`` alias at its highest version if it has none; returns where
        ``stable`` points (``None``: no versions)."""
        versions = self.versions(kind, name)
        if versions:
            self._set_alias(kind, name, STABLE, versions[-1], only_if_missing=True)
        return self.aliases(kind, name).get(STABLE)

    def _set_alias(self, kind: str, name: str, alias: str, version: int, only_if_missing: bool = False) -> None:
        name_dir = self._name_dir(kind, name)
        name_dir.mkdir(parents=True, exist_ok=True)  # a name only a read-only registry has so far
        with _locked(name_dir / ".aliases.lock"):
            if only_if_missing and alias in self.aliases(kind, name):
                return
            aliases = self._read_aliases(name_dir / ALIASES)  # only this root's: read-only ones stay theirs
            aliases[alias] = version
            tmp = name_dir / f".{ALIASES}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
            tmp.write_text(json.dumps(dict(sorted(aliases.items())), indent=2) + "\n", encoding="utf-8")
            os.replace(tmp, name_dir / ALIASES)  # atomic: readers see the old or the new file


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every filesystem supports fsync on directories
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    # The alias file is read-modify-write; the lock serialises concurrent `hide alias` calls.
    with open(path, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
