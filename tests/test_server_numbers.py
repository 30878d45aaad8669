"""Strict finite numbers and bounded derived sizes (issue 43, items 2, 4 and 8) against a real ``hide serve``:
each probe that was a 500 (or a 1.5 GB allocation) is a fast 422 naming its field; loose map numbers ("8", 8.9,
true) are refused; a pose on an obstacle of a map is a 422; errors and /readyz do not show the registry's path;
publishing identifies a version by its weights and its config."""

from __future__ import annotations

import base64
import json
import struct
import time
from pathlib import Path

import httpx
import pytest

from hide.server.testing import ServerProcess, copy_registry, make_tiny_registry

TOKEN = "numbers-token"
COMPLEX = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]


@pytest.fixture(scope="module")
def registry(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("numbers") / "registry"
    make_tiny_registry(root)
    return root


@pytest.fixture(scope="module")
def server(registry: Path, tmp_path_factory: pytest.TempPathFactory):
    own = copy_registry(registry, tmp_path_factory.mktemp("numbers-own") / "registry")
    log = tmp_path_factory.mktemp("numbers-log") / "server.log"
    with ServerProcess(own, token=TOKEN, log=log) as srv:
        yield srv


@pytest.fixture(scope="module")
def client(server: ServerProcess):
    with httpx.Client(base_url=server.url, timeout=30) as c:
        yield c


def assert_4xx(resp: httpx.Response, status: int, code: str | None = None, field: str | None = None) -> dict:
    assert resp.status_code == status, resp.text
    err = resp.json()["error"]
    assert set(err) == {"code", "message", "field"} and err["message"] and "\n" not in err["message"]
    if code:
        assert err["code"] == code, err
    if field:
        assert err["field"] == field, err
    return err


def _map(n: int = 8, resolution: object = 0.25, data: list[int] | None = None, **info: object) -> dict:
    meta = {"resolution": resolution, "width": n, "height": n, "origin": {"position": {"x": 0.0, "y": 0.0}}}
    meta.update(info)
    return {"info": meta, "data": data if data is not None else [0] * (n * n)}


def _map_req(grid: dict | str, **over: object) -> dict:
    return {"planner": "ball", "occupancy_grid": grid, "pose": [1.0, 1.0], "goal": [1.5, 1.5], **over}


def _raw_map(info: str, data: str = "[0]") -> str:
    return ('{"planner":"ball","occupancy_grid":{"info":' + info + ',"data":' + data + '},'
            '"pose":[0.5,0.5],"goal":[0.5,0.5]}')


def _post_raw(client: httpx.Client, path: str, text: str) -> httpx.Response:
    return client.post(path, content=text, headers={"content-type": "application/json"})


def test_a_good_map_still_answers(client: httpx.Client) -> None:
    resp = client.post("/v1/subgoal/map", json=_map_req(_map()))
    assert resp.status_code == 200, resp.text
    flat = {"resolution": 0.25, "width": 8, "height": 8, "origin": [0.0, 0.0, 0.0], "data": [0] * 64,
            "header": {"frame_id": "map", "stamp": {"sec": 1}}}  # a ROS message's extra fields are ignored
    resp = client.post("/v1/subgoal/map", json=_map_req(flat))
    assert resp.status_code == 200, resp.text


# the 13 × 500 of the probe, and the memory bomb
NON_FINITE = [
    ("width 1e999", _raw_map('{"resolution":0.25,"width":1e999,"height":1}'), "occupancy_grid.info.width"),
    ("width Infinity", _raw_map('{"resolution":0.25,"width":Infinity,"height":1}'), "occupancy_grid.info.width"),
    ("resolution 5e-324", _raw_map('{"resolution":5e-324,"width":1,"height":1}'), "occupancy_grid.info.resolution"),
    ("resolution 1e-300", _raw_map('{"resolution":1e-300,"width":1,"height":1}'), "occupancy_grid.info.resolution"),
    ("resolution 1e-7", _raw_map('{"resolution":1e-7,"width":1,"height":1}'), "occupancy_grid.info.resolution"),
    ("resolution NaN", _raw_map('{"resolution":NaN,"width":1,"height":1}'), "occupancy_grid.info.resolution"),
    ("origin of 400 digits", _raw_map('{"resolution":0.25,"width":1,"height":1,"origin":{"position":{"x":'
                                      + "9" * 400 + ',"y":0}}}'), "occupancy_grid.info.origin.position.x"),
    ("flat origin 1e308", '{"planner":"ball","occupancy_grid":{"resolution":0.25,"width":1,"height":1,'
                          '"origin":[1e308,0,0],"data":[0]},"pose":[0,0],"goal":[0,0]}', "occupancy_grid.origin[0]"),
    ("pose 1e300", _raw_map('{"resolution":0.25,"width":1,"height":1}').replace('"pose":[0.5,0.5]',
                                                                              '"pose":[1e300,0]'), "pose[0]"),
]


@pytest.mark.parametrize("name,text,field", NON_FINITE, ids=[c[0] for c in NON_FINITE])
def test_map_numbers_are_finite_and_bounded(client: httpx.Client, name: str, text: str, field: str) -> None:
    assert_4xx(_post_raw(client, "/v1/subgoal/map", text), 422, "invalid_request", field)


LOOSE = [("width as string", "8"), ("width 8.9", 8.9), ("width true", True), ("width 8.0", 8.0), ("width 0", 0)]


@pytest.mark.parametrize("name,width", LOOSE, ids=[c[0] for c in LOOSE])
def test_map_sides_are_whole_numbers(client: httpx.Client, name: str, width: object) -> None:
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(width=width))), 422, "invalid_request",
               "occupancy_grid.info.width")


