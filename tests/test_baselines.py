"""Baselines as layers: classical planners, untrained planners, the pusher; evaluation sets and intervals."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from hide.agents.eval_sets import EVAL_SETS, FIXED_EPISODES, VALIDATION_SEED, expand_sets, get_set, line_of_sight_share
from hide.agents.grid import GridFrame, occupancy
from hide.agents.maze import Layout
from hide.planners.classical import (
    ClassicalConfig,
    ClassicalPlanner,
    _segment_free,
    _segment_free_numpy,
    geodesic_distance,
    rrt_path,
)
from hide.registry import Registry
from hide.stats import wilson_interval

MODELS = Path(__file__).resolve().parent.parent / "models"
U_MAZE = Layout(("#####", "#S..#", "###.#", "#G..#", "#####"), "u")


def _plan(planner: ClassicalPlanner, layout: Layout, ppc: int = 4) -> tuple[np.ndarray, object, GridFrame]:
    grid, frame = occupancy(layout, ppc), GridFrame.for_layout(layout, 4.0, ppc)
    start, goal = np.array(layout.cell_center(*layout.start, 4.0)), np.array(layout.cell_center(*layout.goal, 4.0))
    return grid, planner.plan(grid, frame, start, goal), frame


def test_geodesic_distance_goes_round_walls_without_cutting_corners() -> None:
    free = occupancy(U_MAZE, 1) > 0.5
    dist = geodesic_distance(free, (3, 1))
    assert dist[3, 1] == 0 and dist[1, 1] == pytest.approx(6.0)  # 2 east, 2 south, 2 west: no diagonal past a wall
    assert np.isinf(dist[0, 0])  # walls are unreachable


@pytest.mark.parametrize("method", ["shortest_path", "rrt"])
def test_subgoal_is_on_the_way_and_in_sight(method: str) -> None:
    planner = ClassicalPlanner(ClassicalConfig(method=method))
    grid, result, frame = _plan(planner, U_MAZE)
    # the goal (south-west) is behind the wall from the start (north-west): the subgoal must lead east first
    assert result.absolute[0] > frame.pixel_center(frame.pixel_index(np.array(U_MAZE.cell_center(1, 1, 4.0))))[0]
    assert grid[result.pixel] == 1.0 and result.mask[result.pixel]


def test_rrt_is_deterministic_and_its_path_is_collision_free() -> None:
    free = occupancy(U_MAZE, 4) > 0.5
    start, goal = np.array([6.5, 6.5]), np.array([14.5, 6.5])
    paths = [rrt_path(free, start, goal, np.random.default_rng(3), 4000, 2.0, 0.1, 0.45) for _ in range(2)]
    assert paths[0] is not None and len(paths[0]) > 2
    assert all(np.array_equal(a, b) for a, b in zip(paths[0], paths[1], strict=True))
    assert all(_segment_free(free, a, b) for a, b in zip(paths[0][:-1], paths[0][1:], strict=False))
    planner = ClassicalPlanner(ClassicalConfig(method="rrt", seed=1))
    assert _plan(planner, U_MAZE)[1].pixel == _plan(planner, U_MAZE)[1].pixel


def test_the_compiled_collision_check_equals_the_numpy_reference() -> None:
    """The RRT's compiled segment test gives exactly NumPy's answer: RRT paths, and so every RRT row, are
    unchanged by it (random grids, segments of every length, pixel-centre endpoints, several clearances)."""
    rng = np.random.default_rng(0)
    for k in range(3000):
        h, w = (int(v) for v in rng.integers(4, 40, size=2))
        free = rng.random((h, w)) < rng.uniform(0.5, 1.0)
        a = rng.random(2) * [h, w]
        b = a + rng.normal(0.0, float(rng.choice([0.0, 0.3, 3.0, 10.0])), 2)
        if k % 7 == 0:  # on pixel centres, where a floor sits exactly on a boundary
            a, b = np.floor(a) + 0.5, np.floor(b) + 0.5
        clearance = float(rng.choice([0.0, 0.45, 1.0, float(rng.random())]))
        assert _segment_free(free, a, b, clearance) == _segment_free_numpy(free, a, b, clearance), (k, a, b)


def test_direct_planner_cuts_the_goal_to_its_radius() -> None:
    planner = ClassicalPlanner(ClassicalConfig(method="direct", radius_px=2.0))
    _, result, _ = _plan(planner, U_MAZE)
    assert np.linalg.norm(result.relative) <= 2.0 * 1.0 + 0.75  # radius (m) plus half a pixel diagonal


def test_rrt_s_margin_keeps_subgoals_off_walls() -> None:
    room = Layout(("#########", "#S......#", "#.......#", "#......G#", "#########"), "room")
    plain, safe = (ClassicalPlanner(ClassicalConfig(method="rrt", margin=m)) for m in (0.0, 1.0))
    grid = occupancy(room, 4)
    from scipy.ndimage import distance_transform_edt

    to_wall = distance_transform_edt(grid > 0.5)
    for planner, least in ((plain, 1.0), (safe, 2.0)):
        assert to_wall[_plan(planner, room)[1].pixel] >= least


def test_config_rejects_bad_values_and_unknown_keys() -> None:
    with pytest.raises(ValueError, match="method"):
        ClassicalConfig(method="dijkstra")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="radius_px"):
        ClassicalConfig(radius_px=float("nan"))
    with pytest.raises(ValueError, match="unknown"):
        ClassicalConfig.from_dict({"method": "rrt", "depth": 3})


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(495, 500)
    assert lo == pytest.approx(0.9768, abs=1e-4) and hi == pytest.approx(0.9957, abs=1e-4)
    assert wilson_interval(0, 100)[0] == pytest.approx(0.0, abs=1e-12) and wilson_interval(100, 100)[1] == 1.0
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_every_set_has_a_validation_twin_that_differs() -> None:
    for name, eval_set in EVAL_SETS.items():
        test, validation = eval_set.layouts("test"), eval_set.layouts("validation")
        assert test and validation, name
        if eval_set.fixed:
            assert eval_set.episodes("test") == FIXED_EPISODES and eval_set.seed("validation") == VALIDATION_SEED
        else:
            shared = {x.rows for x in test} & {x.rows for x in validation}
            # Small mazes repeat by chance (identical walls, start and goal): simple/random (10 % walls in a
            # 4x4 interior) shares 21 of its 200 validation layouts with its test set, the others fewer.
            assert len(shared) <= 0.15 * len(validation), name
            assert eval_set.episodes("test") == len(test) >= 200
    assert expand_sets("complex,random-8x8")[-1] == "random-8x8" and len(expand_sets("harder")) == 3
    with pytest.raises(ValueError, match="unknown evaluation set"):
        expand_sets("complex/upside-down")


def test_harder_sets_need_more_planning_than_the_bundled_random_set() -> None:
    bundled = line_of_sight_share(get_set("complex/random").layouts()[:100])
    for name in ("random-8x8", "random-10x10", "dense-6x6"):
        assert line_of_sight_share(get_set(name).layouts()[:100]) < bundled / 2, name


@pytest.mark.parametrize("planner", ["shortest-path", "rrt", "rrt-s", "direct", "ball-init@2"])
def test_baseline_planners_compose_with_the_ball_and_reach_the_goal(planner: str) -> None:
    from hide.comparison import build_member, evaluate_member

    registry = Registry(MODELS)
    registry.verify(f"planner/{planner}")
    agent, resolved = build_member(registry, f"planner/{planner}+controller/ball")
    assert resolved[0]["ref"].startswith("planner/")
    result = evaluate_member(agent, "complex/training", "validation", episodes=2)
    if planner != "direct":  # straight at the goal runs into the complex maze's walls
        assert result["successes"] == 2, result


def test_pusher_is_a_controller_layer_in_the_registry() -> None:
    registry = Registry(MODELS)
    pusher = registry.load_layer("controller/arm-pusher")
    observation = np.zeros(40, np.float32)
    observation[33:35] = [0.05, 0.0]  # cube 5 cm east of the end effector (cube_rel_pos = cube - eef)
    action = pusher.act(observation, np.array([0.1, 0.0], np.float32))
    assert action.shape == (3,) and np.all(np.abs(action) <= 1.0)
    assert registry.load("controller/arm-pusher").manifest["interface"]["body"] == "arm"


def test_weightless_layer_seals_its_config(tmp_path: Path) -> None:
    import shutil

    from hide.artifact import ArtifactError

    shutil.copytree(MODELS / "planner" / "rrt-s", tmp_path / "planner" / "rrt-s")
    registry = Registry(tmp_path)
    registry.load_layer("planner/rrt-s")
    manifest_path = tmp_path / "planner" / "rrt-s" / "1" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["config"]["margin"] = 0.0  # pretend to be plain RRT
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ArtifactError, match="sealed"):
        registry.load_layer("planner/rrt-s")


def test_report_compares_rows_from_the_registry(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hide.cli import app

    out = tmp_path / "cmp"
    result = CliRunner().invoke(app, [
        "report", "--out", str(out), "--sets", "complex/training,dense-6x6", "--split", "validation",
        "--episodes", "3", "--registry", str(MODELS),
        "--row", "shortest path=planner/shortest-path+controller/ball",
        "--row", "untrained=planner/ball-init@1+controller/ball,planner/ball-init@2+controller/ball"])
    assert result.exit_code == 0, result.output
    record = json.loads(out.with_suffix(".json").read_text())
    assert [r["label"] for r in record["rows"]] == ["shortest path", "untrained"]
    cell = record["rows"][1]["summary"]["dense-6x6"]
    assert cell["seeds"] == 2 and cell["episodes"] == 6 and 0 <= cell["ci95"][0] <= cell["success_mean"]
    assert "| untrained |" in out.with_suffix(".md").read_text()
    bad = CliRunner().invoke(app, ["report", "--out", str(out), "--row", "nolabel"])
    assert bad.exit_code == 2 and "LABEL=SPEC" in bad.output
    gone = CliRunner().invoke(app, ["report", "--out", str(out), "--row", "sp=planner/shortest-path+controller/ball",
                                    "--reuse", str(tmp_path / "nothing.json"), "--registry", str(MODELS)])
    assert gone.exit_code == 2 and "no such record" in gone.output


def test_a_killed_comparison_resumes_from_its_checkpoint(tmp_path: Path) -> None:
    from hide.comparison import evaluate_rows, parse_row

    registry, checkpoint = Registry(MODELS), tmp_path / "cmp.partial.json"
    rows = [parse_row("sp=planner/shortest-path+controller/ball")]
    first = evaluate_rows(registry, rows, ["complex/training"], "validation", 2, checkpoint=checkpoint)
    assert first["rows"][0]["summary"]["complex/training"]["episodes"] == 2
    saved = json.loads(checkpoint.read_text())
    saved["done"]["planner/shortest-path+controller/ball | complex/training"]["result"]["successes"] = 1
    checkpoint.write_text(json.dumps(saved))  # a result taken from the checkpoint, not evaluated again
    again = evaluate_rows(registry, rows, ["complex/training"], "validation", 2, checkpoint=checkpoint)
    assert again["rows"][0]["summary"]["complex/training"]["successes"] == 1
    other = evaluate_rows(registry, rows, ["complex/training"], "validation", 3, checkpoint=checkpoint)
    assert other["rows"][0]["summary"]["complex/training"]["episodes"] == 3  # other episodes: not reused
    # every result says which code measured it; a record resumed from another commit's results says so
    cell = first["rows"][0]["members"][0]["results"]["complex/training"]
    assert cell["code"] == first["code"] and first["codes"] == [first["code"]]
    saved = json.loads(checkpoint.read_text())
    key = "planner/shortest-path+controller/ball | complex/training"
    saved["done"][key]["result"]["code"] = {"git_commit": "0" * 40}
    checkpoint.write_text(json.dumps(saved))
    lines: list[str] = []
    mixed = evaluate_rows(registry, rows, ["complex/training"], "validation", 3, checkpoint=checkpoint,
                          progress=lines.append)
    assert {"git_commit": "0" * 40} in mixed["codes"] and any("resumed: measured with code" in x for x in lines)


def test_a_report_reuses_cells_of_earlier_records_only_where_they_measured_the_same(tmp_path: Path) -> None:
    from hide.comparison import evaluate_rows, parse_row

    registry = Registry(MODELS)
    key_spec = "planner/shortest-path+controller/ball"
    rows = [parse_row(f"sp={key_spec}")]
    record = evaluate_rows(registry, rows, ["complex/training"], "validation", 2)
    record["rows"][0]["members"][0]["results"]["complex/training"]["successes"] = 1  # marks a reused cell
    earlier = tmp_path / "earlier.json"
    earlier.write_text(json.dumps(record))
    lines: list[str] = []
    again = evaluate_rows(registry, rows, ["complex/training"], "validation", 2, reuse=[earlier],
                          progress=lines.append)
    cell = again["rows"][0]["members"][0]["results"]["complex/training"]
    assert cell["successes"] == 1 and cell["reused_from"] == str(earlier) and any("reused from" in x for x in lines)
    # the same bytes written another way (controller/ball@1 and @2 are one file) are the same measurement
    same = evaluate_rows(registry, [parse_row("sp=planner/shortest-path@1+controller/ball@1")], ["complex/training"],
                         "validation", 2, reuse=[earlier])
    assert same["rows"][0]["members"][0]["results"]["complex/training"]["successes"] == 1
    adapted = evaluate_rows(registry, [parse_row(f"sp={key_spec}?clearance=0.5")], ["complex/training"],
                            "validation", 2, reuse=[earlier])
    assert "reused_from" not in adapted["rows"][0]["members"][0]["results"]["complex/training"]
    # other episodes, or other layers under the same spec (a new version, a changed file): evaluated again
    other = evaluate_rows(registry, rows, ["complex/training"], "validation", 3, reuse=[earlier])
    assert "reused_from" not in other["rows"][0]["members"][0]["results"]["complex/training"]
    # a killed report's checkpoint is a record too
    checkpoint = tmp_path / "killed.partial.json"
    evaluate_rows(registry, rows, ["complex/training"], "validation", 2, checkpoint=checkpoint)
    saved = json.loads(checkpoint.read_text())
    saved["done"][f"{key_spec} | complex/training"]["result"]["successes"] = 0
    checkpoint.write_text(json.dumps(saved))
    resumed = evaluate_rows(registry, rows, ["complex/training"], "validation", 2, reuse=[checkpoint])
    assert resumed["rows"][0]["members"][0]["results"]["complex/training"]["successes"] == 0
    record["rows"][0]["members"][0]["resolved"][0]["sha256"] = "0" * 64
    earlier.write_text(json.dumps(record))
    fresh = evaluate_rows(registry, rows, ["complex/training"], "validation", 2, reuse=[earlier])
    assert "reused_from" not in fresh["rows"][0]["members"][0]["results"]["complex/training"]


@pytest.mark.slow
def test_classical_planners_serve_over_rest_and_the_server_lists_compat(tmp_path: Path) -> None:
    """A real ``hide serve`` on a copy of the bundled registry: ``/v1/subgoal`` with ``planner/shortest-path``
    gives the in-process decision; ``GET /v1/compat`` returns the matrix ``hide compat --json`` prints."""
    import shutil

    import httpx

    from hide.agents.grid import GridFrame
    from hide.server.testing import ServerProcess

    root = tmp_path / "models"
    shutil.copytree(MODELS, root, ignore=shutil.ignore_patterns("arm*", "*arm*"))
    grid = ["######", "#S#G.#", "#.##.#", "#..#.#", "#....#", "######"]
    start, goal = [-6.0, 6.0], [2.0, 6.0]
    with ServerProcess(root) as srv, httpx.Client(base_url=srv.url, timeout=60) as client:
        for name in ("shortest-path", "rrt-s", "direct"):
            resp = client.post("/v1/subgoal", json={"planner": name, "grid": grid, "cell_size": 4.0, "pose": start,
                                                    "goal": goal})
            assert resp.status_code == 200, resp.text
            out = resp.json()
            assert out["model"]["ref"] == f"planner/{name}@1"
            layout = Layout(tuple(grid))
            local = Registry(root).load_layer(f"planner/{name}").plan(
                occupancy(layout, 4), GridFrame.for_layout(layout, 4.0, 4), np.array(start), np.array(goal))
            np.testing.assert_allclose(out["absolute"], local.absolute, atol=1e-9)
        # a matrix that outlives the request budget (503) goes on computing and is served from the cache once done
        deadline = time.monotonic() + 120
        while (matrix := client.get("/v1/compat")).status_code == 503 and time.monotonic() < deadline:
            assert matrix.json()["error"]["code"] in ("time_budget_exceeded", "compat_in_progress"), matrix.text
            time.sleep(float(matrix.headers.get("Retry-After", 2)))
        assert matrix.status_code == 200, matrix.text
        pairs = json.dumps(matrix.json())
        assert "planner/shortest-path" in pairs and "controller/ball" in pairs


def test_publish_baselines_skips_layers_published_before_a_config_field_was_added(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A field added to ``PlannerConfig`` since (at its default) is not a new config: nothing is republished."""
    import importlib.util
    import shutil

    from hide.planners.planner import PlannerConfig

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("publish_baselines", root / "scripts" / "publish_baselines.py")
    assert spec is not None and spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    registry = tmp_path / "registry"
    for ref in script.INIT_FROM.values():  # the configs the initialised planners copy
        name, version = ref.split("/")[1].split("@")
        shutil.copytree(MODELS / "planner" / name / version, registry / "planner" / name / version)
    real = PlannerConfig.to_dict
    newer = ("reach_map", "reach_hidden", "reach_samples", "reach_q_init", "learned")
    with monkeypatch.context() as m:  # first publish: as the code was before those fields existed
        m.setattr(PlannerConfig, "to_dict", lambda self: {k: v for k, v in real(self).items() if k not in newer})
        script.main(["--registry", str(registry)])
    first = capsys.readouterr().out
    assert first.count("published ") == 11, first
    script.main(["--registry", str(registry)])
    second = capsys.readouterr().out
    assert "published " not in second.replace("already published", ""), second
    assert Registry(registry).versions("planner", "ball-init") == [1, 2, 3]
