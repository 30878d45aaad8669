"""``POST /v1/subgoal`` on 3-D grids, against a real ``hide serve`` on loopback: contract, strictness, bounds."""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest

from hide.agents.bodies.reacher3 import GRID_SHAPE, JOINT_LOW
from hide.agents.reacher3d.cspace import joint_frame, occupancy_grid
from hide.agents.reacher3d.tasks import VALIDATION_FILE, load_tasks
from hide.reacher3d_layers import baseline_layers, publish
from hide.registry import Registry
from hide.server.testing import ServerProcess, make_tiny_registry


def voxel_rows(occ: np.ndarray) -> list[list[str]]:
    return [["".join("." if v > 0.5 else "#" for v in row) for row in plane] for plane in occ]


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("srv3d") / "registry"
    make_tiny_registry(root)
    reg = Registry(root)
    for (kind, name), layer in baseline_layers().items():
        publish(reg, kind, name, layer)
    log = tmp_path_factory.mktemp("srv3dlog") / "server.log"
    with ServerProcess(root, log=log) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        yield c


TASK = load_tasks(VALIDATION_FILE)[1]
OCC = occupancy_grid(TASK.obstacles)


def body(**over):
    out = {"planner": "shortest-path-3d", "grid": voxel_rows(OCC), "origin": list(JOINT_LOW),
           "pose": list(TASK.start), "goal": list(TASK.target)}
    out.update(over)
    return out


@pytest.mark.parametrize("planner", ["shortest-path-3d", "reacher3d-init", "direct-3d"])
def test_subgoal_on_a_3d_grid_is_the_in_process_planners(client: httpx.Client, planner: str) -> None:
    resp = client.post("/v1/subgoal", json=body(planner=planner, return_value_map=True))
    assert resp.status_code == 200, resp.text
    out = resp.json()
    layer = baseline_layers()[("planner", planner)]
    res = layer.plan(OCC, joint_frame(), np.array(TASK.start), np.array(TASK.target))
    np.testing.assert_allclose(out["absolute"], res.absolute, atol=1e-9)
    np.testing.assert_allclose(out["subgoal"], res.absolute - np.array(TASK.start), atol=1e-9)
    assert out["frame"] == "relative" and out["units"] == "rad" and len(out["pixel"]) == 3
    assert np.array(out["value_map"]).shape == GRID_SHAPE
    assert np.array(out["covariance"]).shape == (3, 3)
    assert out["model"]["ref"].startswith(f"planner/{planner}@")


@pytest.mark.parametrize("over, status, code, field", [
    ({"origin": None}, 422, "missing_field", "origin"),
    ({"grid": [["..", ".."], ["...", ".."]]}, 422, "invalid_grid", "grid[1][0]"),
    ({"grid": [["..", ".."], [".."]]}, 422, "invalid_grid", "grid[1]"),
    ({"grid": [["..", ".x"]]}, 422, "invalid_grid", "grid[0][1]"),
    ({"grid": [["##", "##"]]}, 422, "invalid_grid", "grid"),
    ({"grid": [["." * 40] * 40] * 40}, 422, "grid_too_large", "grid"),
    ({"pose": [0.0, 0.0]}, 422, "invalid_value", "pose"),
    ({"pose": [9.0, 0.0, 0.0]}, 422, "outside_grid", "pose"),
    ({"cell_sizes": [0.1, 0.1, 0.1]}, 422, "cell_size_mismatch", "cell_sizes"),
    ({"planner": "ball"}, 422, "rank_mismatch", "grid"),
    ({"pose": [0.0, float("nan"), 0.0]}, 422, None, None),
])
def test_bad_3d_requests_get_a_clear_4xx(client: httpx.Client, over, status, code, field) -> None:
    payload = {k: v for k, v in body(**over).items() if v is not None}
    # json.dumps writes NaN as the bare token NaN (not JSON): the server must refuse it with a 422, not crash
    resp = client.post("/v1/subgoal", content=json.dumps(payload), headers={"content-type": "application/json"})
    assert resp.status_code == status, resp.text
    err = resp.json()["error"]
    if code:
        assert err["code"] == code and err["field"] == field, err
    assert err["message"]


def test_a_pose_in_an_occupied_voxel_and_a_3d_planner_on_a_maze_are_refused(client: httpx.Client) -> None:
    occupied = joint_frame().voxel_center(np.argwhere(OCC < 0.5)[0])
    resp = client.post("/v1/subgoal", json=body(goal=occupied.tolist()))
    assert resp.status_code == 422 and resp.json()["error"]["code"] == "inside_wall"
    maze = {"planner": "shortest-path-3d", "grid": ["#####", "#S..#", "#####"], "cell_size": 4.0,
            "pose": [-4.0, 0.0], "goal": [4.0, 0.0]}
    resp = client.post("/v1/subgoal", json=maze)
    assert resp.status_code == 422 and resp.json()["error"]["code"] == "rank_mismatch"
    resp = client.post("/v1/subgoal", json={**maze, "planner": "ball", "origin": [0.0, 0.0, 0.0]})
    assert resp.status_code == 422 and resp.json()["error"]["field"] == "origin"


def test_2d_contract_is_unchanged(client: httpx.Client) -> None:
    maze = {"planner": "ball", "grid": ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"],
            "cell_size": 4.0, "pose": [-6.0, 6.0], "goal": [2.0, 6.0]}
    resp = client.post("/v1/subgoal", json=maze)
    assert resp.status_code == 200, resp.text
    assert set(resp.json()) >= {"subgoal", "frame", "absolute", "model", "pixel"}
    assert "units" not in resp.json()
    resp = client.post("/v1/subgoal", json={**maze, "pose": [-6.0, 6.0, 0.0]})
    assert resp.status_code == 422 and resp.json()["error"]["field"] == "pose"
