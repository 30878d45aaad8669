"""`hide serve` (REST API + web viewer), `hide publish REF --to URL` and `hide pull REF --from URL`.

``hide publish`` uploads a local version to a registry server (``POST /v1/models/{kind}/{name}`` with a
bearer token); ``hide pull`` downloads one, checks its sha256 and publishes it into the local registry.
A composed agent travels with its two layers: they are pushed/pulled first and the agent's layer
references are rewritten to the version numbers they have on the receiving side (the sha256s, which
loading checks, are unchanged). Bytes that the receiving side already holds under the same name are
not duplicated: the existing version is reused and reported.
"""

from __future__ import annotations

import base64
import contextlib
import gc
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Annotated, Any

import typer

from hide.artifact import MANIFEST, WEIGHTS, ArtifactError

TOKEN_ENV = "HIDE_PUBLISH_TOKEN"


class RemoteError(RuntimeError):
    """A registry server refused or failed a request; the message carries its error JSON."""


def _raise_for(resp: Any, what: str) -> None:
    if resp.status_code < 400:
        return
    try:
        err = resp.json()["error"]
        detail = f"{err['code']}: {err['message']}"
    except (ValueError, KeyError, TypeError):
        detail = resp.text[:300]
    raise RemoteError(f"{what}: HTTP {resp.status_code} — {detail}")


def _client(url: str, timeout: float = 60.0) -> Any:
    import httpx

    return httpx.Client(base_url=url.rstrip("/"), timeout=timeout)


# --------------------------------------------------------------------------------------------------
# push
# --------------------------------------------------------------------------------------------------
def _upload(client: Any, kind: str, name: str, manifest: dict[str, Any], blob: bytes,
            token: str | None) -> dict[str, Any]:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    body = {"manifest": manifest, "weights_b64": base64.b64encode(blob).decode("ascii")}
    resp = client.post(f"/v1/models/{kind}/{name}", json=body, headers=headers)
    _raise_for(resp, f"publishing {kind}/{name}")
    return resp.json()


def push(registry: Any, ref: str, url: str, token: str | None) -> list[dict[str, Any]]:
    """Upload ``ref`` (and, for an agent, its layers first) to the server at ``url``; returns what it made."""
    from hide.refs import parse_ref

    parsed = parse_ref(ref)
    resolved = registry.resolve(parsed)
    artifact = registry.load(resolved.ref)  # verified locally before anything is sent
    manifest = dict(artifact.manifest)
    done: list[dict[str, Any]] = []
    with _client(url) as client:
        if resolved.kind == "agent":
            from hide.composer import verify_agent

            verify_agent(registry, artifact, build=False)
            layers = {}
            for role in ("planner", "controller"):
                rec = dict(manifest["layers"][role])
                sub = push(registry, f"{role}/{rec['name']}@{rec['version']}", url, token)
                remote = sub[-1]
                rec.update(version=remote["version"], ref=remote["ref"])
                layers[role] = rec
                done.extend(sub)
            manifest["layers"] = layers
            # The agent's own weights file holds no tensors; its manifest changed (layer versions), so it is
            # re-encoded here and the sha256 recomputed — exactly what Registry.publish would write.
            from hide.artifact import SCHEMA, encode_weights

            blob = encode_weights({}, {"hide.schema": SCHEMA, "hide.kind": "agent",
                                       "hide.layer_type": manifest["layer_type"]})
            manifest["sha256"] = hashlib.sha256(blob).hexdigest()
            manifest["tensors"] = {}
        else:
            blob = (resolved.path / WEIGHTS).read_bytes()
        done.append(_upload(client, resolved.kind, resolved.name, manifest, blob, token))
    return done


