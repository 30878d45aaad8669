"""The .maze format, maze_map conversion and the paper's bundled suites."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hide.agents import layouts as L
from hide.agents.maze import Layout, MazeError, from_maze_map, load_maze_file, parse_maze_text, write_maze_file

CELL = 4.0

# Gymnasium-Robotics maps (gymnasium_robotics/envs/maze/maps.py), rows north first.
U_MAZE = [[1, 1, 1, 1, 1],
          [1, 0, 0, 0, 1],
          [1, 1, 1, 0, 1],
          [1, 0, 0, 0, 1],
          [1, 1, 1, 1, 1]]
MEDIUM_MAZE = [[1, 1, 1, 1, 1, 1, 1, 1],
               [1, 0, 0, 1, 1, 0, 0, 1],
               [1, 0, 0, 1, 0, 0, 0, 1],
               [1, 1, 0, 0, 0, 1, 1, 1],
               [1, 0, 0, 1, 0, 0, 0, 1],
               [1, 0, 1, 0, 0, 1, 0, 1],
               [1, 0, 0, 0, 1, 0, 0, 1],
               [1, 1, 1, 1, 1, 1, 1, 1]]


def world(layout: Layout, cell: tuple[int, int]) -> tuple[float, float]:
    return layout.cell_center(*cell, CELL)


# --- parser ---------------------------------------------------------------------------------------
def test_parse_several_layouts_with_comments_and_names():
    text = "; header\n; name: first\n#####\n#S.G#\n#####\n\n\n#####\n#G.S#\n#####\n"
    a, b = parse_maze_text(text, source="two.maze")
    assert a.name == "first" and b.name == "two[1]"
    assert a.start == (1, 1) and a.goal == (1, 3) and b.start == (1, 3)
    assert a.path_length() == 2


def test_write_read_roundtrip_keeps_names(tmp_path):
    layouts = list(L.SUITES["complex"].values())
    path = tmp_path / "c.maze"
    write_maze_file(path, layouts, header="two\nlines", names=True)
    back = load_maze_file(path)
    assert back == layouts
    assert path.read_text().startswith("; two\n; lines\n")
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind


@pytest.mark.parametrize(("text", "line", "column", "needle"), [
    ("#####\n#S..#\n#..#\n#..G#\n#####", 3, 5, "ragged row: 4 cells, the first row has 5"),
    ("#####\n#S..#\n#.x.#\n#..G#\n#####", 3, 3, "unknown symbol 'x'"),
    ("#####\n#...#\n#...#\n#..G#\n#####", 1, 1, "no start ('S')"),
    ("#####\n#S.G#\n#...#\n#..G#\n#####", 4, 4, "more than one goal ('G'): 2 found"),
    ("#####\n#S..#\n#####\n#..G#\n#####", 4, 4, "the goal is unreachable from the start"),
])
def test_bad_layouts_name_line_and_column(text, line, column, needle):
    good = "#####\n#S.G#\n#####\n\n"  # layout 0 is fine: the error must point at layout 1
    offset = good.count("\n")
    with pytest.raises(MazeError) as info:
        parse_maze_text(good + text, source="bad.maze")
    err = info.value
    assert (err.layout, err.line, err.column) == (1, line + offset, column)
    assert str(err) == f"bad.maze, layout 1, line {line + offset}, column {column}: {err.message}"
    assert needle in err.message


def test_comment_inside_a_layout_keeps_line_numbers_right():
    with pytest.raises(MazeError, match=r"line 4, column 3: unknown symbol '\?'"):
        parse_maze_text("#####\n#S..#\n; a note\n#.?G#\n#####")


def test_empty_file_and_trailing_space():
    with pytest.raises(MazeError, match="no layout found"):
        parse_maze_text("; only a comment\n\n")
    # trailing whitespace is not part of the layout
    assert parse_maze_text("####  \n#SG#\n####\n")[0].n_cols == 4


# --- maze_map -------------------------------------------------------------------------------------
def test_from_maze_map_u_maze():
    layout = from_maze_map(U_MAZE, name="umaze")
    assert layout.rows == ("#####", "#S..#", "###.#", "#..G#", "#####")
    # no 'r'/'g' given: first free cell (north-west) starts, last free cell goals
    assert world(layout, layout.start) == (-4.0, 4.0)
    assert world(layout, layout.goal) == (4.0, -4.0)
    assert layout.path_length() == 4


def test_from_maze_map_medium_with_reset_and_goal():
    m = [row[:] for row in MEDIUM_MAZE]
    m[6][1], m[1][6] = "r", "g"
    layout = from_maze_map(m)
    assert layout.shape == (8, 8)
    assert layout.start == (6, 1) and layout.goal == (1, 6)
    assert world(layout, layout.start) == (-10.0, -10.0)  # Gymnasium-Robotics' cell_rowcol_to_xy
    assert len(layout.free_cells()) == sum(v == 0 for r in MEDIUM_MAZE for v in r)
    assert layout.path_length() == 10  # (6,1) east, north through the middle, (1,5), (1,6)
    assert from_maze_map(np.array(MEDIUM_MAZE)).shape == (8, 8)  # numpy arrays work too


@pytest.mark.parametrize(("bad", "needle"), [
    ([[1, 1, 1], [1, 2, 1], [1, 1, 1]], "line 2, column 2: unknown maze_map entry 2"),
    ([[1, 1], [1, True]], "line 2, column 2: unknown maze_map entry True"),
    ([[1, [0]]], "unknown maze_map entry [0]"),
    ([1, 2], "line 1: maze_map row must be a list"),
    ([], "non-empty list of rows"),
    ([[1, 1, 1, 1], [1, 0, 0, 1], [1, 0, 0]], "line 3, column 4: ragged row"),
    ([[1, 1, 1], [1, 0, 1], [1, 1, 1]], "fewer than two free cells"),
])
def test_from_maze_map_errors(bad, needle):
    with pytest.raises(MazeError) as info:
        from_maze_map(bad, name="m")
    assert needle in str(info.value)


def test_read_layouts_json_forms(tmp_path):
    one = tmp_path / "u.json"
    one.write_text(json.dumps(U_MAZE))
    assert [x.rows for x in L.read_layouts(one)] == [from_maze_map(U_MAZE).rows]
    many = tmp_path / "many.json"
    many.write_text(json.dumps([U_MAZE, MEDIUM_MAZE]))
    assert [x.shape for x in L.read_layouts(many)] == [(5, 5), (8, 8)]
    obj = tmp_path / "obj.json"
    obj.write_text(json.dumps({"maze_map": MEDIUM_MAZE}))
    assert L.read_layouts(obj)[0].shape == (8, 8)
    broken = tmp_path / "broken.json"
    broken.write_text("[[1, 1],\n [1, 0,]")
    with pytest.raises(MazeError, match=r"broken.json, line 2, column \d+: invalid JSON"):
        L.read_layouts(broken)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([U_MAZE, [[1, 1, 1], [1, "x", 1]]]))
    with pytest.raises(MazeError, match=r"bad.json, layout 1, line 2, column 2: unknown maze_map entry 'x'"):
        L.read_layouts(bad)


# --- the paper's suites ---------------------------------------------------------------------------
@pytest.mark.parametrize(("suite", "variant", "start", "goal", "moves"), [
    ("simple", "training", (-4, -4), (-4, 4), 6),
    ("simple", "backward", (-4, 4), (-4, -4), 6),
    ("simple", "flipped", (4, -4), (4, 4), 6),
    ("simple", "rotated", (-4, 4), (4, 4), 6),
    ("complex", "training", (-6, 6), (2, 6), 10),
    ("complex", "backward", (2, 6), (-6, 6), 10),
    ("complex", "flipped", (2, -6), (-6, -6), 10),
    ("complex", "rotated", (6, 6), (6, -2), 10),
])
def test_suite_world_positions(suite, variant, start, goal, moves):
    layout = L.get_layout(suite, variant)
    assert layout.name == f"{suite}-{variant}"
    assert world(layout, layout.start) == start
    assert world(layout, layout.goal) == goal
    assert layout.path_length() == moves


def test_complex_training_matches_reference_rows():
    # Reference notes §5.2, code order i = 0 (south, y = -10) ... 5 (north); ours is north first.
    reference = ["######", "#....#", "#..#.#", "#.##.#", "#S#G.#", "######"]
    assert L.get_layout("complex", "training").rows == tuple(reversed(reference))
    assert L.get_layout("simple", "training").rows == ("#####", "#G..#", "###.#", "#S..#", "#####")
    assert L.get_layout("complex", "training").shape == (6, 6)


def test_variant_relations():
    for suite in ("simple", "complex"):
        t, b, f, r = (L.get_layout(suite, v) for v in L.VARIANTS)
        # backward: same walls, start and goal swapped
        assert b.start == t.goal and b.goal == t.start
        assert [row.replace("S", ".").replace("G", ".") for row in b.rows] == \
               [row.replace("S", ".").replace("G", ".") for row in t.rows]
        # rotated 90° clockwise: world (x, y) -> (y, -x) for every free cell, start and goal
        rot = {world(r, c) for c in r.free_cells()}
        assert rot == {(y, -x) for x, y in (world(t, c) for c in t.free_cells())}
        tx, ty = world(t, t.start)
        assert world(r, r.start) == (ty, -tx)
        # four clockwise turns give the layout back
        assert L.rotate_cw(L.rotate_cw(L.rotate_cw(r))).rows == t.rows
    # simple flipped: mirror in x, no swap
    t, f = L.get_layout("simple", "training"), L.get_layout("simple", "flipped")
    cells = [world(t, c) for c in t.free_cells()]
    assert {world(f, c) for c in f.free_cells()} == {(-x, y) for x, y in cells}
    assert world(f, f.start) == (-world(t, t.start)[0], world(t, t.start)[1])
    # complex flipped: mirror in y and S/G swapped (as the reference's WallTestFlipped)
    t, f = L.get_layout("complex", "training"), L.get_layout("complex", "flipped")
    cells = [world(t, c) for c in t.free_cells()]
    assert {world(f, c) for c in f.free_cells()} == {(x, -y) for x, y in cells}
    gx, gy = world(t, t.goal)
    assert world(f, f.start) == (gx, -gy)


def test_bundled_files_equal_the_constructions(tmp_path):
    built = L.build_suites()
    for suite in ("simple", "complex"):
        assert L.SUITES[suite] == built[suite]
    assert L.scaling_series() == L.build_scaling_series()
    # and the files are byte-identical to what the maintenance helper writes
    for path in L.write_bundled_files(tmp_path):
        assert path.read_bytes() == L.suite_file(path.stem).read_bytes()


def test_get_layout_errors_list_valid_names():
    with pytest.raises(KeyError, match="unknown maze suite 'medium'; valid: simple, complex"):
        L.get_layout("medium", "training")
    with pytest.raises(KeyError, match="variant 'mirrored'.*valid: training, backward, flipped, rotated"):
        L.get_layout("complex", "mirrored")
    with pytest.raises(KeyError, match="valid: simple, complex, complex-random, scaling"):
        L.suite_file("nope")
    assert L.suite_file("simple.maze") == L.suite_file("simple")
    assert L.suite_file("complex").is_file()


def test_scaling_series_construction():
    series = L.scaling_series()
    assert [s.name for s in series] == ["complex-scale+50", "complex-scale+100", "complex-scale+200",
                                        "complex-scale+300"]
    assert [s.shape for s in series] == [(7, 7), (8, 8), (9, 9), (10, 10)]
    # interior floor area relative to the complex maze's 4x4
    growth = [round(100 * ((s.n_rows - 2) ** 2 / 16 - 1)) for s in series]
    assert growth == [56, 125, 206, 300]
    assert L.scaled_complex(4).rows == L.COMPLEX_TRAINING.rows  # the construction reproduces the paper maze
    for s in series:
        n = s.n_rows - 2
        assert s.start == (1, 1) and s.goal == (1, n - 1)  # analogous places
        assert s.path_length() == 3 * n - 2
    with pytest.raises(ValueError, match="interior must be >= 4"):
        L.scaled_complex(3)


def test_complex_random_set():
    rnd = L.complex_random()
    assert len(rnd) == 500
    assert all(x.shape == (6, 6) for x in rnd)
    assert all(x.path_length() + 1 >= 3 for x in rnd)
    assert L.complex_random() is not L.complex_random()  # callers get their own list


def test_padded_layout_keeps_cells_in_place():
    layout = Layout(("#S#", "#G#"), "tiny")
    big = layout.padded(2)
    assert big.shape == (6, 7) and big.rows[0] == "......." and big.rows[2] == "..#S#.."
    assert big.start == (2, 3) and big.goal == (3, 3) and big.name == "tiny"
    assert big.cell_center(*big.start, 1.0) == layout.cell_center(*layout.start, 1.0)
    assert layout.padded(0) is layout
    with pytest.raises(ValueError, match="whole number"):
        layout.padded(-1)
