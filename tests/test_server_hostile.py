"""Hostile input against a real ``hide serve`` (issue 22): every case is a 4xx in the error shape, never
a 5xx, and the server keeps answering. Also: auth before body, slow bodies, keep-alive after a 500,
and the publish checks (manifest vs the layer it builds, config sizes, concurrency, killed uploads)."""

from __future__ import annotations

import base64
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from hide.server.testing import ServerProcess, copy_registry, make_tiny_registry

TOKEN = "hostile-token"
COMPLEX = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
START, GOAL = [-6.0, 6.0], [2.0, 6.0]


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("hostile") / "registry"
    make_tiny_registry(root)
    return root


@pytest.fixture(scope="module")
def server(registry: Path, tmp_path_factory: pytest.TempPathFactory):
    own = copy_registry(registry, tmp_path_factory.mktemp("hostile-own") / "registry")
    log = tmp_path_factory.mktemp("hostile-log") / "server.log"
    with ServerProcess(own, token=TOKEN, log=log, extra=["--read-timeout", "1.5"]) as srv:
        yield srv


@pytest.fixture(scope="module")
def client(server: ServerProcess):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        yield c


def body(**over):
    out = {"planner": "ball", "grid": COMPLEX, "cell_size": 4.0, "pose": START, "goal": GOAL}
    out.update(over)
    return out


def assert_4xx(resp: httpx.Response, status: int, code: str | None = None, field: str | None = None) -> dict:
    assert resp.status_code == status, resp.text
    err = resp.json()["error"]
    assert set(err) == {"code", "message", "field"} and err["message"]
    if code:
        assert err["code"] == code, err
    if field:
        assert err["field"] == field, err
    return err


# ------------------------------------------------------------------------------------------ numbers and types
COERCIONS = [
    ("pose strings", body(pose=["1", "2"]), "pose[0]"),
    ("cell_size string", body(cell_size="4"), "cell_size"),
    ("pose bool", body(pose=[True, 0.0]), "pose[0]"),
    ("flag as int", body(return_value_map=1), "return_value_map"),
    ("planner as number", body(planner=3), "planner"),
    ("grid row as number", body(grid=[123]), "grid[0]"),
]


@pytest.mark.parametrize("name,payload,field", COERCIONS, ids=[c[0] for c in COERCIONS])
def test_no_coercion(client: httpx.Client, name: str, payload: dict, field: str) -> None:
    assert_4xx(client.post("/v1/subgoal", json=payload), 422, "invalid_request", field)


def test_max_steps_must_be_an_integer(client: httpx.Client) -> None:
    for bad in (32.0, "32", True):
        assert_4xx(client.post("/v1/plan_path", json=body(max_steps=bad)), 422, "invalid_request", "max_steps")


@pytest.mark.parametrize("pose,cell", [([1e308, 0.0], 0.5), ([0.0, -1e308], 0.5), ([1e300, 1e300], 1e-300),
                                       ([-1.7e308, 1.7e308], 1e4)])
def test_huge_coordinates_are_outside_not_500(client: httpx.Client, pose: list[float], cell: float) -> None:
    assert_4xx(client.post("/v1/subgoal", json=body(pose=pose, cell_size=cell)), 422, "outside_grid", "pose")
    assert_4xx(client.post("/v1/plan_path", json=body(pose=pose, cell_size=cell)), 422, "outside_grid", "pose")


def test_act_with_huge_observation(client: httpx.Client) -> None:
    sid = client.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX}).json()["session"]
    for obs in ([1e308] * 4, [-3.4e38] * 4, [1e308, -1e308, 1e308, -1e308]):
        for req in ({"session": sid}, {"agent": "agent/ball-ball", "grid": COMPLEX}):
            resp = client.post("/v1/act", json={**req, "observation": obs, "position": START, "goal": GOAL})
            assert resp.status_code < 500, resp.text
            if resp.status_code == 200:  # an answer is only ever finite numbers
                assert all(abs(v) < float("inf") for v in resp.json()["action"])
            else:
                assert_4xx(resp, 422, "non_finite_output", "observation")
    assert client.post("/v1/act", json={"session": sid, "observation": [0.0] * 4, "position": START,
                                        "goal": GOAL}).status_code == 200


# ------------------------------------------------------------------------------------------ names and versions
@pytest.mark.parametrize("ref", ["ball@²", "ball@١", "ball@1\n", "ball\n", "planner/ball@¹", "ｂall", "ball@0x1"])
def test_non_ascii_refs_refused(client: httpx.Client, ref: str) -> None:
    resp = client.post("/v1/subgoal", json=body(planner=ref))
    assert resp.status_code in (404, 422), resp.text
    assert resp.json()["error"]["field"] == "planner"


