"""The REST server, end to end: a real ``hide serve`` process on loopback with a tmp registry.

The registry holds real (seeded, untrained) layers published and composed through the normal path
(:func:`hide.server.testing.make_tiny_registry`).
"""

from __future__ import annotations

import base64
import hashlib
import json
import subprocess
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from hide.server.sessions import SessionError, SessionStore
from hide.server.testing import ServerProcess, copy_registry, hide_executable, make_tiny_registry

TOKEN = "s3cret-token"
COMPLEX = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
START, GOAL = [-6.0, 6.0], [2.0, 6.0]


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("srv") / "registry"
    make_tiny_registry(root)
    return root


@pytest.fixture(scope="module")
def server(registry: Path, tmp_path_factory: pytest.TempPathFactory):
    log = tmp_path_factory.mktemp("srvlog") / "server.log"
    with ServerProcess(registry, token=TOKEN, log=log) as srv:
        yield srv


@pytest.fixture(scope="module")
def client(server: ServerProcess):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        yield c


def body(**over):
    out = {"planner": "ball", "grid": COMPLEX, "cell_size": 4.0, "pose": START, "goal": GOAL}
    out.update(over)
    return out


def post_raw(client: httpx.Client, path: str, text: str | bytes) -> httpx.Response:
    return client.post(path, content=text, headers={"content-type": "application/json"})


def assert_error(resp: httpx.Response, status: int, code: str | None = None, field: str | None = None,
                 words: tuple[str, ...] = ()) -> dict:
    assert resp.status_code == status, resp.text
    err = resp.json()["error"]
    assert set(err) == {"code", "message", "field"}
    if code:
        assert err["code"] == code, err
    if field:
        assert err["field"] == field, err
    for w in words:
        assert w.lower() in err["message"].lower(), err
    return err


