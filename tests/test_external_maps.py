"""Maps from outside: every Gymnasium-Robotics map (incl. the *_DIVERSE_G/_GR ones), ROS map_server maps
(YAML + a real PGM file in tests/data/ros) and OccupancyGrid JSON, as planner grids and as eval layouts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hide.agents.external_maps import (
    OccupancyMap,
    map_layout,
    occupancy_grid_from_dict,
    planner_grid,
    read_pgm,
    read_ros_map,
    ros_occupancy,
)
from hide.agents.layouts import read_layouts
from hide.agents.maze import MazeError, from_maze_map, maze_map_layouts

DATA = Path(__file__).resolve().parent / "data"
REPO = Path(__file__).resolve().parents[1]
MAPS = json.loads((DATA / "gymnasium_robotics_maps.json").read_text())["maps"]


# --- Gymnasium-Robotics ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(MAPS))
def test_every_gymnasium_robotics_map_loads(name: str) -> None:
    maze_map = MAPS[name]
    layouts = maze_map_layouts(maze_map, name)
    flat = [c for row in maze_map for c in row]
    goals = flat.count("g") or flat.count("c") or 1
    assert len(layouts) == goals  # one layout per goal candidate: nothing is dropped
    walls = {tuple(r.replace("S", ".").replace("G", ".") for r in lay.rows) for lay in layouts}
    assert walls == {tuple("".join("#" if c == 1 else "." for c in row) for row in maze_map)}
    goal_cells = {lay.goal for lay in layouts}
    assert len(goal_cells) == len(layouts)
    expected_goals = {(i, j) for i, row in enumerate(maze_map) for j, c in enumerate(row) if c in ("g", "c")}
    if expected_goals:
        assert goal_cells == expected_goals
    if "r" in flat:
        assert {lay.start for lay in layouts} == {next((i, j) for i, row in enumerate(maze_map)
                                                        for j, c in enumerate(row) if c == "r")}
    for lay in layouts:
        assert lay.start != lay.goal and lay.path_length() is not None
        if "c" in flat:  # reset cells come from the c cells too
            assert maze_map[lay.start[0]][lay.start[1]] == "c"
    assert from_maze_map(maze_map, name).rows == layouts[0].rows


def test_diverse_maps_through_read_layouts(tmp_path: Path) -> None:
    path = tmp_path / "diverse.json"
    path.write_text(json.dumps({"maze_maps": [MAPS["MEDIUM_MAZE_DIVERSE_G"], MAPS["LARGE_MAZE_DIVERSE_GR"]]}))
    layouts = read_layouts(path)
    assert len(layouts) == 3 + 8
    assert [lay.name for lay in layouts[:3]] == ["diverse[0][0]", "diverse[0][1]", "diverse[0][2]"]
    with pytest.raises(MazeError, match="no reset cell apart from its goal"):
        maze_map_layouts([[1, 1, 1, 1], [1, "c", 0, 1], [1, 1, 1, 1]])


# --- ROS map_server ------------------------------------------------------------------------------
def test_pgm_reader_binary_ascii_and_errors() -> None:
    pixels, maxval = read_pgm((DATA / "ros" / "room.pgm").read_bytes())
    assert pixels.shape == (80, 100) and maxval == 255 and pixels[0, 0] == 0 and pixels[40, 20] == 254
    ascii_pgm = b"P2\n# c\n3 2\n15\n0 15 7\n1 2 3\n"
    assert read_pgm(ascii_pgm)[0].tolist() == [[0, 15, 7], [1, 2, 3]]
    wide = b"P5 2 1 1000\n" + np.array([999, 3], ">u2").tobytes()
    assert read_pgm(wide)[0].tolist() == [[999, 3]]
    for bad, needle in [(b"P6 1 1 255\n\x00\x00\x00", "not a PGM"), (b"P5 4 4 255\n\x00", "truncated: 1 of 16"),
                        (b"P5 4", "truncated PGM header"), (b"P2 2 1 9\n1 12", "above maxval")]:
        with pytest.raises(MazeError, match=needle):
            read_pgm(bad)


def test_ros_map_trinary_as_map_server_reads_it() -> None:
    occ = read_ros_map(DATA / "ros" / "room.yaml")
    assert occ.resolution == 0.05 and occ.origin == (-1.0, 2.0) and occ.shape == (80, 100)
    assert occ.values[0, 0] == 100 and occ.values[40, 20] == 0   # black wall, white floor
    assert occ.values[70, 92] == -1                               # 205 grey: unknown
    assert occ.values[10, 10] == -1                               # p = 0.61: between the thresholds
    assert occ.centre == (1.5, 4.0)


def test_ros_map_scale_mode_and_negate() -> None:
    occ = read_ros_map(DATA / "ros" / "room_scale.yaml")
    assert occ.values[10, 10] == round(99 * (155 / 255 - 0.196) / (0.65 - 0.196))  # 90
    assert occ.values[0, 0] == 100 and occ.values[40, 20] == 0 and occ.values[70, 92] == 0  # 205: p=0.196..
    px = np.array([[0, 255, 128]], np.uint16)
    assert ros_occupancy(px, 255, negate=True).tolist() == [[0, 100, -1]]
    assert ros_occupancy(np.array([[0, 100, 101, 255]]), 255, mode="raw").tolist() == [[0, 100, -1, -1]]


def test_ros_yaml_errors(tmp_path: Path) -> None:
    (tmp_path / "room.pgm").write_bytes((DATA / "ros" / "room.pgm").read_bytes())
    for text, needle in [("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n", "rotated map origin"),
                         ("image: room.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution must be > 0"),
                         ("image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "not found"),
                         ("image: room.pgm\nresolution: 0.05\n", "needs 'image', 'resolution' and 'origin'"),
                         ("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: fuzzy\n", "unknown mode"),
                         ("image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: 0.9\n",
                          "free_thresh < occupied_thresh"),
                         ("image: [\n", "invalid YAML")]:
        (tmp_path / "m.yaml").write_text(text)
        with pytest.raises(MazeError, match=needle):
            read_ros_map(tmp_path / "m.yaml")


# --- OccupancyGrid JSON ----------------------------------------------------------------------------
def _grid_msg() -> dict:
    data = [0] * 12
    data[0] = 100   # the south-west cell (OccupancyGrid rows run south to north)
    data[11] = -1   # the north-east cell
    return {"header": {"frame_id": "map"}, "info": {"resolution": 0.5, "width": 4, "height": 3,
            "origin": {"position": {"x": 1.0, "y": -2.0, "z": 0.0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}},
            "data": data}


def test_occupancy_grid_rows_are_flipped_north_first() -> None:
    occ = occupancy_grid_from_dict(_grid_msg())
    assert occ.values.tolist() == [[0, 0, 0, -1], [0, 0, 0, 0], [100, 0, 0, 0]]
    assert occ.origin == (1.0, -2.0) and occ.resolution == 0.5
    flat = occupancy_grid_from_dict({"resolution": 0.5, "width": 4, "height": 3, "origin": [1, -2, 0],
                                     "data": _grid_msg()["data"]})
    assert np.array_equal(flat.values, occ.values)
    assert occ.obstacles().sum() == 2 and occ.obstacles(unknown="free").sum() == 1
    assert occ.obstacles(occupied_at=101).sum() == 1  # only the unknown cell


@pytest.mark.parametrize(("change", "needle"), [
    (lambda m: m.update(data=m["data"][:-1]), "width\\*height = 12"),
    (lambda m: m["data"].__setitem__(3, 101), "integers in -1..100, got 101"),
    (lambda m: m["data"].__setitem__(3, True), "got True"),
    (lambda m: m["info"].update(width="x"), "whole numbers"),
    (lambda m: m["info"]["origin"]["orientation"].update(z=0.7071, w=0.7071), "rotated map origin"),
    (lambda m: m.pop("data"), "needs 'data'"),
])
def test_occupancy_grid_errors(change, needle: str) -> None:
    msg = _grid_msg()
    change(msg)
    with pytest.raises(MazeError, match=needle):
        occupancy_grid_from_dict(msg)


# --- as planner input and as layouts ---------------------------------------------------------------
def test_planner_grid_of_a_ros_map() -> None:
    occ = read_ros_map(DATA / "ros" / "room.yaml")
    pg = planner_grid(occ, 0.5)  # 10 map pixels per planner pixel
    assert pg.occupancy.shape == (8, 10) and pg.occupancy.dtype == np.float32
    assert pg.frame.metres_per_pixel == 0.5 and pg.frame.height == 8 and pg.frame.width == 10
    assert pg.occupancy[0].sum() == 0 and pg.occupancy[:, 0].sum() == 0  # outer walls
    assert pg.occupancy[0:6, 4:6].sum() == 0 and pg.occupancy[6, 4] == 1.0  # the wall from the north ends at 3 m
    assert pg.occupancy[7, 9] == 0.0 and pg.occupancy[6, 9] == 0.0  # unknown patch: a wall by default
    assert pg.occupancy[1, 1] == 0.0  # the grey pixel (unknown in trinary) blocks its planner pixel
    assert planner_grid(occ, 0.5, unknown="free").occupancy[6, 8] == 1.0
    # map frame ↔ grid world: the grid is centred on the map's centre
    assert pg.centre == occ.centre
    centre_px = pg.frame.world_to_pixel(pg.to_grid(occ.centre))
    assert np.allclose(centre_px, (4.0, 5.0))
    assert np.allclose(pg.to_map(pg.to_grid((0.3, 3.1))), (0.3, 3.1))
    with pytest.raises(MazeError, match="not a whole number"):
        planner_grid(occ, 0.07)
    # an explicit change of scale: 0.25 map metres per pixel for a planner trained at 1 m per pixel
    scaled = planner_grid(occ, 1.0, map_metres_per_pixel=0.25)
    assert scaled.occupancy.shape == (16, 20) and scaled.frame.metres_per_pixel == 1.0 and scaled.scale == 4.0
    assert np.allclose(scaled.frame.world_to_pixel(scaled.to_grid((-1.0, 6.0))), (0.0, 0.0))  # NW corner
    assert np.allclose(scaled.to_map(scaled.to_grid((0.3, 3.1))), (0.3, 3.1))
    with pytest.raises(MazeError, match="at most 4 per side"):
        planner_grid(occ, 0.5, max_side=4)


def test_planner_grid_pads_a_ragged_edge_with_walls() -> None:
    occ = OccupancyMap(np.zeros((5, 5), np.int8), 1.0, (0.0, 0.0))
    pg = planner_grid(occ, 2.0)
    assert pg.occupancy.tolist() == [[1, 1, 0], [1, 1, 0], [0, 0, 0]]
    assert pg.centre == (3.0, 2.0)  # 6 m x 6 m of grid whose north-west corner is the map's (0, 5)


def test_map_layout_for_eval() -> None:
    occ = read_ros_map(DATA / "ros" / "room.yaml")
    layout = map_layout(occ, 0.5)
    assert layout.shape == (10, 12)  # 8 x 10 cells of 0.5 m plus a ring of walls
    assert layout.path_length() is not None and layout.path_length() >= 10  # around the wall
    chosen = map_layout(occ, 0.5, start=(-0.25, 4.75), goal=(3.3, 5.5))
    assert chosen.start == (3, 2) and chosen.goal == (2, 9)
    with pytest.raises(MazeError, match=r"start \[1.5, 5.5\] is not on a free cell"):
        map_layout(occ, 0.5, start=(1.5, 5.5), goal=(3.3, 5.5))
    with pytest.raises(MazeError, match="at most 8 per side"):
        map_layout(occ, 0.5, max_side=8)


@pytest.mark.slow
def test_hide_eval_on_ros_and_occupancy_grid_maps(tmp_path: Path) -> None:
    grid = {"info": {"resolution": 0.25, "width": 24, "height": 16, "origin": {"position": {"x": 0, "y": 0}}},
            "data": ([100] * 24 + ([100] + [0] * 22 + [100]) * 14 + [100] * 24)}
    (tmp_path / "grid.json").write_text(json.dumps(grid))
    assert read_layouts(tmp_path / "grid.json")[0].shape == (6, 8)
    for maps in (DATA / "ros" / "room.yaml", tmp_path / "grid.json"):
        out = tmp_path / f"{maps.stem}.json"
        proc = subprocess.run([sys.executable, "-m", "hide.cli", "eval", "--planner", "ball",
                               "--controller", "ball", "--mazes", str(maps), "--episodes", "1", "--max-steps", "5",
                               "--json", str(out), "--registry", str(REPO / "models"), "--map-cell", "0.5"],
                              capture_output=True, text=True, timeout=120, cwd=REPO)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        record = json.loads(out.read_text())
        assert record["layouts"] == 1 and record["episodes"] == 1 and record["mazes"] == str(maps)
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: nope.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    proc = subprocess.run([sys.executable, "-m", "hide.cli", "eval", "--planner", "ball", "--controller",
                           "ball", "--mazes", str(bad), "--registry", str(REPO / "models")],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 1 and "nope.pgm not found" in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr


# --- fuzz: past the header checks, every input is a MazeError or a well-formed map ---------------------
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=150, deadline=None)
@given(magic=st.sampled_from([b"P5", b"P2"]), width=st.integers(0, 6), height=st.integers(0, 6),
       maxval=st.sampled_from([0, 1, 255, 256, 65535, 70000]), payload=st.binary(max_size=80),
       comment=st.booleans())
def test_fuzz_pgm(magic: bytes, width: int, height: int, maxval: int, payload: bytes, comment: bool) -> None:
    header = magic + (b"\n# x\n" if comment else b" ") + f"{width} {height}\n{maxval}\n".encode()
    try:
        pixels, got_max = read_pgm(header + payload)
    except MazeError:
        return
    assert pixels.shape == (height, width) and got_max == maxval and int(pixels.max(initial=0)) <= 65535
    values = ros_occupancy(pixels, got_max)
    assert set(np.unique(values).tolist()) <= {-1, 0, 100}


@settings(max_examples=150, deadline=None)
@given(width=st.integers(-1, 5), height=st.integers(-1, 5), resolution=st.sampled_from([0.5, 0.0, -1.0, "x", None]),
       data=st.lists(st.one_of(st.integers(-3, 103), st.booleans(), st.floats(), st.text(max_size=2)), max_size=30),
       origin=st.sampled_from([[0, 0, 0], {"position": {"x": 1.0, "y": 2.0}}, [0], "o", [0, 0, 1.0]]))
def test_fuzz_occupancy_grid(width, height, resolution, data, origin) -> None:
    msg = {"info": {"width": width, "height": height, "resolution": resolution, "origin": origin}, "data": data}
    try:
        occ = occupancy_grid_from_dict(msg)
    except MazeError:
        return
    assert occ.shape == (height, width) and occ.values.dtype == np.int8
    pg = planner_grid(occ, occ.resolution)
    assert pg.occupancy.shape == occ.shape