def test_map_resolution_and_data_strict(client: httpx.Client) -> None:
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(resolution="0.25"))), 422, "invalid_request",
               "occupancy_grid.info.resolution")
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(data=[0] * 63 + [True]))), 422,
               "invalid_request", "occupancy_grid.data[63]")
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(data=[0] * 63 + [101]))), 422,
               "invalid_request", "occupancy_grid.data[63]")
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(data=[0] * 10))), 422, "invalid_map",
               "occupancy_grid")
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req({"data": [0]})), 422, "invalid_request",
               "occupancy_grid")


@pytest.mark.parametrize("resolution,mpp", [(2.5e-5, None), (1e-5, None), (1e-6, 0.004), (1e-3, 4.0)])
def test_map_memory_bomb_refused_before_allocating(server: ServerProcess, client: httpx.Client, resolution: float,
                                                   mpp: float | None) -> None:
    """A 1-cell map at a tiny resolution padded to billions of cells (182 bytes → +1.5 GB RSS): now a 422 naming
    the scale's field, in milliseconds, with no memory growth."""
    rss0 = server.rss_kib()
    t0 = time.monotonic()
    extra = {} if mpp is None else {"map_metres_per_pixel": mpp}
    resp = client.post("/v1/subgoal/map", json=_map_req(_map(1, resolution), pose=[0.0, 0.0], goal=[0.0, 0.0],
                                                        **extra))
    field = "map_metres_per_pixel" if mpp is not None else "occupancy_grid.info.resolution"
    err = assert_4xx(resp, 422, "too_much_work", field)
    assert "cells" in err["message"]
    assert time.monotonic() - t0 < 2.0 and server.rss_kib() - rss0 < 50_000


def test_pose_on_an_obstacle_or_an_all_wall_map(client: httpx.Client) -> None:
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(data=[100] * 64))), 422, "invalid_map",
               "occupancy_grid")
    walls = [0] * 64
    walls[0] = 100  # the south-west cell: the pose [0.1, 0.1] lies on it
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(data=walls), pose=[0.1, 0.1])), 422,
               "inside_wall", "pose")
    assert_4xx(client.post("/v1/subgoal/map", json=_map_req(_map(data=walls), goal=[0.1, 0.1])), 422,
               "inside_wall", "goal")


