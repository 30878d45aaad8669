"""The artifact format (contract): one directory = ``model.safetensors`` + ``manifest.json``.

A layer version (planner, controller) or a composed agent is a directory holding

- ``model.safetensors`` — the weights (float32 tensors by the layer convention); its ``__metadata__``
  holds string values only (the safetensors rule), and never anything needed to rebuild the layer;
- ``manifest.json`` — schema :data:`SCHEMA`: ``kind``, ``name``, ``version``, ``layer_type``, ``config``
  (enough to rebuild the module), ``interface`` (:meth:`InterfaceSpec.to_dict`), ``tensors`` (key →
  shape/dtype), ``sha256`` of ``model.safetensors``, ``training``, ``results``, ``code_version`` and
  ``created`` (UTC ISO 8601).

Loading never unpickles: the weights file is parsed as safetensors only, after its header was checked
by hand (so a truncated or foreign file gets a message, not a crash) and its sha256 was compared with
the manifest. A pickle or ``torch.save`` zip offered in its place is refused by its magic bytes.
Every failure is an :class:`ArtifactError` whose message names the file, the bad value and the fix.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import subprocess
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hide.faults import pause_point

if TYPE_CHECKING:  # torch is imported lazily: `hide list/show/compose --check` never need it
    import torch

SCHEMA = "hide.artifact/1"
KNOWN_SCHEMAS = frozenset({SCHEMA})
KINDS = ("planner", "controller", "agent")
WEIGHTS = "model.safetensors"
MANIFEST = "manifest.json"
PICKLE_SUFFIXES = (".pkl", ".pickle", ".pt", ".pth", ".ckpt", ".bin", ".zip", ".npy", ".npz")


@lru_cache(maxsize=1)
def _dtypes() -> dict[Any, str]:
    """torch dtype → safetensors dtype name, for the manifest's tensor table."""
    import torch

    return {torch.float32: "F32", torch.float64: "F64", torch.float16: "F16", torch.bfloat16: "BF16",
            torch.int64: "I64", torch.int32: "I32", torch.int16: "I16", torch.int8: "I8",
            torch.uint8: "U8", torch.bool: "BOOL"}

_DTYPE_BYTES = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1,
                "U8": 1, "BOOL": 1}
_MAX_HEADER = 100 * 1024 * 1024  # the safetensors library's own limit


class ArtifactError(ValueError):
    """An artifact (or a reference to one) that cannot be used; the message says what and why."""


@dataclass
class Artifact:
    """A loaded, verified artifact: its manifest and its tensors (CPU)."""

    manifest: dict[str, Any]
    tensors: dict[str, torch.Tensor]
    path: Path | None = None
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return self.manifest["kind"]

    @property
    def sha256(self) -> str:
        return self.manifest["sha256"]


# --------------------------------------------------------------------------------------------
# manifests
# --------------------------------------------------------------------------------------------
def utc_now() -> str:
    """The current UTC time as ISO 8601 with a ``Z`` suffix (second resolution)."""
    return datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


@lru_cache(maxsize=1)
def code_version() -> dict[str, Any]:
    """The installed package version and, when run from a git checkout, the commit (and whether dirty)."""
    from importlib import metadata

    try:
        version = metadata.version("hide")
    except metadata.PackageNotFoundError:
        version = "unknown"
    out: dict[str, Any] = {"package": "hide", "version": version}
    repo = Path(__file__).resolve().parents[1]
    if (repo / ".git").exists():
        try:
            commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                                    text=True, timeout=5, check=True).stdout.strip()
            dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            out["git_commit"] = commit
            out["git_dirty"] = bool(dirty)
        except (OSError, subprocess.SubprocessError):
            pass  # no git binary or not a repo: the package version alone still identifies the code
    return out


def tensor_table(tensors: dict[str, torch.Tensor]) -> dict[str, dict[str, Any]]:
    """The manifest's ``tensors`` entry: key → ``{"shape": [...], "dtype": "F32"}``, sorted by key."""
    import torch

    dtypes = _dtypes()
    table = {}
    for key in sorted(tensors):
        t = tensors[key]
        if not isinstance(t, torch.Tensor):
            raise ArtifactError(f"tensor {key!r} is a {type(t).__name__}, not a torch.Tensor")
        if t.dtype not in dtypes:
            raise ArtifactError(f"tensor {key!r} has dtype {t.dtype}, which safetensors cannot store")
        table[key] = {"shape": list(t.shape), "dtype": dtypes[t.dtype]}
    return table


