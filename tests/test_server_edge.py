"""Limits at the edge (issue 43, items 1 and 3) against a real ``hide serve`` on loopback: huge or many headers
are a fast 431, a slow head a 408, silent and idle connections are closed, and one client's connections cannot
take every other client's place (a second loopback address, 127.0.0.2, plays the other client)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import httpx
import pytest

from hide.server.edge import EdgeLimits
from hide.server.testing import ServerProcess, make_tiny_registry

HEADER_TIMEOUT, KEEP_ALIVE, MAX_CONN, PER_CLIENT = 1.0, 1.0, 40, 10


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("edge") / "registry"
    make_tiny_registry(root)
    log = tmp_path_factory.mktemp("edge-log") / "server.log"
    with ServerProcess(root, log=log, extra=["--header-timeout", str(HEADER_TIMEOUT), "--keep-alive", str(KEEP_ALIVE),
                                             "--max-connections", str(MAX_CONN), "--max-connections-per-client",
                                             str(PER_CLIENT), "--max-header-kb", "16"]) as srv:
        yield srv


def _connect(server: ServerProcess, source: str = "127.0.0.1", timeout: float = 10.0) -> socket.socket:
    return socket.create_connection(("127.0.0.1", server.port), timeout=timeout, source_address=(source, 0))


def _exchange(server: ServerProcess, data: bytes, *, chunk: int | None = None,
              wait: float = 10.0) -> tuple[bytes, float]:
    """Send ``data`` (in ``chunk``-byte pieces), read until the server closes; (what came back, seconds)."""
    t0 = time.monotonic()
    with _connect(server, timeout=wait) as s:
        try:
            for i in range(0, len(data), chunk or max(len(data), 1)):
                s.sendall(data[i:i + (chunk or len(data))])
        except OSError:  # the server answered and closed while we were still sending
            pass
        out = b""
        try:
            while chunk_in := s.recv(65536):
                out += chunk_in
        except OSError:
            pass
    return out, time.monotonic() - t0


def _healthz_ms(server: ServerProcess, source: str = "127.0.0.1") -> float:
    with httpx.Client(transport=httpx.HTTPTransport(local_address=source), timeout=10) as c:
        t0 = time.monotonic()
        assert c.get(server.url + "/healthz").status_code == 200
        return (time.monotonic() - t0) * 1000


def test_huge_header_is_a_fast_431(server: ServerProcess) -> None:
    """A 64 MiB header used to be buffered whole (128 MiB froze the server 75 s): now 431 after 16 KiB."""
    head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: " + b"a" * (64 << 20) + b"\r\n\r\n"
    rss0 = server.rss_kib()
    out, took = _exchange(server, head, chunk=1 << 20)
    assert took < 5.0
    assert out == b"" or out.startswith(b"HTTP/1.1 431"), out[:100]  # a reset may beat the answer to the client
    assert server.rss_kib() - rss0 < 30_000
    assert _healthz_ms(server) < 1000


def test_long_url_and_many_headers_are_431(server: ServerProcess) -> None:
    out, _ = _exchange(server, b"GET /healthz?" + b"q" * 40_000 + b" HTTP/1.1\r\nHost: x\r\n\r\n")
    assert out.startswith(b"HTTP/1.1 431"), out[:100]
    many = b"GET /healthz HTTP/1.1\r\nHost: x\r\n" + b"".join(b"X-%d: 1\r\n" % i for i in range(150)) + b"\r\n"
    out, _ = _exchange(server, many)
    assert out.startswith(b"HTTP/1.1 431") and b"too_many_headers" in out, out[:300]
    ok, _ = _exchange(server, b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n" + b"X-A: b\r\n" * 50
                      + b"\r\n")
    assert ok.startswith(b"HTTP/1.1 200"), ok[:100]


def test_slow_head_gets_408_and_silent_connection_is_closed(server: ServerProcess) -> None:
    out, took = _exchange(server, b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # and never the blank line
    assert out.startswith(b"HTTP/1.1 408") and b"header_timeout" in out, out[:200]
    assert HEADER_TIMEOUT - 0.2 < took < HEADER_TIMEOUT + 3
    out, took = _exchange(server, b"")  # connects, sends nothing
    assert out == b"" and took < HEADER_TIMEOUT + 3


def test_slowloris_trickle_cannot_outlast_the_header_timeout(server: ServerProcess) -> None:
    """One header byte every 0.2 s keeps a connection busy but not beyond the head's deadline."""
    t0 = time.monotonic()
    with _connect(server) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        answer = b""
        try:
            for _ in range(50):
                s.sendall(b"X")
                time.sleep(0.2)
        except OSError:
            pass
        try:
            answer = s.recv(4096)
        except OSError:
            pass
    assert time.monotonic() - t0 < HEADER_TIMEOUT + 4
    assert answer == b"" or answer.startswith(b"HTTP/1.1 408"), answer[:100]


