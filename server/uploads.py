"""What ``POST /v1/models/{kind}/{name}`` checks and decides beyond the registry's own import.

* :func:`check_weights_header`: the uploaded ``model.safetensors``' JSON header is refused (422) when it nests
  deeper than a safetensors header can (a flat table of tensors: three levels), before the registry's loader
  sees it (100,000 nested brackets made its ``json.loads`` raise ``RecursionError``: a 500).
* :func:`identity`: what makes two uploads the same version — the weights' sha256 **and** the manifest's
  behaviour-defining parts (layer type, config, interface, tensor table, an agent's layers). Deduplicating by
  the weights alone silently dropped an edited config (``created: false`` pointing at the old version).
* :func:`publish_lock`: the registry's per-name publish lock (the file :meth:`Registry.import_or_find` locks), so
  the twin check and the publish are one step across threads and processes.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hide.refs import Ref
from hide.registry import Registry
from hide.store import Resolved

MAX_HEADER_DEPTH = 8
"""Nesting depth of a weights header at most (a safetensors header needs 3: ``{name: {shape: [..]}}``)."""
IDENTITY_KEYS = ("schema", "kind", "layer_type", "config", "interface", "tensors", "layers")
"""Manifest keys that define what a version *is* (beside its weights); the rest (training notes, metrics,
creation time, where it was imported from) describe it."""


class UploadRefused(ValueError):
    """An upload that cannot be an artifact (the message says why, without server paths)."""


def json_depth(value: Any) -> int:
    """The nesting depth of parsed JSON ``value`` (a scalar is 0), measured without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            stack.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            stack.extend((v, depth + 1) for v in item)
        else:
            continue
        deepest = max(deepest, depth + 1)
    return deepest


def check_weights_header(blob: bytes) -> None:
    """:class:`UploadRefused` when ``blob``'s safetensors header nests deeper than :data:`MAX_HEADER_DEPTH` (or so
    deep that the JSON parser gives up). Other framing problems (length, truncation, pickles, bad JSON) are left to
    the registry's own check, which names them."""
    if len(blob) < 9 or blob[8:9] != b"{":
        return
    (n,) = struct.unpack("<Q", blob[:8])
    if 8 + n > len(blob):
        return
    try:
        header = json.loads(blob[8:8 + n])
    except RecursionError:
        depth: int | str = "thousands of"
    except ValueError:  # not JSON / not UTF-8: the registry's check says so
        return
    else:
        depth = json_depth(header)
        if depth <= MAX_HEADER_DEPTH:
            return
    raise UploadRefused(f"the uploaded weights' safetensors header nests {depth} levels deep; a safetensors "
                        f"header is a flat table of tensors (at most {MAX_HEADER_DEPTH} levels are accepted)")


def identity(manifest: dict[str, Any], sha256: str) -> str:
    """The identity of a version: its weights' ``sha256`` and the canonical JSON of its :data:`IDENTITY_KEYS`."""
    parts = {key: manifest.get(key) for key in IDENTITY_KEYS}
    return sha256 + ":" + hashlib.sha256(json.dumps(parts, sort_keys=True, allow_nan=False).encode()).hexdigest()


def identical_version(registry: Registry, kind: str, name: str, manifest: dict[str, Any],
                      sha256: str) -> Resolved | None:
    """The newest version of ``kind/name`` with the same :func:`identity` as an upload, else ``None``."""
    want = identity(manifest, sha256)
    for version in reversed(registry.versions(kind, name)):
        res = registry.resolve(Ref(kind, name, version))
        if res.sha256 == sha256 and identity(res.manifest, res.sha256) == want:
            return res
    return None


_THREAD_LOCKS: dict[tuple[str, str, str], threading.Lock] = {}
_THREAD_LOCKS_GUARD = threading.Lock()


@contextlib.contextmanager
def publish_lock(registry: Registry, kind: str, name: str) -> Iterator[None]:
    """Hold the publish lock of ``kind/name``: a thread lock in this process and ``flock`` on the name's
    ``.publish.lock`` (the one :meth:`Registry.import_or_find` takes) against other processes. Not reentrant."""
    name_dir = Path(registry.root) / kind / name
    with _THREAD_LOCKS_GUARD:
        lock = _THREAD_LOCKS.setdefault((str(registry.root), kind, name), threading.Lock())
    with lock:
        name_dir.mkdir(parents=True, exist_ok=True)
        with open(name_dir / ".publish.lock", "a") as fh:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