@pytest.mark.parametrize("version", ["²", "١", "1%0A", "%C2%B9", "1.0"])
def test_non_ascii_versions_in_paths(client: httpx.Client, version: str) -> None:
    assert_4xx(client.get(f"/v1/models/planner/ball/{version}"), 404)
    assert_4xx(client.get(f"/v1/models/planner/ball/{version}/files/manifest.json"), 404)


def test_name_with_newline_not_published(client: httpx.Client, registry: Path) -> None:
    resp = client.post("/v1/models/planner/ball%0A", headers={"Authorization": f"Bearer {TOKEN}"},
                       json=_upload_body(registry))
    assert_4xx(resp, 422, "invalid_name", "name")
    assert_4xx(client.get("/v1/models/planner/ball%0A"), 404)
    names = [m["name"] for m in client.get("/v1/models?kind=planner").json()["models"]]
    assert names.count("ball") == 1


# ------------------------------------------------------------------------------------------ content type, bodies
def test_wrong_content_type_is_415(client: httpx.Client) -> None:
    text = json.dumps(body())
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"):
        resp = client.post("/v1/subgoal", content=text, headers={"content-type": ctype})
        assert_4xx(resp, 415, "unsupported_media_type")
    resp = client.post("/v1/subgoal", content=text.encode())  # no content type at all
    assert_4xx(resp, 415, "unsupported_media_type")
    ok = client.post("/v1/subgoal", content=text, headers={"content-type": "application/json; charset=utf-8"})
    assert ok.status_code == 200, ok.text


def _raw(server: ServerProcess, head: bytes, payload: bytes = b"", wait: float = 10.0) -> tuple[bytes, float]:
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", server.port), timeout=wait) as s:
        s.sendall(head + payload)
        data = b""
        try:
            while b"\r\n\r\n" not in data:
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
        except TimeoutError:
            pass
    return data, time.monotonic() - t0


def test_slow_body_gets_408(server: ServerProcess) -> None:
    head = (b"POST /v1/subgoal HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 1000\r\n\r\n")
    data, took = _raw(server, head, b'{"grid": [')  # then nothing: the server gives up after --read-timeout
    assert data.startswith(b"HTTP/1.1 408"), data[:200]
    assert 1.0 < took < 8.0


def test_upload_auth_before_body(server: ServerProcess) -> None:
    """A 40 MB upload announced without (or with a wrong) token is refused before any of it is sent."""
    for auth in (b"", b"Authorization: Bearer wrong\r\n"):
        head = (b"POST /v1/models/planner/big HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n" + auth
                + b"Content-Length: 40000000\r\n\r\n")
        rss0 = server.rss_kib()
        data, took = _raw(server, head)
        assert data.split(b" ")[1] in (b"401", b"403"), data[:200]
        assert took < 2.0 and server.rss_kib() - rss0 < 20_000


def test_upload_with_token_but_slow_body_gets_408(server: ServerProcess) -> None:
    head = (b"POST /v1/models/planner/slow HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Authorization: Bearer " + TOKEN.encode() + b"\r\nContent-Length: 4000\r\n\r\n")
    with ServerProcess(server.registry, token=TOKEN, extra=["--upload-timeout", "1"]) as srv:
        data, took = _raw(srv, head, b'{"manifest": ')
        assert data.startswith(b"HTTP/1.1 408"), data[:200]
        assert took < 8.0
        assert httpx.get(srv.url + "/healthz", timeout=5).status_code == 200


# ------------------------------------------------------------------------------------------ keep-alive after a 500
def test_keep_alive_survives_a_500(registry: Path) -> None:
    """A bug (an exception escaping an endpoint) is a 500 in the error shape; the connection stays usable."""
    import uvicorn

    from hide.server.app import ServerConfig, create_app
    from hide.server.testing import free_port

    app = create_app(ServerConfig(registry=registry))

    @app.get("/boom")
    def boom() -> None:
        raise RuntimeError("a bug")

    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="critical", http="httptools"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 20
        while not srv.started and time.monotonic() < deadline:
            time.sleep(0.05)
        failures = 0
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10) as c:
            for i in range(30):
                resp = c.get("/boom")
                assert resp.status_code == 500 and resp.json()["error"]["code"] == "internal"
                assert "connection" not in resp.headers or resp.headers["connection"] != "close"
                try:
                    ok = c.post("/v1/subgoal", json=body()) if i % 2 else c.get("/healthz")
                    failures += ok.status_code != 200
                except httpx.HTTPError:
                    failures += 1
        assert failures == 0
    finally:
        srv.should_exit = True
        thread.join(timeout=10)