def test_idle_keep_alive_connection_is_closed(server: ServerProcess) -> None:
    out, took = _exchange(server, b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
    assert out.startswith(b"HTTP/1.1 200") and out.endswith(b'{"status":"ok"}')
    assert KEEP_ALIVE - 0.2 < took < KEEP_ALIVE + 3


def test_one_client_cannot_take_every_connection(server: ServerProcess) -> None:
    """A client holding its share of half-sent requests gets 503 for the next connection at once; another
    client is served as fast as ever; when the head timeout frees them, the first client is served again."""
    idle_ms = min(_healthz_ms(server, "127.0.0.2") for _ in range(5))
    held = []
    try:
        for _ in range(PER_CLIENT):
            s = _connect(server)
            s.sendall(b"GET /healthz HTTP/1.1\r\n")
            held.append(s)
        time.sleep(0.2)
        with _connect(server) as extra:
            t0 = time.monotonic()
            refused = extra.recv(4096)
            assert refused.startswith(b"HTTP/1.1 503") and b"too_many_connections" in refused, refused[:200]
            assert time.monotonic() - t0 < 1.0
        during = max(_healthz_ms(server, "127.0.0.2") for _ in range(10))
        assert during < max(50.0, 4 * idle_ms), (during, idle_ms)
    finally:
        for s in held:
            s.close()
    time.sleep(0.3)
    assert _healthz_ms(server) < 1000


def test_connection_cap_over_all_clients(server: ServerProcess) -> None:
    """Beyond --max-connections every new connection gets 503 at once (no socket left waiting)."""
    held = []
    try:
        for i in range(MAX_CONN):
            s = _connect(server, f"127.0.{i // PER_CLIENT + 2}.1")  # PER_CLIENT from each of 4 addresses
            s.sendall(b"GET /healthz HTTP/1.1\r\n")
            held.append(s)
        time.sleep(0.2)
        with _connect(server, "127.0.99.1") as extra:
            refused = extra.recv(4096)
        assert refused.startswith(b"HTTP/1.1 503"), refused[:200]
    finally:
        for s in held:
            s.close()
    time.sleep(0.3)
    assert _healthz_ms(server) < 1000


def test_edge_limits_are_checked() -> None:
    with pytest.raises(ValueError):
        EdgeLimits(max_header_bytes=10)
    with pytest.raises(ValueError):
        EdgeLimits(header_timeout_s=0)


def test_bad_edge_flags_refused(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hide.cli import app

    runner = CliRunner()
    for args, words in ((["--header-timeout", "0"], "--header-timeout"), (["--ssl-certfile", "x.pem"], "--ssl-keyfile"),
                        (["--publish-token", "abc"], "process list")):
        result = runner.invoke(app, ["serve", "--registry", str(tmp_path), *args])
        assert result.exit_code == 2, result.output
        assert words in result.output, result.output