def make_manifest(*, kind: str, name: str, layer_type: str, config: dict[str, Any],
                  interface: dict[str, Any] | None, training: dict[str, Any] | None = None,
                  results: dict[str, Any] | None = None, version: int | None = None,
                  **extra: Any) -> dict[str, Any]:
    """A manifest with every contract field; ``tensors``/``sha256`` are filled in by :func:`save_artifact`."""
    if kind not in KINDS:
        raise ArtifactError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
    manifest = {
        "schema": SCHEMA, "kind": kind, "name": name, "version": version, "layer_type": layer_type,
        "config": config, "interface": interface, "tensors": {}, "sha256": None,
        "training": training or {}, "results": results or {}, "code_version": code_version(),
        "created": utc_now(),
    }
    manifest.update(extra)
    return manifest


def _check_json(manifest: dict[str, Any]) -> str:
    try:
        return json.dumps(manifest, indent=2, sort_keys=False, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise ArtifactError(f"manifest is not plain JSON (numbers, strings, lists, dicts; no NaN): {exc}") \
            from exc


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
def _fsync_write(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it and a rename: a reader never sees half."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        _fsync_write(tmp, text.encode())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def encode_weights(tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None) -> bytes:
    """Serialise tensors as safetensors bytes; ``metadata`` values must be strings."""
    from safetensors.torch import save as st_save

    metadata = dict(metadata or {})
    bad = {k: type(v).__name__ for k, v in metadata.items()
           if not isinstance(k, str) or not isinstance(v, str)}
    if bad:
        raise ArtifactError(f"safetensors __metadata__ holds strings only; non-string values: {bad}")
    tensor_table(tensors)  # dtype/type checks with a clear message before safetensors complains
    # clone(): safetensors refuses tensors that share storage (tied weights, views of one buffer).
    clean = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    return st_save(clean, metadata=metadata or None)


def write_artifact_files(directory: Path, tensors: dict[str, torch.Tensor], manifest: dict[str, Any],
                         metadata: dict[str, str] | None = None) -> dict[str, Any]:
    """Write both files into an existing (private, not yet visible) directory; returns the final manifest."""
    for key in ("kind", "name", "layer_type"):
        if not isinstance(manifest.get(key), str):
            raise ArtifactError(f"manifest field {key!r} must be a string, got {manifest.get(key)!r}")
    if manifest["kind"] not in KINDS:
        raise ArtifactError(f"unknown kind {manifest['kind']!r}; expected one of {', '.join(KINDS)}")
    # No name/version here: the same bytes (same sha256) are re-published under other names by import.
    meta = {"hide.schema": SCHEMA, "hide.kind": manifest["kind"], "hide.layer_type": manifest["layer_type"]}
    meta.update(metadata or {})
    blob = encode_weights(tensors, meta)
    final = dict(manifest)
    final.setdefault("schema", SCHEMA)
    final.setdefault("created", utc_now())
    final.setdefault("code_version", code_version())
    final["tensors"] = tensor_table(tensors)
    final["sha256"] = hashlib.sha256(blob).hexdigest()
    text = _check_json(final)
    _fsync_write(directory / WEIGHTS, blob)
    pause_point("written")
    _fsync_write(directory / MANIFEST, text.encode())
    return final


def write_manifest(directory: Path, manifest: dict[str, Any]) -> None:
    """(Re)write ``manifest.json`` in a private directory (used while claiming a version number)."""
    _fsync_write(directory / MANIFEST, _check_json(manifest).encode())


def save_artifact(directory: str | os.PathLike[str], tensors: dict[str, torch.Tensor],
                  manifest: dict[str, Any], metadata: dict[str, str] | None = None) -> dict[str, Any]:
    """Write an artifact directory atomically (temp dir beside it, then ``os.rename``); returns the manifest.

    Refuses to overwrite: artifacts are immutable. A crash leaves at most a hidden ``.tmp-*`` sibling.
    """
    target = Path(directory)
    if target.exists():
        raise ArtifactError(f"{target} already exists; artifacts are immutable — choose a new directory")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.parent / f".tmp-{target.name}-{uuid.uuid4().hex[:12]}"
    tmp.mkdir()
    try:
        final = write_artifact_files(tmp, tensors, manifest, metadata)
        try:
            os.rename(tmp, target)
        except OSError as exc:
            raise ArtifactError(f"could not move the artifact into {target}: {exc.strerror}") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
def sniff_foreign(data: bytes) -> str | None:
    """Name the format of a file that is not safetensors but a known unsafe one, else ``None``."""
    if data[:1] == b"\x80" and len(data) > 1 and 2 <= data[1] <= 5:
        return f"a Python pickle (protocol {data[1]})"
    if data[:4] == b"PK\x03\x04" or data[:4] == b"PK\x05\x06":
        return "a zip archive (torch.save format)"
    if data[:6] == b"\x93NUMPY":
        return "a NumPy .npy file"
    if data[:1] in (b"(", b"]", b"}") and data[1:2] in (b"d", b"l", b"(", b"I", b"S", b"V", b"c", b"q"):
        return "a Python pickle (protocol 0/1)"
    return None


def parse_safetensors_header(data: bytes, source: str) -> tuple[dict[str, Any], dict[str, str]]:
    """Check the safetensors framing by hand (JSON only, no deserialisation) and return (tensors, metadata).

    Gives a precise message for truncated or foreign files before any library touches the bytes.
    """
    # A safetensors file always has its JSON header's "{" at byte 8; only when that framing is absent
    # do we guess the foreign format (a bare magic-byte test could misfire on a header-length prefix).
    framed = len(data) >= 9 and data[8:9] == b"{"
    foreign = None if framed else sniff_foreign(data)
    if foreign:
        raise ArtifactError(f"{source} is {foreign}, not safetensors; refusing to load it (hide never "
                            "unpickles). Re-export the weights with safetensors (hide.layers."
                            "export_layer + save_artifact).")
    if len(data) < 9:
        raise ArtifactError(f"{source} is truncated: {len(data)} bytes, too short for a safetensors header")
    if not framed:
        raise ArtifactError(f"{source} is not a safetensors file (no JSON header at byte 8)")
    (n,) = struct.unpack("<Q", data[:8])
    if n > _MAX_HEADER:
        raise ArtifactError(f"{source} is not a safetensors file (header length {n} is implausible)")
    if 8 + n > len(data):
        raise ArtifactError(f"{source} is truncated: its header needs {8 + n} bytes, the file has "
                            f"{len(data)}")
    try:
        header = json.loads(data[8:8 + n].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{source} is not a safetensors file (unreadable header: {exc})") from exc
    if not isinstance(header, dict):
        raise ArtifactError(f"{source} is not a safetensors file (header is not a JSON object)")
    metadata = header.pop("__metadata__", None) or {}
    if not isinstance(metadata, dict) or not all(isinstance(v, str) for v in metadata.values()):
        raise ArtifactError(f"{source}: __metadata__ must map strings to strings")
    body = len(data) - 8 - n
    end = 0
    for key, info in header.items():
        try:
            start, stop = (int(x) for x in info["data_offsets"])
            dtype, shape = info["dtype"], [int(s) for s in info["shape"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"{source}: malformed header entry for tensor {key!r}") from exc
        count = 1
        for s in shape:
            count *= s
        if dtype in _DTYPE_BYTES and stop - start != count * _DTYPE_BYTES[dtype]:
            raise ArtifactError(f"{source}: tensor {key!r} has {stop - start} bytes for shape {shape} "
                                f"{dtype}")
        end = max(end, stop)
    if end > body:
        raise ArtifactError(f"{source} is truncated: tensor data needs {end} bytes, only {body} present")
    return header, metadata


def _read_manifest(directory: Path) -> dict[str, Any]:
    path = directory / MANIFEST
    if not path.is_file():
        raise ArtifactError(f"{directory}: no {MANIFEST}; an artifact is a directory with {WEIGHTS} and "
                            f"{MANIFEST}")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(manifest, dict):
        raise ArtifactError(f"{path} must hold a JSON object, got {type(manifest).__name__}")
    schema = manifest.get("schema")
    if schema not in KNOWN_SCHEMAS:
        raise ArtifactError(f"{path}: unknown manifest schema {schema!r}; this hide reads "
                            f"{', '.join(sorted(KNOWN_SCHEMAS))} (upgrade hide or re-export the artifact)")
    for key in ("kind", "name", "layer_type", "sha256", "tensors"):
        if key not in manifest:
            raise ArtifactError(f"{path}: missing field {key!r}")
    if manifest["kind"] not in KINDS:
        raise ArtifactError(f"{path}: unknown kind {manifest['kind']!r}; expected one of {', '.join(KINDS)}")
    return manifest


def _refuse_non_directory(path: Path) -> None:
    if path.is_dir():
        return
    if not path.exists():
        raise ArtifactError(f"{path} does not exist")
    head = path.read_bytes()[:8]
    foreign = sniff_foreign(head)
    what = f" ({foreign})" if foreign else ""
    if foreign or path.suffix.lower() in PICKLE_SUFFIXES:
        raise ArtifactError(f"{path} is a single file{what}; hide never loads pickles or torch.save files. "
                            f"An artifact is a directory with {WEIGHTS} and {MANIFEST}.")
    raise ArtifactError(f"{path} is a file; an artifact is a directory with {WEIGHTS} and {MANIFEST}")


def load_artifact(directory: str | os.PathLike[str], *, expected_sha256: str | None = None) -> Artifact:
    """Load and verify an artifact directory; raise :class:`ArtifactError` on any problem.

    Checks, in order: it is a directory (not a pickle), the manifest schema is known, the weights file
    is safetensors (not pickle/zip, not truncated), its sha256 matches the manifest (and
    ``expected_sha256`` if given), and its tensor keys, shapes and dtypes match the manifest exactly.
    """
    path = Path(directory)
    _refuse_non_directory(path)
    manifest = _read_manifest(path)
    weights = path / WEIGHTS
    if not weights.is_file():
        others = sorted(p.name for p in path.iterdir() if p.suffix.lower() in PICKLE_SUFFIXES)
        hint = f" (found {', '.join(others)}: pickled checkpoints are never loaded)" if others else ""
        raise ArtifactError(f"{path}: no {WEIGHTS}{hint}")
    data = weights.read_bytes()
    header, metadata = parse_safetensors_header(data, str(weights))
    digest = hashlib.sha256(data).hexdigest()
    if digest != manifest["sha256"]:
        raise ArtifactError(f"{weights}: sha256 mismatch — the manifest says {manifest['sha256']}, the file "
                            f"hashes to {digest}; the weights were modified or corrupted")
    if expected_sha256 is not None and digest != expected_sha256:
        raise ArtifactError(f"{weights}: sha256 {digest} differs from the expected {expected_sha256}")
    declared = manifest["tensors"]
    if not isinstance(declared, dict):
        raise ArtifactError(f"{path / MANIFEST}: 'tensors' must be an object of key -> shape/dtype")
    missing = sorted(set(declared) - set(header))
    extra = sorted(set(header) - set(declared))
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"missing from the weights: {', '.join(missing)}")
        if extra:
            parts.append(f"not in the manifest: {', '.join(extra)}")
        raise ArtifactError(f"{path}: tensor keys differ from the manifest ({'; '.join(parts)})")
    for key, spec in declared.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("shape", []), list):
            raise ArtifactError(f"{path / MANIFEST}: tensors[{key!r}] must be an object "
                                f'{{"shape": [...], "dtype": "..."}}, got {spec!r:.80}')
        got = {"shape": header[key]["shape"], "dtype": header[key]["dtype"]}
        if list(spec.get("shape", [])) != got["shape"] or spec.get("dtype") != got["dtype"]:
            raise ArtifactError(f"{path}: tensor {key!r} is {got['dtype']}{got['shape']} in the weights but "
                                f"{spec.get('dtype')}{spec.get('shape')} in the manifest")
    from safetensors.torch import load as st_load

    try:
        tensors = st_load(data)
    except Exception as exc:  # the safetensors parser's own errors carry no path
        raise ArtifactError(f"{weights}: safetensors could not parse the file: {exc}") from exc
    return Artifact(manifest=manifest, tensors=tensors, path=path, metadata=metadata)


def read_manifest(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """The manifest of an artifact directory, schema-checked, without reading the weights."""
    path = Path(directory)
    _refuse_non_directory(path)
    return _read_manifest(path)