# ------------------------------------------------------------------------------------------ publish
def _manifest_and_blob(registry: Path, kind: str = "planner") -> tuple[dict, bytes]:
    d = registry / kind / "ball" / "1"
    return json.loads((d / "manifest.json").read_text()), (d / "model.safetensors").read_bytes()


def _upload_body(registry: Path, manifest: dict | None = None, blob: bytes | None = None,
                 kind: str = "planner") -> dict:
    man, data = _manifest_and_blob(registry, kind)
    return {"manifest": manifest if manifest is not None else man,
            "weights_b64": base64.b64encode(blob if blob is not None else data).decode()}


def _publish(c: httpx.Client, kind: str, name: str, payload: dict) -> httpx.Response:
    return c.post(f"/v1/models/{kind}/{name}", headers={"Authorization": f"Bearer {TOKEN}"}, json=payload)


def _bad_manifests(registry: Path) -> list[tuple[str, dict, str]]:
    man, _ = _manifest_and_blob(registry)
    cman, _ = _manifest_and_blob(registry, "controller")
    key = next(iter(man["tensors"]))
    return [
        ("tensor entry a string", dict(man, tensors={**man["tensors"], key: "x"}), "planner"),
        ("tensor shape a number", dict(man, tensors={**man["tensors"], key: {"shape": 5, "dtype": "F32"}}),
         "planner"),
        ("tensors a list", dict(man, tensors=[1, 2]), "planner"),
        ("config a string", dict(man, config="x"), "planner"),
        ("config unknown key", dict(man, config={**man["config"], "evil": 1}), "planner"),
        ("layer_type a list", dict(man, layer_type=["x"]), "planner"),
        ("interface a string", dict(man, interface="x"), "planner"),
        ("interface body changed", dict(man, interface={**man["interface"], "body": "ant"}), "planner"),
        ("controller as planner", dict(cman, kind="planner"), "controller"),
    ]


def test_malformed_manifests_are_4xx(client: httpx.Client, registry: Path) -> None:
    for name, manifest, blob_kind in _bad_manifests(registry):
        _, blob = _manifest_and_blob(registry, blob_kind)
        resp = _publish(client, "planner", "evil", _upload_body(registry, manifest=manifest, blob=blob))
        assert resp.status_code == 422, (name, resp.text)
    assert "evil" not in [m["name"] for m in client.get("/v1/models").json()["models"]]
    assert client.get("/v1/models").status_code == 200  # and the listing still works


def test_oversized_config_refused_before_allocating(server: ServerProcess, client: httpx.Client,
                                                    registry: Path) -> None:
    man, _ = _manifest_and_blob(registry)
    rss0 = server.rss_kib()
    for hidden in (20000, 200000):
        resp = _publish(client, "planner", "huge", _upload_body(registry, manifest=dict(
            man, config={**man["config"], "hidden": hidden})))
        err = assert_4xx(resp, 422, "invalid_artifact")
        assert "do not fit" in err["message"]
    assert server.rss_kib() - rss0 < 100_000  # KiB; building it would take 1.5 GiB (hidden=20000)


def test_parallel_identical_uploads_make_one_version(server: ServerProcess, registry: Path) -> None:
    payload = _upload_body(registry)

    def one(_: int) -> httpx.Response:
        with httpx.Client(base_url=server.url, timeout=60) as c:
            return _publish(c, "planner", "twin", payload)

    with ThreadPoolExecutor(8) as ex:
        results = list(ex.map(one, range(8)))
    codes = sorted(r.status_code for r in results)
    assert codes == [200] * 7 + [201], [r.text for r in results]  # uploads beyond 2 at once wait their turn
    ok = [r.json() for r in results]
    assert sum(o["created"] for o in ok) == 1 and {o["version"] for o in ok} == {1}
    assert httpx.get(server.url + "/v1/models/planner/twin").json()["versions"][-1]["version"] == 1


_KILLED_STAGER = """
import os, sys, time
from hide.registry import Registry
with Registry(sys.argv[1]).staging() as stage:
    (stage / "model.safetensors").write_bytes(b"x" * 1000)
    print(stage, flush=True)
    time.sleep(60)
"""


def test_killed_upload_staging_is_cleaned(registry: Path, tmp_path: Path) -> None:
    own = copy_registry(registry, tmp_path / "registry")
    repo = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([repo, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_STAGER, str(own)], stdout=subprocess.PIPE, text=True,
                            env=env)
    stage = Path(proc.stdout.readline().strip())
    assert stage.is_dir()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert stage.is_dir()  # a kill runs no cleanup
    with ServerProcess(own, token=TOKEN):
        assert not stage.exists()  # the server's start removed it (its pid is gone)