@pytest.mark.parametrize("cell", [1e-300, 5e-324, 1e-7, 1e-9])
def test_tiny_cell_size_is_422_not_overflow(client: httpx.Client, cell: float) -> None:
    """``factor**2`` overflowed (a 500) for cell_size 1e-300 with a pose inside the grid."""
    req = {"planner": "ball", "grid": COMPLEX, "cell_size": cell, "pose": [-1.5 * cell, 1.5 * cell],
           "goal": [0.5 * cell, 1.5 * cell]}
    assert_4xx(client.post("/v1/subgoal", json=req), 422, "invalid_value", "cell_size")
    assert_4xx(client.post("/v1/plan_path", json=req), 422, "invalid_value", "cell_size")


def test_errors_and_readyz_show_no_server_path(server: ServerProcess, client: httpx.Client) -> None:
    root = str(server.registry.resolve())
    resp = client.post("/v1/subgoal", json={"planner": "nosuch", "grid": COMPLEX, "pose": [-6.0, 6.0],
                                            "goal": [2.0, 6.0]})
    err = assert_4xx(resp, 404, "unknown_model", "planner")
    assert root not in err["message"] and str(server.registry) not in err["message"], err
    ready = client.get("/readyz")
    assert ready.status_code == 200 and root not in ready.text and str(server.registry) not in ready.text


# ------------------------------------------------------------------------------------------ publish
def _manifest_and_blob(registry: Path) -> tuple[dict, bytes]:
    d = registry / "planner" / "ball" / "1"
    return json.loads((d / "manifest.json").read_text()), (d / "model.safetensors").read_bytes()


def _publish(client: httpx.Client, name: str, manifest: dict, blob: bytes) -> httpx.Response:
    return client.post(f"/v1/models/planner/{name}", headers={"Authorization": f"Bearer {TOKEN}"},
                       json={"manifest": manifest, "weights_b64": base64.b64encode(blob).decode()})


def test_deep_safetensors_header_is_422(client: httpx.Client, registry: Path) -> None:
    """A 100,000-deep JSON header raised RecursionError (a 500) inside the registry's loader."""
    import hashlib

    man, _ = _manifest_and_blob(registry)
    depth = 100_000
    header = b'{"a":' + b"[" * depth + b"]" * depth + b"}"
    blob = struct.pack("<Q", len(header)) + header
    resp = _publish(client, "deep", dict(man, sha256=hashlib.sha256(blob).hexdigest()), blob)
    err = assert_4xx(resp, 422, "invalid_artifact", "weights_b64")
    assert "nests" in err["message"]
    shallow = b'{"a":' + b"[" * 20 + b"]" * 20 + b"}"
    blob = struct.pack("<Q", len(shallow)) + shallow
    assert_4xx(_publish(client, "deep", dict(man, sha256=hashlib.sha256(blob).hexdigest()), blob), 422,
               "invalid_artifact")
    assert client.get("/v1/models/planner/deep").status_code == 404


def test_publish_identity_is_weights_and_config(client: httpx.Client, registry: Path) -> None:
    """The same weights with an edited (valid) config are a new version, not ``created: false`` pointing at the
    old one; the same weights and config again are that version."""
    man, blob = _manifest_and_blob(registry)
    first = _publish(client, "ident", man, blob)
    assert first.status_code == 201, first.text
    again = _publish(client, "ident", dict(man, training={"note": "another note"}), blob)
    assert again.status_code == 200 and again.json()["version"] == first.json()["version"], again.text
    key = "sigma_init"  # a behaviour-changing number that the interface does not show
    edited = dict(man, config={**man["config"], key: man["config"][key] * 0.5 + 0.125})
    resp = _publish(client, "ident", edited, blob)
    assert resp.status_code == 201, resp.text
    out = resp.json()
    assert out["created"] and out["version"] == first.json()["version"] + 1
    stored = client.get(f"/v1/models/planner/ident/{out['version']}").json()["manifest"]
    assert stored["config"][key] == edited["config"][key]
    # and each is found again by its own identity
    assert _publish(client, "ident", edited, blob).json()["version"] == out["version"]
    assert _publish(client, "ident", man, blob).json()["version"] == first.json()["version"]
