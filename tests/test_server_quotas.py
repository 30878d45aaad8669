"""What one client may hold, and the server's secrets (issue 43, items 5, 6 and 8): per-client session quotas that
evict only the client's own idle sessions (in memory and in Redis), ``/v1/compat`` computed once, in the heavy pool
under the budget and cached, the publish token from a file (never in argv nor in a worker's environment), TLS."""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest

from hide.server.sessions import SessionError, SessionRecord, SessionStore
from hide.server.testing import ServerProcess, copy_registry, free_port, make_tiny_registry, redis_server_binary

COMPLEX = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
START, GOAL = [-6.0, 6.0], [2.0, 6.0]


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("quotas") / "registry"
    make_tiny_registry(root)
    return root


def _client(source: str, url: str) -> httpx.Client:
    return httpx.Client(base_url=url, timeout=30, transport=httpx.HTTPTransport(local_address=source))


# ------------------------------------------------------------------------------------------ session quotas
def test_store_quota_evicts_only_the_clients_own_idle_sessions() -> None:
    now = [0.0]
    store = SessionStore(ttl_s=100, max_sessions=6, min_idle_s=1, max_per_client=2, clock=lambda: now[0])
    other = store.create(None, {}, "10.0.0.2")
    a1, a2 = store.create(None, {}, "10.0.0.1"), store.create(None, {}, "10.0.0.1")
    with pytest.raises(SessionError) as exc:  # both of a's sessions were just used
        store.create(None, {}, "10.0.0.1")
    assert exc.value.status == 429 and exc.value.code == "too_many_sessions_for_client"
    now[0] = 2.0
    store.get(a2.id)  # a2 in use, a1 idle
    store.create(None, {}, "10.0.0.1")  # evicts a1, a's own idle one — not the other client's older session
    with pytest.raises(SessionError) as gone:
        store.get(a1.id)
    assert gone.value.status == 410 and gone.value.code == "session_evicted"
    assert store.get(other.id).owner == "10.0.0.2" and store.get(a2.id)
    for i in range(3):  # the table fills with other clients: the global LRU rule is unchanged
        store.create(None, {}, f"10.0.1.{i}")
    assert len(store) == 6


def test_one_client_cannot_fill_the_session_table(registry: Path) -> None:
    """57 anonymous creates from one address filled the global cap; now the client gets 429 after its quota and
    every other client still opens sessions, and nobody else's session is evicted."""
    with ServerProcess(registry, extra=["--max-sessions", "6", "--max-sessions-per-client", "3",
                                        "--session-min-idle", "60"]) as srv, \
            _client("127.0.0.1", srv.url) as attacker, _client("127.0.0.2", srv.url) as victim:
        mine = victim.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX})
        assert mine.status_code == 201, mine.text
        codes = [attacker.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX}).status_code
                 for _ in range(20)]
        assert codes == [201] * 3 + [429] * 17, codes
        refused = attacker.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX})
        assert refused.json()["error"]["code"] == "too_many_sessions_for_client" and "retry-after" in refused.headers
        act = victim.post("/v1/act", json={"session": mine.json()["session"], "observation": [0.0] * 4,
                                           "position": START, "goal": GOAL})
        assert act.status_code == 200, act.text
        assert victim.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX}).status_code == 201


@pytest.mark.skipif(redis_server_binary() is None, reason="no redis-server (pip install 'hide[redis]')")
def test_redis_quota_per_client(tmp_path: Path) -> None:
    pytest.importorskip("redis")
    from hide.server.sessions import RedisSessions
    from hide.server.testing import RedisServer

    record = SessionRecord.new("agent/ball-ball@1", "a" * 64, COMPLEX, 4.0,
                               {"subgoal": [1.0, 2.0], "since_plan": 0, "steps": 0})

    async def scenario(url: str) -> None:
        store = RedisSessions(url, ttl_s=30, max_sessions=10, max_per_client=2, prefix="q:")
        a = [await store.create(record, "10.0.0.1") for _ in range(2)]
        with pytest.raises(SessionError) as exc:
            await store.create(record, "10.0.0.1")
        assert exc.value.status == 429 and exc.value.code == "too_many_sessions_for_client"
        assert await store.create(record, "10.0.0.2")  # another client is not affected
        stored = await store.read(a[0])
        await store.update(stored, record)  # an act keeps the quota entry (sliding expiry)
        await store.delete(a[0])  # a deleted session frees the client's place at once
        assert await store.create(record, "10.0.0.1")
        with pytest.raises(SessionError):
            await store.create(record, "10.0.0.1")
        await store.aclose()

    with RedisServer(tmp_path / "redis") as server:
        asyncio.run(scenario(server.url))


# ------------------------------------------------------------------------------------------ /v1/compat
@contextmanager
def _in_process_server(registry: Path, **config: object) -> Iterator[str]:
    import uvicorn

    from hide.server.app import ServerConfig, create_app
    from hide.server.edge import GuardedHttpToolsProtocol

    app = create_app(ServerConfig(registry=registry, **config))  # type: ignore[arg-type]
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="critical",
                                        http=GuardedHttpToolsProtocol))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not srv.started and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        srv.should_exit = True
        thread.join(timeout=10)


