"""The registry over HTTP: list, show, manifest, download, and the authenticated publish.

Publishing checks the bearer token **before** reading the body (:func:`require_publisher`, a
dependency: the endpoint takes no body parameter, so FastAPI reads nothing first), then streams the
body with a size cap and a read timeout (:func:`hide.server.guard.read_body`), at most
``max_concurrent_uploads`` at once. The upload is written into the registry's own staging area (a
killed server leaves nothing the next start does not remove) and published with
:meth:`Registry.import_or_find`: verified like a local import (files, the layer rebuilt and its declared
kind and interface checked, an agent's references), and idempotent for identical bytes.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import FileResponse, Response
from fastapi.security import HTTPBearer
from pydantic import ValidationError

from hide.artifact import KINDS, MANIFEST, WEIGHTS, ArtifactError
from hide.refs import RefError, validate_name
from hide.server.errors import ApiError, validation_error
from hide.server.guard import BodyError, read_body
from hide.server.models import CompatInProgress
from hide.server.pool import Deadline
from hide.server.respond import dumps, encode, json_bytes
from hide.server.schemas import ERROR_RESPONSES, ErrorBody, PublishRequest, PublishResponse
from hide.server.state import ServerState, State
from hide.server.uploads import UploadRefused, check_weights_header, identical_version, publish_lock
from hide.store import NotFoundError, Resolved

router = APIRouter(tags=["registry"])
UPLOAD_PREFIX = "/v1/models/"
"""POST bodies under this prefix are streamed by the endpoint itself (after the token check)."""

# auto_error=False: the scheme only documents itself in /openapi.json; require_publisher decides, so that a
# missing header is a 401 and a wrong token a 403 in our error format.
_bearer = HTTPBearer(auto_error=False, description="the token given to `hide serve --token-env`")


def _kind(kind: str) -> str:
    if kind not in KINDS:
        raise ApiError(404, "unknown_kind", f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}", "kind")
    return kind


def _name(name: str, status: int = 404, code: str = "not_found") -> str:
    try:
        return validate_name(name)
    except RefError as exc:
        raise ApiError(status, code, str(exc), "name") from exc


def _resolve(state: ServerState, kind: str, name: str, version: str) -> Resolved:
    _kind(kind)
    _name(name)
    try:
        return state.registry.resolve(f"{kind}/{name}@{version}")
    except RefError as exc:
        raise ApiError(404, "not_found", str(exc), "version") from exc
    except NotFoundError as exc:
        raise ApiError(404, "unknown_model", str(exc), "version") from exc


@router.get("/v1/models", responses={404: {"model": ErrorBody}})
def list_models(state: State, kind: str | None = None) -> Response:
    """Every kind/name with its versions and aliases; ``?kind=planner`` filters."""
    if kind is not None:
        _kind(kind)
    return dumps({"models": [{"kind": e.kind, "name": e.name, "versions": e.versions,
                              "aliases": {**e.aliases, "latest": e.latest}, "latest": e.latest}
                             for e in state.registry.list(kind)]})


@router.get("/v1/compat", responses={503: {"model": ErrorBody}})
async def compat(state: State) -> Response:
    """Every planner × controller of the registry (each at what its bare reference resolves to): whether they fit
    as they are or through the adapter the composer would derive, that adapter, and the success rates the
    manifests record — the JSON of ``hide compat --json``. Computed in the heavy pool under the request budget, one
    computation at a time, and cached until the registry's listing changes (:class:`hide.server.models.CompatCache`);
    503 while it is being computed."""
    hit = state.compat.fresh()
    if hit is not None:
        return json_bytes(hit)
    try:
        return json_bytes(await state.heavy.run(lambda _: state.compat.get(state.registry, _compat_json)))
    except CompatInProgress as exc:
        raise ApiError(503, "compat_in_progress", str(exc), headers={"Retry-After": "2"}) from exc


def _compat_json(registry: Any) -> bytes:
    from hide.composer import compat_matrix

    try:
        return encode(compat_matrix(registry))
    except (OSError, ArtifactError) as exc:
        raise ApiError(503, "registry_unreadable", f"the registry cannot be read: {exc}") from exc


@router.get("/v1/models/{kind}/{name}", responses={404: {"model": ErrorBody}})
def show_model(kind: str, name: str, state: State) -> Response:
    """Versions (with sha256, layer type, creation time) and aliases of one name."""
    _kind(kind)
    _name(name)
    versions = state.registry.versions(kind, name)
    if not versions:
        raise ApiError(404, "unknown_model", f"{kind}/{name} not found in this registry", "name")
    items = []
    for v in versions:
        m = state.registry.resolve(f"{kind}/{name}@{v}").manifest
        interface = m.get("interface") if isinstance(m.get("interface"), dict) else {}
        items.append({"version": v, "ref": f"{kind}/{name}@{v}", "sha256": m.get("sha256"),
                      "layer_type": m.get("layer_type"), "created": m.get("created"),
                      "body": interface.get("body") if kind != "agent" else None})
    return dumps({"kind": kind, "name": name, "versions": items,
                  "aliases": {**state.registry.aliases(kind, name), "latest": versions[-1]}})


@router.get("/v1/models/{kind}/{name}/{version}", responses={404: {"model": ErrorBody}})
def get_manifest(kind: str, name: str, version: str, state: State) -> Response:
    """The manifest of one version (``version``: a number or an alias such as ``latest``)."""
    res = _resolve(state, kind, name, version)
    return dumps({"ref": str(res.ref), "manifest": res.manifest})


@router.get("/v1/models/{kind}/{name}/{version}/files/{filename}", responses={404: {"model": ErrorBody}})
def download(kind: str, name: str, version: str, filename: str, state: State) -> Response:
    """Download ``model.safetensors`` or ``manifest.json`` of one version."""
    if filename not in (WEIGHTS, MANIFEST):
        raise ApiError(404, "not_found", f"no file {filename!r}; an artifact has {WEIGHTS} and {MANIFEST}",
                       "filename")
    res = _resolve(state, kind, name, version)
    headers = {"X-Hide-Ref": str(res.ref), "X-Hide-Sha256": res.sha256}
    media = "application/json" if filename == MANIFEST else "application/octet-stream"
    return FileResponse(res.path / filename, media_type=media, headers=headers, filename=filename)


def require_publisher(request: Request, state: State, _: Annotated[Any, Depends(_bearer)] = None) -> None:
    """The publish token check (a dependency; runs before the body is read)."""
    token = state.config.token
    if token is None:
        raise ApiError(403, "publish_disabled", "this server accepts no uploads: it was started without a "
                       "publish token (hide serve --token-env VAR)", headers=_UNREAD)
    header = request.headers.get("authorization")
    if not header:
        raise ApiError(401, "unauthorized", "publishing needs 'Authorization: Bearer <token>'",
                       headers={"WWW-Authenticate": "Bearer", **_UNREAD})
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not given:
        raise ApiError(401, "unauthorized", "the Authorization header must be 'Bearer <token>'",
                       headers={"WWW-Authenticate": "Bearer", **_UNREAD})
    if not hmac.compare_digest(given.strip().encode(), token.encode()):
        raise ApiError(403, "forbidden", "wrong publish token", headers=_UNREAD)


_UNREAD = {"Connection": "close"}
"""On answers given before the body was read: the client must not reuse the connection."""
_publish_schema = PublishRequest.model_json_schema()


@router.post("/v1/models/{kind}/{name}", status_code=201, response_model=PublishResponse,
             dependencies=[Depends(require_publisher)],
             responses={**ERROR_RESPONSES, 401: {"model": ErrorBody}, 403: {"model": ErrorBody},
                        408: {"model": ErrorBody}, 200: {"model": PublishResponse}},
             openapi_extra={"requestBody": {"required": True,
                                            "content": {"application/json": {"schema": _publish_schema}}}})
async def publish(kind: str, name: str, request: Request, state: State) -> Response:
    """Publish a new version (bearer token required). Body: ``{"manifest", "weights_b64"}``."""
    _kind(kind)
    _name(name, 422, "invalid_name")
    async with state.uploads.enter():
        try:
            body = await read_body(request.scope, request.receive, state.config.max_upload_bytes,
                                   state.config.upload_timeout_s)
        except BodyError as exc:
            if exc.status == 0:
                raise
            raise ApiError(exc.status, exc.code, exc.message, headers={"Connection": "close"}) from exc
        try:
            req = PublishRequest.model_validate_json(body)
        except ValidationError as exc:
            raise validation_error([dict(e, loc=("body", *e["loc"])) for e in exc.errors()]) from exc
        del body
        out, created = await state.heavy.run(lambda d: _publish_upload(state, kind, name, req, d))
    return dumps(out, status=201 if created else 200)


def _publish_upload(state: ServerState, kind: str, name: str, req: PublishRequest,
                    _: Deadline) -> tuple[dict[str, Any], bool]:
    """Verify an upload in a staging directory of the registry, then publish it (or find its twin)."""
    try:
        blob = base64.b64decode(req.weights_b64, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise ApiError(422, "invalid_upload", f"weights_b64 is not valid base64: {exc}", "weights_b64") from exc
    manifest = dict(req.manifest)
    if manifest.get("kind") != kind:
        raise ApiError(422, "invalid_upload", f"the manifest's kind is {manifest.get('kind')!r} but the upload "
                       f"goes to {kind}/{name}", "manifest.kind")
    try:
        check_weights_header(blob)
    except UploadRefused as exc:
        raise ApiError(422, "invalid_artifact", str(exc), "weights_b64") from exc
    sha256 = hashlib.sha256(blob).hexdigest()
    with state.registry.staging() as stage:
        (stage / WEIGHTS).write_bytes(blob)
        del blob
        try:
            (stage / MANIFEST).write_text(json.dumps(manifest, allow_nan=False), encoding="utf-8")
        except (TypeError, ValueError, RecursionError) as exc:
            raise ApiError(422, "invalid_upload", f"manifest is not plain JSON: {type(exc).__name__}: "
                           f"{str(exc)[:200]}", "manifest") from exc
        try:
            # One step under the name's publish lock: a version with the same weights *and* the same config
            # (identity) is returned as it is; anything else, an edited config on known weights included, becomes
            # a new version. Identical uploads racing still make one version.
            with publish_lock(state.registry, kind, name):
                res = identical_version(state.registry, kind, name, manifest, sha256)
                created = res is None
                if res is None:
                    with state.registry.keep_stable(kind, name):  # an upload never moves what bare refs resolve to
                        res = state.registry.import_artifact(stage, kind, name)
        except ArtifactError as exc:
            raise ApiError(422, "invalid_artifact", _without_paths(str(exc), state, stage), "manifest") from exc
        except RecursionError as exc:
            raise ApiError(422, "invalid_artifact", "the upload nests too deep to be an artifact", "manifest") from exc
    if created:
        state.models.invalidate(kind, name)
    return {"ref": str(res.ref), "kind": kind, "name": name, "version": res.version, "sha256": res.sha256,
            "created": created}, created


def _without_paths(message: str, state: ServerState, stage: Path | None = None) -> str:
    """``message`` with the server's own paths (the staging folder, the registry root) replaced by words."""
    if stage is not None:
        message = message.replace(str(stage / WEIGHTS), "the uploaded weights").replace(str(stage), "the upload")
    return message.replace(str(state.registry.root), "the registry")