# --------------------------------------------------------------------------------------------------
# pull
# --------------------------------------------------------------------------------------------------
def _fetch(client: Any, kind: str, name: str, selector: str) -> tuple[dict[str, Any], bytes, str]:
    resp = client.get(f"/v1/models/{kind}/{name}/{selector}")
    _raise_for(resp, f"looking up {kind}/{name}@{selector}")
    info = resp.json()
    manifest, remote_ref = info["manifest"], info["ref"]
    version = manifest["version"]
    resp = client.get(f"/v1/models/{kind}/{name}/{version}/files/{WEIGHTS}")
    _raise_for(resp, f"downloading {remote_ref}")
    blob = resp.content
    digest = hashlib.sha256(blob).hexdigest()
    if digest != manifest.get("sha256"):
        raise ArtifactError(f"{remote_ref} from {client.base_url}: the downloaded weights hash to {digest}, "
                            f"the manifest says {manifest.get('sha256')}; refusing it (corrupted in transit or "
                            "on the server)")
    header_sha = resp.headers.get("x-hide-sha256")
    if header_sha and header_sha != digest:
        raise ArtifactError(f"{remote_ref}: X-Hide-Sha256 {header_sha} differs from the content's {digest}")
    return manifest, blob, remote_ref


def _local_twin(registry: Any, kind: str, name: str, sha: str) -> Any:
    for v in registry.versions(kind, name):
        res = registry.resolve(f"{kind}/{name}@{v}")
        if res.sha256 == sha:
            return res
    return None


def pull(registry: Any, ref: str, url: str) -> list[dict[str, Any]]:
    """Download ``ref`` from the server at ``url`` (verifying sha256) into ``registry``; returns what it made."""
    from hide.artifact import load_artifact
    from hide.refs import parse_ref

    parsed = parse_ref(ref)
    done: list[dict[str, Any]] = []
    with _client(url) as client:
        manifest, blob, remote_ref = _fetch(client, parsed.kind, parsed.name, str(parsed.selector))
        source = f"{url.rstrip('/')}/{remote_ref}"
        if parsed.kind == "agent":
            layers = {}
            for role in ("planner", "controller"):
                rec = dict(manifest["layers"][role])
                sub = pull(registry, f"{role}/{rec['name']}@{rec['version']}", url)
                local = sub[-1]
                if local["sha256"] != rec["sha256"]:
                    raise ArtifactError(f"{remote_ref} references {role} sha256 {rec['sha256']} but the server "
                                        f"delivered {local['sha256']}")
                rec.update(version=local["version"], ref=local["ref"])
                layers[role] = rec
                done.extend(sub)
            manifest = dict(manifest, layers=layers, pulled={"from": source})
            for key in ("sha256", "tensors", "version"):
                manifest.pop(key, None)
            with registry.keep_stable("agent", parsed.name):  # a pull never moves what bare refs resolve to
                res = registry.publish("agent", parsed.name, {}, manifest)
            registry.verify(res.ref)
            done.append({"ref": str(res.ref), "version": res.version, "sha256": res.sha256, "created": True,
                         "from": source})
            return done
        twin = _local_twin(registry, parsed.kind, parsed.name, manifest["sha256"])
        if twin is not None:
            done.append({"ref": str(twin.ref), "version": twin.version, "sha256": twin.sha256, "created": False,
                         "from": source})
            return done
        tmp = Path(tempfile.mkdtemp(prefix="hide-pull-"))
        try:
            (tmp / WEIGHTS).write_bytes(blob)
            (tmp / MANIFEST).write_text(json.dumps(dict(manifest, pulled={"from": source}), allow_nan=False),
                                        encoding="utf-8")
            load_artifact(tmp, expected_sha256=manifest["sha256"])  # schema/framing/tensor table, no pickle
            with registry.keep_stable(parsed.kind, parsed.name):
                res = registry.import_artifact(tmp, parsed.kind, parsed.name)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        registry.verify(res.ref)  # rebuilds the layer: a config this hide cannot build fails here
        done.append({"ref": str(res.ref), "version": res.version, "sha256": res.sha256, "created": True,
                     "from": source})
    return done


# --------------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------------
def _registry(path: Path | None) -> Any:
    from hide.registry import Registry

    return Registry(path)