@pytest.fixture
def slow_compat(monkeypatch: pytest.MonkeyPatch) -> dict[str, float]:
    """``compat_matrix`` made slow (``seconds``) and counted (``calls``)."""
    import hide.composer

    real = hide.composer.compat_matrix
    box = {"calls": 0, "seconds": 1.0}

    def slow(registry: object) -> object:
        box["calls"] += 1
        time.sleep(box["seconds"])
        return real(registry)

    monkeypatch.setattr(hide.composer, "compat_matrix", slow)
    return box


def test_compat_is_computed_once_and_cached(registry: Path, tmp_path: Path, slow_compat: dict[str, float]) -> None:
    own = copy_registry(registry, tmp_path / "registry")
    with _in_process_server(own) as url:
        with ThreadPoolExecutor(6) as ex:
            answers = list(ex.map(lambda _: httpx.get(url + "/v1/compat", timeout=30), range(6)))
        codes = sorted(r.status_code for r in answers)
        assert slow_compat["calls"] == 1 and 200 in codes and set(codes) <= {200, 503}, codes
        assert all(r.json()["error"]["code"] in ("compat_in_progress", "overloaded") for r in answers
                   if r.status_code == 503)
        t0 = time.monotonic()
        again = httpx.get(url + "/v1/compat", timeout=30)
        assert again.status_code == 200 and time.monotonic() - t0 < 0.5 and slow_compat["calls"] == 1
        assert again.json() == next(r.json() for r in answers if r.status_code == 200)
        make_tiny_registry(own, seed=1)  # new versions: the listing changed, the matrix is computed again
        time.sleep(2.1)  # the listing is trusted for ref_ttl_s
        assert httpx.get(url + "/v1/compat", timeout=30).status_code == 200 and slow_compat["calls"] == 2


def test_compat_runs_under_the_time_budget(registry: Path, slow_compat: dict[str, float]) -> None:
    slow_compat["seconds"] = 2.5
    with _in_process_server(registry, request_budget_s=1.0) as url:
        t0 = time.monotonic()
        first = httpx.get(url + "/v1/compat", timeout=30)
        assert first.status_code == 503 and first.json()["error"]["code"] == "time_budget_exceeded"
        assert time.monotonic() - t0 < 2.2
        health = httpx.get(url + "/healthz", timeout=5)
        assert health.status_code == 200
        time.sleep(2.0)  # the computation finishes in the background and fills the cache
        assert httpx.get(url + "/v1/compat", timeout=30).status_code == 200 and slow_compat["calls"] == 1


# ------------------------------------------------------------------------------------------ secrets, TLS
def _environ(pid: int) -> bytes:
    return Path(f"/proc/{pid}/environ").read_bytes()


def test_publish_token_from_a_file_not_in_argv_nor_environment(registry: Path, tmp_path: Path) -> None:
    token = "file-token-0123456789"
    token_file = tmp_path / "token"
    token_file.write_text(token + "\n")
    token_file.chmod(0o600)
    own = copy_registry(registry, tmp_path / "registry")
    with ServerProcess(own, extra=["--token-file", str(token_file), "--workers", "2"]) as srv:
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            denied = c.post("/v1/models/planner/x", headers={"Authorization": "Bearer nope"}, json={})
            assert denied.status_code == 403
            ok = c.post("/v1/models/planner/x", headers={"Authorization": f"Bearer {token}"}, json={})
            assert ok.status_code == 422  # past the token check
        for pid in [srv.pid, *srv.children()]:
            assert token.encode() not in Path(f"/proc/{pid}/cmdline").read_bytes()
            assert token.encode() not in _environ(pid), pid


def test_token_env_is_not_inherited_by_workers(registry: Path) -> None:
    with ServerProcess(registry, token="env-token-9876543210", extra=["--workers", "2"]) as srv:
        children = srv.children()
        assert children
        for pid in children:
            assert b"env-token-9876543210" not in _environ(pid)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl to make a test certificate")
def test_tls(registry: Path, tmp_path: Path) -> None:
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
                   check=True, capture_output=True)
    srv = ServerProcess(registry, extra=["--ssl-certfile", str(cert), "--ssl-keyfile", str(key)])
    srv.url = srv.url.replace("http://", "https://")
    import os
    import ssl

    ctx = ssl.create_default_context(cafile=str(cert))
    old = os.environ.get("SSL_CERT_FILE")
    os.environ["SSL_CERT_FILE"] = str(cert)  # ServerProcess' own health wait uses httpx's defaults
    try:
        with srv:
            resp = httpx.post(srv.url + "/v1/subgoal", json={"grid": COMPLEX, "pose": START, "goal": GOAL},
                              verify=ctx, timeout=30)
            assert resp.status_code == 200, resp.text
            with pytest.raises(httpx.HTTPError):
                httpx.get(srv.url.replace("https://", "http://") + "/healthz", timeout=5)
    finally:
        if old is None:
            os.environ.pop("SSL_CERT_FILE", None)
        else:
            os.environ["SSL_CERT_FILE"] = old