# ------------------------------------------------------------------------------------------------ health
def test_health_ready_openapi(client: httpx.Client) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz").json()
    assert ready["status"] == "ready" and ready["planner"]["ref"] == "planner/ball@1"
    spec = client.get("/openapi.json").json()
    for path in ("/v1/subgoal", "/v1/act", "/v1/sessions", "/v1/models/{kind}/{name}", "/readyz"):
        assert path in spec["paths"]
    assert spec["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    page = client.get("/")
    assert page.status_code == 200 and "<canvas" in page.text


def test_readyz_503_on_empty_registry(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with ServerProcess(tmp_path / "empty") as srv:
        err = assert_error(httpx.get(srv.url + "/readyz", timeout=30), 503, "not_ready", words=("ball",))
        assert "not found" in err["message"]
        assert httpx.get(srv.url + "/healthz").status_code == 200


# ------------------------------------------------------------------------------------------------ subgoal
def test_subgoal_contract(client: httpx.Client) -> None:
    resp = client.post("/v1/subgoal", json=body(return_value_map=True))
    assert resp.status_code == 200, resp.text
    out = resp.json()
    assert out["frame"] == "relative"
    assert out["model"]["ref"] == "planner/ball@1" and len(out["model"]["sha256"]) == 64
    np.testing.assert_allclose(np.array(out["absolute"]) - START, out["subgoal"], atol=1e-9)
    cov = np.array(out["covariance"])
    assert cov.shape == (2, 2) and np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert np.array(out["value_map"]).shape == (24, 24)  # 6 cells × 4 px
    assert out["scale"]["factor"] == 1.0
    # no value map unless asked; covariance can be switched off
    lean = client.post("/v1/subgoal", json=body(return_covariance=False)).json()
    assert "value_map" not in lean and "covariance" not in lean
    assert lean["absolute"] == out["absolute"]


def test_subgoal_matches_in_process_planner(client: httpx.Client, registry: Path) -> None:
    """The server's cached-value path gives exactly HiDePlanner.plan's decision."""
    from hide.agents.grid import GridFrame, occupancy
    from hide.agents.maze import Layout
    from hide.registry import Registry

    planner = Registry(registry).load_layer("planner/ball")
    lay = Layout(tuple(COMPLEX))
    occ, frame = occupancy(lay, 4), GridFrame.for_layout(lay, 4.0, 4)
    rng = np.random.default_rng(0)
    free = lay.free_cells()
    for _ in range(12):
        r, c = free[int(rng.integers(len(free)))]
        x, y = lay.cell_center(r, c, 4.0)
        pose = [x + float(rng.uniform(-1.5, 1.5)), y + float(rng.uniform(-1.5, 1.5))]
        gr, gc = free[int(rng.integers(len(free)))]
        goal = list(lay.cell_center(gr, gc, 4.0))
        want = planner.plan(occ, frame, np.array(pose), np.array(goal))
        got = client.post("/v1/subgoal", json=body(pose=pose, goal=goal, return_value_map=True)).json()
        assert tuple(got["pixel"]) == tuple(want.pixel)
        np.testing.assert_allclose(got["absolute"], want.absolute, atol=1e-9)
        np.testing.assert_allclose(got["covariance"], want.covariance, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got["value_map"], want.value_map, atol=1e-4)


def test_subgoal_scales_explicitly(client: httpx.Client) -> None:
    base = client.post("/v1/subgoal", json=body()).json()
    half = client.post("/v1/subgoal", json=body(cell_size=2.0, pose=[v / 2 for v in START],
                                                 goal=[v / 2 for v in GOAL])).json()
    assert half["scale"] == {"request_cell_size": 2.0, "planner_cell_size": 4.0, "factor": 2.0}
    np.testing.assert_allclose(half["absolute"], np.array(base["absolute"]) / 2)
    np.testing.assert_allclose(half["covariance"], np.array(base["covariance"]) / 4)


def test_plan_path_reaches_goal_cell(client: httpx.Client) -> None:
    out = client.post("/v1/plan_path", json=body(max_steps=64)).json()
    assert out["steps"], out
    poses = [s["pose"] for s in out["steps"]]
    assert poses[0] == START
    for a, b in zip(out["steps"], out["steps"][1:], strict=False):
        assert b["pose"] == a["absolute"]  # each step starts where the previous subgoal was
    if out["reached"]:
        assert max(abs(np.array(out["steps"][-1]["absolute"]) - GOAL)) <= 1.0


# ------------------------------------------------------------------------------------------------ bad input
BAD_CASES = [
    ("ragged", body(grid=["#####", "#S.#", "#####"]), 422, "invalid_grid", "grid[1]", ("ragged", "row 1")),
    ("symbol", body(grid=["#####", "#S.x#", "#####"]), 422, "invalid_grid", "grid[1]", ("'x'",)),
    ("too large", body(grid=["#" * 129] * 129), 422, "grid_too_large", "grid", ("129×129", "128")),
    ("outside", body(pose=[100.0, 0.0]), 422, "outside_grid", "pose", ("outside",)),
    ("pose in wall", body(pose=[-10.0, 10.0]), 422, "inside_wall", "pose", ("wall",)),
    ("goal in wall", body(goal=[-2.0, 6.0]), 422, "inside_wall", "goal", ("wall",)),
    ("unknown planner", body(planner="nope"), 404, "unknown_model", "planner", ("nope",)),
    ("bad ref", body(planner="Bad Name!"), 422, "invalid_ref", "planner", ("invalid",)),
    ("agent as planner", body(planner="agent/ball-ball"), 422, "invalid_ref", "planner", ("planner",)),
    ("pose length", body(pose=[1.0]), 422, "invalid_request", "pose", ()),
    ("cell size", body(cell_size=0), 422, "invalid_request", "cell_size", ("greater than 0",)),
    ("extra field", body(return_valuemap=True), 422, "invalid_request", "return_valuemap", ("unknown field",)),
    ("empty grid", body(grid=[]), 422, "invalid_request", "grid", ()),
    ("grid type", body(grid="#####"), 422, "invalid_request", "grid", ()),
    ("all walls", body(grid=["###", "###"]), 422, "invalid_grid", "grid", ("no free",)),
]


@pytest.mark.parametrize("name,payload,status,code,field,words", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_subgoal_bad_input(client: httpx.Client, name, payload, status, code, field, words) -> None:
    assert_error(client.post("/v1/subgoal", json=payload), status, code, field, words)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_rejected(client: httpx.Client, literal: str) -> None:
    # Python's json (and so FastAPI) parses NaN/Infinity literals; 1e999 overflows to inf.
    text = json.dumps(body()).replace("[-6.0, 6.0]", f"[{literal}, 6.0]")
    assert literal in text
    assert_error(post_raw(client, "/v1/subgoal", text), 422, "invalid_request", "pose[0]", ("finite",))


def test_malformed_and_oversized_bodies(client: httpx.Client) -> None:
    assert_error(post_raw(client, "/v1/subgoal", '{"grid": ['), 400, "malformed_json", words=("json",))
    assert_error(post_raw(client, "/v1/subgoal", b"\xff\xfe"), 400, "malformed_json")
    assert_error(post_raw(client, "/v1/subgoal", "[1, 2]"), 422, "invalid_request")
    assert_error(post_raw(client, "/v1/subgoal", ""), 422, "invalid_request", words=("body",))
    big = json.dumps(body(grid=["." * 1000] * 1100))  # ~1.1 MB > the 1 MiB default
    assert_error(post_raw(client, "/v1/subgoal", big), 413, "body_too_large", words=("1048576",))

    def chunks():  # no Content-Length: the limit is enforced while streaming
        for _ in range(20):
            yield b" " * 100_000

    resp = client.post("/v1/subgoal", content=chunks(), headers={"content-type": "application/json"})
    assert_error(resp, 413, "body_too_large")
    assert_error(client.get("/v1/nothing"), 404, "not_found")
    assert_error(client.get("/v1/subgoal"), 405, "method_not_allowed")
    # and it still answers afterwards
    assert client.post("/v1/subgoal", json=body()).status_code == 200


# ------------------------------------------------------------------------------------------------ acting
def act(client: httpx.Client, sid: str, position=START, obs=(0.0, 0.0, 0.0, 0.0)) -> httpx.Response:
    return client.post("/v1/act", json={"session": sid, "observation": list(obs), "position": list(position),
                                        "goal": GOAL})


def test_sessions_act_replans_every_h_steps(client: httpx.Client, registry: Path) -> None:
    from hide.agents.maze import Layout
    from hide.registry import Registry

    created = client.post("/v1/sessions", json={"agent": "agent/ball-ball", "grid": COMPLEX, "cell_size": 4.0})
    assert created.status_code == 201, created.text
    s = created.json()
    assert s["horizon"] == 40 and s["observation_dim"] == 4 and s["action_dim"] == 2 and s["expires_in"] > 0
    # the same episode in-process, through the one acting code path
    ref_agent = Registry(registry).load_agent("agent/ball-ball")
    ref_agent.reset(Layout(tuple(COMPLEX)), 4.0)
    replans = []
    for k in range(45):
        out = act(client, s["session"], obs=(0.01 * k, 0.0, 0.0, 0.0)).json()
        want = ref_agent.act({"observation": np.array([0.01 * k, 0, 0, 0]), "achieved_goal": np.array(START),
                              "desired_goal": np.array(GOAL)})
        np.testing.assert_allclose(out["action"], want, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(out["subgoal"], ref_agent.subgoal)
        assert out["steps"] == k + 1
        replans.append(out["replanned"])
    # the body does not move, so only the H-step budget forces re-plans: steps 1 and 41
    assert [i for i, r in enumerate(replans) if r] == [0, 40]
    assert client.delete(f"/v1/sessions/{s['session']}").status_code == 204
    assert_error(act(client, s["session"]), 410, "session_deleted", "session", ("deleted",))
    assert_error(act(client, "never-issued"), 404, "unknown_session", "session")


def test_act_bad_input_and_stateless(client: httpx.Client) -> None:
    sid = client.post("/v1/sessions", json={"agent": "ball-ball", "grid": COMPLEX}).json()["session"]
    assert_error(act(client, sid, obs=(0.0,) * 5), 422, "invalid_observation", "observation",
                 ("5 values", "expects 4", "rot"))
    assert_error(act(client, sid, position=[50.0, 0.0]), 422, "outside_grid", "position")
    resp = client.post("/v1/act", json={"session": sid, "agent": "ball-ball", "observation": [0] * 4,
                                        "position": START, "goal": GOAL})
    assert_error(resp, 422, "invalid_request", "session", ("either",))
    resp = client.post("/v1/act", json={"observation": [0] * 4, "position": START, "goal": GOAL})
    assert_error(resp, 422, "invalid_request", "agent")
    assert_error(client.post("/v1/sessions", json={"agent": "agent/none", "grid": COMPLEX}), 404, "unknown_model",
                 "agent")
    stateless = client.post("/v1/act", json={"agent": "agent/ball-ball", "grid": COMPLEX, "observation": [0] * 4,
                                             "position": START, "goal": GOAL}).json()
    assert stateless["replanned"] is True and stateless["session"] is None and len(stateless["action"]) == 2
    client.delete(f"/v1/sessions/{sid}")


@pytest.mark.slow
def test_session_limits_over_http(registry: Path, tmp_path: Path) -> None:
    """--max-sessions / --session-ttl: 429 when all sessions are busy, 410 after expiry. No token: 403."""
    with ServerProcess(registry, extra=["--max-sessions", "2", "--session-ttl", "1.5"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=30) as c:
        req = {"agent": "agent/ball-ball", "grid": COMPLEX}
        a, b = (c.post("/v1/sessions", json=req).json()["session"] for _ in range(2))
        assert_error(c.post("/v1/sessions", json=req), 429, "too_many_sessions", words=("limit is 2",))
        time.sleep(1.7)
        assert_error(act(c, a), 410, "session_expired", words=("expired",))
        assert c.post("/v1/sessions", json=req).status_code == 201
        # publishing is off without a token, whatever the header says
        assert_error(c.post("/v1/models/planner/x", json={}, headers={"Authorization": f"Bearer {TOKEN}"}),
                     403, "publish_disabled")


def test_session_store_eviction_and_expiry() -> None:
    now = [0.0]
    store = SessionStore(ttl_s=10, max_sessions=2, min_idle_s=1, clock=lambda: now[0])
    s1, s2 = store.create("a1", {}), store.create("a2", {})
    with pytest.raises(SessionError) as busy:
        store.create("a3", {})
    assert busy.value.status == 429
    now[0] = 2.0
    store.get(s1.id)  # s1 used again: s2 is now the least recently used idle one
    s3 = store.create("a3", {})
    with pytest.raises(SessionError) as gone:
        store.get(s2.id)
    assert gone.value.status == 410 and gone.value.code == "session_evicted"
    now[0] = 20.0
    for s in (s1, s3):
        with pytest.raises(SessionError) as expired:
            store.get(s.id)
        assert expired.value.code == "session_expired"
    assert len(store) == 0


# ------------------------------------------------------------------------------------------------ registry
def test_registry_read_endpoints(client: httpx.Client, registry: Path) -> None:
    models = {(m["kind"], m["name"]): m for m in client.get("/v1/models").json()["models"]}
    assert set(models) == {("planner", "ball"), ("controller", "ball"), ("agent", "ball-ball")}
    assert [m["name"] for m in client.get("/v1/models?kind=planner").json()["models"]] == ["ball"]
    assert_error(client.get("/v1/models?kind=robot"), 404, "unknown_kind")
    show = client.get("/v1/models/planner/ball").json()
    assert show["aliases"]["latest"] == 1 and show["versions"][0]["layer_type"] == "hide.planner.mvprop"
    man = client.get("/v1/models/planner/ball/latest").json()
    assert man["ref"] == "planner/ball@1"
    weights = client.get("/v1/models/planner/ball/1/files/model.safetensors")
    assert weights.status_code == 200
    digest = hashlib.sha256(weights.content).hexdigest()
    assert digest == man["manifest"]["sha256"] == weights.headers["x-hide-sha256"]
    assert weights.content == (registry / "planner" / "ball" / "1" / "model.safetensors").read_bytes()
    assert client.get("/v1/models/planner/ball/1/files/manifest.json").json()["sha256"] == digest
    assert_error(client.get("/v1/models/planner/ball/9"), 404, "unknown_model")
    assert_error(client.get("/v1/models/planner/ball/1/files/secret.txt"), 404, "not_found")
    assert_error(client.get("/v1/models/planner/..%2F..%2Fetc/1"), 404)
    assert_error(client.get("/v1/models/planner/nope"), 404, "unknown_model")


def upload(client: httpx.Client, registry: Path, kind="planner", name="ball", token=TOKEN, manifest=None,
           blob=None) -> httpx.Response:
    d = registry / kind / "ball" / "1"
    manifest = manifest if manifest is not None else json.loads((d / "manifest.json").read_text())
    blob = blob if blob is not None else (d / "model.safetensors").read_bytes()
    headers = {"Authorization": f"Bearer {token}"} if token is not None else {}
    return client.post(f"/v1/models/{kind}/{name}", headers=headers,
                       json={"manifest": manifest, "weights_b64": base64.b64encode(blob).decode()})


def test_publish_auth_and_verification(server: ServerProcess, registry: Path, tmp_path: Path) -> None:
    with httpx.Client(base_url=server.url, timeout=60) as c:
        err = assert_error(upload(c, registry, token=None), 401, "unauthorized")
        assert "Bearer" in err["message"]
        resp = c.post("/v1/models/planner/x", json={}, headers={"Authorization": "Basic abc"})
        assert_error(resp, 401, "unauthorized")
        assert_error(upload(c, registry, token="wrong"), 403, "forbidden")
        # identical bytes to an existing version: idempotent, no new version
        same = upload(c, registry)
        assert same.status_code == 200 and same.json()["created"] is False and same.json()["version"] == 1
        # a new name gets version 1, then is served
        new = upload(c, registry, name="copy")
        assert new.status_code == 201, new.text
        assert new.json()["ref"] == "planner/copy@1"
        assert c.post("/v1/subgoal", json=body(planner="copy")).json()["model"]["ref"] == "planner/copy@1"
        man = json.loads((registry / "planner/ball/1/manifest.json").read_text())
        blob = (registry / "planner/ball/1/model.safetensors").read_bytes()
        # tampered weights: sha256 mismatch
        bad = bytearray(blob)
        bad[-1] ^= 0xFF
        assert_error(upload(c, registry, name="bad", blob=bytes(bad)), 422, "invalid_artifact", words=("sha256",))
        # a pickle in place of safetensors
        import pickle

        pkl = pickle.dumps({"w": [1.0, 2.0]})
        man_pkl = dict(man, sha256=hashlib.sha256(pkl).hexdigest())
        assert_error(upload(c, registry, name="bad", manifest=man_pkl, blob=pkl), 422, "invalid_artifact",
                     words=("pickle",))
        # unknown schema, wrong kind, bad base64, bad name
        assert_error(upload(c, registry, name="bad", manifest=dict(man, schema="evil/9")), 422, "invalid_artifact",
                     words=("schema",))
        assert_error(upload(c, registry, kind="controller", name="bad", manifest=man, blob=blob), 422)
        resp = c.post("/v1/models/planner/bad", headers={"Authorization": f"Bearer {TOKEN}"},
                      json={"manifest": man, "weights_b64": "not base64!!"})
        assert_error(resp, 422, "invalid_upload", "weights_b64")
        assert_error(upload(c, registry, name="Bad..Name"), 422, "invalid_name")
        assert "bad" not in [m["name"] for m in c.get("/v1/models?kind=planner").json()["models"]]


def test_upload_size_limit(registry: Path) -> None:
    with ServerProcess(registry, token=TOKEN, extra=["--max-upload-mb", "0.01"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=30) as c:
        assert_error(upload(c, registry, name="big"), 413, "body_too_large")


def run_hide(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*hide_executable(), *args], capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_publish_pull_round_trip(registry: Path, tmp_path: Path) -> None:
    """hide publish agent/… --to B, hide pull agent/… --from B into C: same sha256s, agent loads and acts."""
    from hide.registry import Registry

    remote = tmp_path / "remote"
    remote.mkdir()
    local = copy_registry(registry, tmp_path / "local")
    with ServerProcess(remote, token=TOKEN) as srv:
        denied = run_hide("publish", "planner/ball", "--to", srv.url, "--registry", str(local), "--token", "nope")
        assert denied.returncode == 1 and "403" in denied.stderr
        pushed = run_hide("publish", "agent/ball-ball", "--to", srv.url, "--registry", str(local), "--token", TOKEN)
        assert pushed.returncode == 0, pushed.stderr
        assert "published agent/ball-ball@1" in pushed.stdout
        again = run_hide("publish", "agent/ball-ball", "--to", srv.url, "--registry", str(local), "--token", TOKEN)
        assert again.returncode == 0 and "already there as planner/ball@1" in again.stdout, again.stdout

        third = tmp_path / "third"
        third.mkdir()
        pulled = run_hide("pull", "agent/ball-ball", "--from", srv.url, "--registry", str(third), "--json")
        assert pulled.returncode == 0, pulled.stderr
        records = json.loads(pulled.stdout)
        assert [r["ref"] for r in records] == ["planner/ball@1", "controller/ball@1", "agent/ball-ball@1"]
        repeat = json.loads(run_hide("pull", "planner/ball", "--from", srv.url, "--registry", str(third),
                                     "--json").stdout)
        assert repeat[0]["created"] is False
        missing = run_hide("pull", "planner/ghost", "--from", srv.url, "--registry", str(third))
        assert missing.returncode == 1 and "404" in missing.stderr
    src, dst = Registry(local), Registry(third)
    for ref in ("planner/ball", "controller/ball"):
        assert src.resolve(ref).sha256 == dst.resolve(ref).sha256
        a = (src.resolve(ref).path / "model.safetensors").read_bytes()
        assert a == (dst.resolve(ref).path / "model.safetensors").read_bytes()
    dst.verify("agent/ball-ball")
    agent = dst.load_agent("agent/ball-ball")
    assert agent.horizon == 40


# ------------------------------------------------------------------------------------------------ fuzz
@pytest.mark.slow
def test_fuzz_openapi_no_server_errors(server: ServerProcess) -> None:
    """Schemathesis cases from /openapi.json for every operation: never a 5xx, always the error shape."""
    import schemathesis
    from hypothesis import HealthCheck, given, settings

    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    failures = []
    calls = 0
    with httpx.Client(timeout=30) as _:
        for result in schema.get_all_operations():
            operation = result.ok()

            @settings(max_examples=25, deadline=None, database=None, derandomize=True,
                      suppress_health_check=list(HealthCheck))
            @given(case=operation.as_strategy())
            def check(case) -> None:
                nonlocal calls
                calls += 1
                resp = case.call(base_url=server.url, timeout=30)
                if resp.status_code >= 500:
                    failures.append((case.method, case.path, resp.status_code, resp.text[:300]))
                elif resp.status_code >= 400:
                    err = resp.json()["error"]
                    assert set(err) == {"code", "message", "field"} and err["message"]

            check()
    assert calls > 100
    assert not failures, failures[:5]


@pytest.mark.slow
def test_an_upload_never_moves_what_a_bare_ref_resolves_to(tmp_path: Path) -> None:
    """A new version uploaded to an existing name is served by its version, while bare ``planner/<name>``
    keeps resolving to the ``stable`` version (composition by interface: nobody's bare ref changes)."""
    import torch

    from hide.artifact import save_artifact
    from hide.layers import export_layer
    from hide.planners.planner import HiDePlanner, PlannerConfig
    from hide.registry import Registry

    root = tmp_path / "registry"
    make_tiny_registry(root)
    torch.manual_seed(7)
    tensors, manifest = export_layer(HiDePlanner(PlannerConfig()), name="ball", training={"note": "other seed"})
    save_artifact(tmp_path / "other", tensors, manifest)  # fills the manifest's sha256 and tensor table
    manifest = json.loads((tmp_path / "other" / "manifest.json").read_text())
    blob = (tmp_path / "other" / "model.safetensors").read_bytes()
    with ServerProcess(root, token=TOKEN) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        resp = c.post("/v1/models/planner/ball", headers={"Authorization": f"Bearer {TOKEN}"},
                      json={"manifest": manifest, "weights_b64": base64.b64encode(blob).decode()})
        assert resp.status_code == 201, resp.text
        assert resp.json()["version"] == 2
        assert c.post("/v1/subgoal", json=body()).json()["model"]["ref"] == "planner/ball@1"
        assert c.post("/v1/subgoal", json=body(planner="ball@2")).json()["model"]["ref"] == "planner/ball@2"
    assert Registry(root).resolve("planner/ball").version == 1


def _occupancy_grid(resolution: float = 0.25) -> dict:
    """A 6 m × 6 m room (24 × 24 cells of 0.25 m) with a wall across its middle that leaves a gap in the east;
    ROS convention: data row-major from the south-west cell, 100 occupied, 0 free, -1 unknown."""
    n = 24
    cells = np.zeros((n, n), dtype=int)  # [row from south, col from west]
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    cells[12, :18] = 100
    cells[3, 3] = -1
    return {"info": {"resolution": resolution, "width": n, "height": n,
                     "origin": {"position": {"x": -1.5, "y": -2.0, "z": 0.0}, "orientation": {"w": 1.0}}},
            "data": cells.ravel().tolist()}


def test_subgoal_on_a_ros_occupancy_grid(client: httpx.Client, registry: Path) -> None:
    """``/v1/subgoal/map``: pose, goal and answer in the map's frame; the planner plans on the map's image."""
    from hide.layers import export_layer, sealed_config
    from hide.planners.classical import ClassicalConfig, ClassicalPlanner
    from hide.registry import Registry

    sp = ClassicalPlanner(ClassicalConfig(method="shortest_path"))
    tensors, manifest = export_layer(sp, name="shortest-path")
    Registry(registry).publish("planner", "shortest-path", tensors, manifest, metadata=sealed_config(sp))
    # the wall is between pose and goal with its gap in the east: shortest path heads east first
    east = client.post("/v1/subgoal/map", json={"planner": "shortest-path", "occupancy_grid": _occupancy_grid(),
                                                 "map_metres_per_pixel": 0.25, "pose": [-0.5, -1.0],
                                                 "goal": [-0.5, 2.5]})
    assert east.status_code == 200, east.text
    assert east.json()["subgoal"][0] > 0.5 and east.json()["model"]["ref"] == "planner/shortest-path@1"
    req = {"planner": "ball", "occupancy_grid": _occupancy_grid(), "map_metres_per_pixel": 0.25,
           "pose": [-0.5, -1.0], "goal": [-0.5, 2.5]}
    resp = client.post("/v1/subgoal/map", json=req)
    assert resp.status_code == 200, resp.text
    out = resp.json()
    assert out["planner_grid"] == [24, 24] and out["scale"] == pytest.approx(4.0)  # 1 planner m per 0.25 map m
    np.testing.assert_allclose(np.array(out["absolute"]) - req["pose"], out["subgoal"], atol=1e-9)
    assert -1.5 <= out["absolute"][0] <= 4.5 and -2.0 <= out["absolute"][1] <= 4.0  # inside the map
    assert_error(client.post("/v1/subgoal/map", json={**req, "pose": [40.0, 0.0]}), 422, "outside_grid", "pose")
    broken = {**req, "occupancy_grid": {**_occupancy_grid(), "data": [0, 1]}}
    assert_error(client.post("/v1/subgoal/map", json=broken), 422, "invalid_map", "occupancy_grid")
    odd = {**req, "map_metres_per_pixel": 0.3}  # not a whole number of 0.25 m cells
    assert_error(client.post("/v1/subgoal/map", json=odd), 422, "invalid_map", words=("whole number",))
    assert_error(client.post("/v1/subgoal/map", json={**req, "unknown": "maybe"}), 422)