def _fail(message: str, code: int = 1) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=code)


def _check_session_store(url: str) -> None:
    """A clear error for a ``--sessions`` URL this install cannot use; a warning if the store does not answer now
    (the server still starts: session calls are 503 until it does)."""
    try:
        import redis
    except ImportError:
        _fail("--sessions needs the redis client: pip install 'hide[redis]'", 2)
    if not url.startswith(("redis://", "rediss://", "unix://")):
        _fail(f"--sessions {url}: give a Redis URL, redis://HOST:PORT/DB", 2)
    try:
        redis.Redis.from_url(url, socket_timeout=2, socket_connect_timeout=2).ping()
    except ValueError as exc:
        _fail(f"--sessions {url}: {exc}", 2)
    except redis.RedisError as exc:
        typer.echo(f"warning: --sessions {url} does not answer now ({exc}); /v1/sessions and /v1/act with a "
                   "session answer 503 until it does", err=True)


def register(app: typer.Typer) -> None:
    """Add ``hide serve``, ``hide publish`` and ``hide pull``."""

    @app.command("serve")
    def serve(
        registry: Annotated[Path | None, typer.Option("--registry", help="registry root (default: $HIDE_REGISTRY "
                                                      "or the bundled models/)")] = None,
        host: Annotated[str, typer.Option(help="interface to bind (0.0.0.0 for every interface)")] = "127.0.0.1",
        port: Annotated[int, typer.Option(min=1, max=65535, help="TCP port (1-65535)")] = 8000,
        token_env: Annotated[str | None, typer.Option("--token-env", help="name of an environment variable "
                                                      "holding the publish token (enables uploads; the variable is "
                                                      "removed from the environment the workers inherit)")] = None,
        token_file: Annotated[Path | None, typer.Option("--token-file", help="file holding the publish token "
                                                        "(enables uploads; keep it readable by the server's user "
                                                        "only)")] = None,
        publish_token: Annotated[str | None, typer.Option("--publish-token", hidden=True,
                                                          help="refused: the process list would show it")] = None,
        default_planner: Annotated[str, typer.Option(help="planner /readyz loads")] = "ball",
        max_grid: Annotated[int, typer.Option(help="largest grid side accepted, cells")] = 128,
        max_voxels: Annotated[int, typer.Option(min=1, help="largest 3-D grid accepted, voxels")] = 32_768,
        max_sessions: Annotated[int, typer.Option(help="open /v1/act sessions at most")] = 64,
        max_sessions_per_client: Annotated[int, typer.Option(
            min=0, help="open sessions per client address at most (429 beyond; only that client's idle sessions "
            "are evicted for it); 0: no quota (behind a reverse proxy)")] = 8,
        session_ttl: Annotated[float, typer.Option(help="seconds a session lives without use")] = 600.0,
        session_min_idle: Annotated[float, typer.Option(help="a full session table evicts the least recently "
                                                        "used session only if idle this long (else 429)")] = 5.0,
        max_body_kb: Annotated[int, typer.Option(help="request body limit (KiB), uploads excepted")] = 1024,
        max_upload_mb: Annotated[float, typer.Option(help="publish request body limit (MiB)")] = 64.0,
        threads: Annotated[int, typer.Option(help="worker threads for planning, acting and publishing")] = 2,
        queue: Annotated[int, typer.Option(help="requests that may wait for a worker thread (503 beyond)")] = 32,
        heavy_threads: Annotated[int, typer.Option(help="threads for big grids (cells x planner calls above "
                                                   "--light-cells) and publishing")] = 1,
        heavy_queue: Annotated[int, typer.Option(help="heavy requests that may wait (503 beyond)")] = 8,
        heavy_processes: Annotated[int, typer.Option(help="plan on big grids in this many worker processes (no "
                                                     "GIL shared with small requests; a job past its budget "
                                                     "is killed) instead of the heavy threads; 0: threads")] = 0,
        light_cells: Annotated[int, typer.Option(help="grid cells x planner calls up to which a request is "
                                                 "light")] = 4096,
        inline_cells: Annotated[int, typer.Option(help="a /v1/subgoal on at most this many cells, planner loaded, "
                                                  "is answered on the event loop (no thread hand-off); 0: never")]
        = 64,
        request_budget: Annotated[float, typer.Option(help="seconds of work one request may take (503 "
                                                      "beyond)")] = 10.0,
        read_timeout: Annotated[float, typer.Option(help="seconds a request body may take to arrive (408 "
                                                    "beyond)")] = 10.0,
        upload_timeout: Annotated[float, typer.Option(help="seconds an upload body may take to arrive (408 "
                                                      "beyond)")] = 60.0,
        max_plan_work: Annotated[int, typer.Option(help="/v1/plan_path: max_steps x planner pixels at most "
                                                   "(422 beyond)")] = 1 << 22,
        cache_mb: Annotated[float, typer.Option(help="memory for value maps and occupancy images (MiB; 3/4 "
                                                "and 1/4)")] = 320.0,
        workers: Annotated[int, typer.Option(help="uvicorn worker processes behind the one port; with more than "
                                             "one, /v1/act sessions are signed tokens the client carries")] = 1,
        session_secret_env: Annotated[str | None, typer.Option(
            "--session-secret-env", help="environment variable holding the hex secret (>= 32 hex digits) that "
            "signs session tokens; default with --workers > 1: a random one per start (share it across hosts "
            "behind one load balancer)")] = None,
        sessions: Annotated[str | None, typer.Option(
            "--sessions", help="shared session store, redis://HOST:PORT/DB: /v1/act sessions work across workers "
            "and hosts and can be revoked (needs the redis extra); default: in memory, or signed tokens with "
            "--workers > 1")] = None,
        access_log: Annotated[bool, typer.Option(help="log every request")] = False,
        max_header_kb: Annotated[int, typer.Option(min=1, help="request line + headers of one request at most "
                                                   "(KiB; 431 beyond)")] = 32,
        max_headers: Annotated[int, typer.Option(min=1, help="header fields per request at most (431 beyond)")]
        = 100,
        header_timeout: Annotated[float, typer.Option(help="seconds a request's headers may take to arrive (408 "
                                                      "beyond; a silent connection is closed)")] = 10.0,
        keep_alive: Annotated[float, typer.Option(help="seconds an idle keep-alive connection stays open")] = 5.0,
        max_connections: Annotated[int, typer.Option(min=1, help="open connections at most (503 beyond)")] = 1000,
        max_connections_per_client: Annotated[int, typer.Option(
            min=0, help="open connections per client address at most (503 beyond); 0: no cap (behind a reverse "
            "proxy)")] = 100,
        ssl_certfile: Annotated[Path | None, typer.Option("--ssl-certfile", help="serve HTTPS with this "
                                                          "certificate (PEM; with --ssl-keyfile)")] = None,
        ssl_keyfile: Annotated[Path | None, typer.Option("--ssl-keyfile", help="the certificate's private key "
                                                         "(PEM)")] = None,
    ) -> None:
        """Serve the REST API (subgoals, acting sessions, the registry) and the web viewer."""
        import uvicorn

        from hide.server.app import ServerConfig, create_app
        from hide.server.edge import PROTOCOL, GuardedHttpToolsProtocol

        if publish_token is not None:
            _fail("--publish-token puts the token in the process list; give --token-file PATH or --token-env VAR", 2)
        if token_env and token_file:
            _fail("give --token-env or --token-file, not both", 2)
        token = None
        if token_env:
            token = os.environ.pop(token_env, None)  # the workers (and anything they start) do not inherit it
            if not token:
                _fail(f"--token-env {token_env}: that environment variable is unset or empty", 2)
        if token_file:
            try:
                token = token_file.read_text(encoding="utf-8").strip()
            except (OSError, UnicodeDecodeError) as exc:
                _fail(f"--token-file {token_file}: {exc}", 2)
            if not token or "\n" in token:
                _fail(f"--token-file {token_file}: the file must hold the token on one line", 2)
            if token_file.stat().st_mode & 0o077:
                typer.echo(f"warning: --token-file {token_file} is readable by other users (chmod 600 it)", err=True)
        if (ssl_certfile is None) != (ssl_keyfile is None):
            _fail("--ssl-certfile and --ssl-keyfile go together", 2)
        for flag, path in (("--ssl-certfile", ssl_certfile), ("--ssl-keyfile", ssl_keyfile)):
            if path is not None and not path.is_file():
                _fail(f"{flag} {path}: no such file", 2)
        if min(header_timeout, keep_alive) <= 0:
            _fail("--header-timeout and --keep-alive must be > 0", 2)
        if (min(threads, heavy_threads) < 1 or min(queue, heavy_queue, light_cells, inline_cells, heavy_processes) < 0
                or min(request_budget, read_timeout, upload_timeout) <= 0 or max_plan_work < 1 or cache_mb < 0):
            _fail("--threads and --heavy-threads must be >= 1, --queue, --heavy-queue, --heavy-processes, "
                  "--light-cells, --inline-cells >= 0, "
                  "--request-budget, --read-timeout, --upload-timeout and "
                  "--max-plan-work > 0, --cache-mb >= 0", 2)
        if registry is not None and not registry.is_dir():
            _fail(f"--registry {registry}: no such directory", 2)
        if workers < 1:
            _fail("--workers must be >= 1", 2)
        if sessions:
            _check_session_store(sessions)
        secret = None
        if session_secret_env:
            secret = os.environ.get(session_secret_env, "")
            try:
                if len(bytes.fromhex(secret)) < 16:
                    raise ValueError
            except ValueError:
                _fail(f"--session-secret-env {session_secret_env}: set it to at least 32 hex digits", 2)
        elif workers > 1 and not sessions:
            import secrets

            secret = secrets.token_hex(32)
        config = ServerConfig(registry=registry, token=token, default_planner=default_planner,
                              max_grid_side=max_grid, max_voxels=max_voxels, max_sessions=max_sessions,
                              session_ttl_s=session_ttl, session_min_idle_s=session_min_idle,
                              max_sessions_per_client=max_sessions_per_client,
                              max_body_bytes=max_body_kb * 1024,
                              max_upload_bytes=int(max_upload_mb * (1 << 20)), threads=threads,
                              queue_depth=queue, heavy_threads=heavy_threads, heavy_queue=heavy_queue,
                              heavy_processes=heavy_processes,
                              light_cells=light_cells, inline_cells=inline_cells,
                              request_budget_s=request_budget,
                              read_timeout_s=read_timeout, upload_timeout_s=upload_timeout,
                              max_plan_work=max_plan_work,
                              value_cache_bytes=int(cache_mb * 0.75 * (1 << 20)),
                              occupancy_cache_bytes=int(cache_mb * 0.25 * (1 << 20)),
                              session_secret=secret, session_store=sessions,
                              max_header_bytes=max_header_kb * 1024, max_headers=max_headers,
                              header_timeout_s=header_timeout, keep_alive_s=keep_alive,
                              max_connections=max_connections,
                              max_connections_per_client=max_connections_per_client)
        try:
            app_ = create_app(config)  # also checks the config before any worker starts
        except ValueError as exc:
            _fail(str(exc), 2)
        root = app_.state.hide.registry.root
        scheme = "https" if ssl_certfile else "http"
        typer.echo(f"hide serve: registry {root}, {scheme}://{host}:{port}/ (publishing "
                   f"{'enabled' if token else 'disabled'})", err=True)
        if host not in ("127.0.0.1", "localhost", "::1") and not ssl_certfile:
            typer.echo(f"warning: --host {host} without --ssl-certfile: requests (publish tokens included) travel "
                       "in clear text; serve HTTPS or put a TLS proxy in front", err=True)
        edge = {"timeout_keep_alive": max(1, round(keep_alive)), "ssl_certfile": ssl_certfile,
                "ssl_keyfile": ssl_keyfile, "h11_max_incomplete_event_size": max_header_kb * 1024}
        # The long-lived objects (torch, models, caches) never need collecting: freezing them keeps the
        # collector's pauses (tail latency) short.
        gc.collect()
        gc.freeze()
        # One worker: on a small machine the clients share the cores; uvloop + httptools keep each request lean.
        log_level = "info" if access_log else "warning"
        # http: uvicorn's httptools protocol with the edge limits (hide.server.edge), found through the app
        if workers == 1:
            uvicorn.run(app_, host=host, port=port, loop="uvloop", http=GuardedHttpToolsProtocol, workers=1,
                        access_log=access_log, log_level=log_level, **edge)
            return
        from hide.server.app import CONFIG_FILE_ENV

        # Each worker process builds its app from the config, which holds the publish token and the session
        # secret: it travels in a file only this user can read, named in the environment, never in it.
        fd, config_path = tempfile.mkstemp(prefix="hide-serve-", suffix=".json")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(config.to_json())
            os.environ[CONFIG_FILE_ENV] = config_path
            typer.echo(f"hide serve: {workers} worker processes; /v1/act sessions "
                       f"{'in ' + sessions if sessions else 'are signed tokens'}", err=True)
            uvicorn.run("hide.server.app:app_from_env", factory=True, host=host, port=port, loop="uvloop",
                        http=PROTOCOL, workers=workers, access_log=access_log, log_level=log_level, **edge)
        finally:
            with contextlib.suppress(OSError):
                os.unlink(config_path)

    @app.command("publish")
    def publish_cmd(
        ref: Annotated[str, typer.Argument(help="local reference, e.g. planner/ball@3 or agent/ball-ball")],
        to: Annotated[str, typer.Option("--to", help="registry server URL, e.g. http://host:8000")],
        token: Annotated[str | None, typer.Option("--token", envvar=TOKEN_ENV,
                                                  help=f"publish token (or ${TOKEN_ENV})")] = None,
        registry: Annotated[Path | None, typer.Option("--registry", help="local registry root")] = None,
    ) -> None:
        """Upload a local version to a registry server (an agent takes its layers along)."""
        from hide.refs import RefError

        try:
            results = push(_registry(registry), ref, to, token)
        except RefError as exc:
            _fail(str(exc), 2)
        except (ArtifactError, RemoteError, OSError) as exc:
            _fail(str(exc))
        except Exception as exc:  # httpx transport errors: connection refused, timeouts
            _fail(f"{to}: {type(exc).__name__}: {exc}")
        for r in results:
            verb = "published" if r.get("created", True) else "already there as"
            typer.echo(f"{verb} {r['ref']} (sha256 {r['sha256'][:12]}…) on {to}")

    @app.command("pull")
    def pull_cmd(
        ref: Annotated[str, typer.Argument(help="remote reference, e.g. planner/ball, planner/ball@2")],
        from_: Annotated[str, typer.Option("--from", help="registry server URL")],
        registry: Annotated[Path | None, typer.Option("--registry", help="local registry root")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="print the result as JSON")] = False,
    ) -> None:
        """Download a version from a registry server (sha256 checked) and publish it locally."""
        from hide.refs import RefError

        try:
            results = pull(_registry(registry), ref, from_)
        except RefError as exc:
            _fail(str(exc), 2)
        except (ArtifactError, RemoteError, OSError) as exc:
            _fail(str(exc))
        except Exception as exc:
            _fail(f"{from_}: {type(exc).__name__}: {exc}")
        if as_json:
            typer.echo(json.dumps(results))
            return
        for r in results:
            verb = "pulled" if r["created"] else "already have"
            typer.echo(f"{verb} {r['ref']} (sha256 {r['sha256'][:12]}…) from {r['from']}")
        sys.stdout.flush()
