"""Table-grid layouts for the arm: the no-fence generator and the two bundled 500-layout sets."""

from __future__ import annotations

import numpy as np
import pytest

from hide.agents.arm.table import (
    CELL_SIZE,
    GRID_CELLS,
    RANDOM_SETS,
    check_table_layout,
    empty_table_layout,
    load_random_set,
    obstacle_centers,
    random_table_layout,
    random_table_layouts,
    write_random_set,
)
from hide.agents.maze import Layout, MazeError


@pytest.mark.parametrize("name", sorted(RANDOM_SETS))
def test_arm_bundled_set_regenerates_byte_for_byte(name: str, tmp_path) -> None:
    out = write_random_set(name, tmp_path / f"{name}.maze")
    assert out.read_bytes() == RANDOM_SETS[name].path.read_bytes()
    header = RANDOM_SETS[name].path.read_text().splitlines()[3]
    spec = RANDOM_SETS[name]
    assert header == f"; made by: python -m hide.agents.arm.make_sets --set {name} --out agents/data/{spec.file}"


@pytest.mark.parametrize("name", sorted(RANDOM_SETS))
def test_arm_bundled_sets_are_no_fence_table_grids(name: str) -> None:
    layouts = load_random_set(name)
    assert len(layouts) == RANDOM_SETS[name].count
    assert len({lay.rows for lay in layouts}) > 0.9 * len(layouts)  # not one layout repeated
    for lay in layouts:
        assert lay.shape == (GRID_CELLS, GRID_CELLS)
        ring = lay.rows[0] + lay.rows[-1] + "".join(r[0] + r[-1] for r in lay.rows)
        assert "#" not in ring and "S" not in ring and "G" not in ring  # free ring, S/G inside
        assert lay.path_length() + 1 >= RANDOM_SETS[name].min_distance


def test_arm_simple_set_is_sparser_than_complex() -> None:
    def wall_fraction(name: str) -> float:
        return float(np.mean([len(lay.find("#")) / 49 for lay in load_random_set(name)]))

    simple, complex_ = wall_fraction("simple"), wall_fraction("complex")
    # Expected 1 − p_free (0.10 and 0.25), less the BFS rejections of blocked layouts.
    assert 0.06 < simple < 0.12
    assert 0.18 < complex_ < 0.27
    assert complex_ > 2 * simple


def test_arm_random_table_layout_is_seeded_and_checked() -> None:
    a = random_table_layouts(20, seed=5, p_free=0.7)
    b = random_table_layouts(20, seed=5, p_free=0.7)
    c = random_table_layouts(20, seed=6, p_free=0.7)
    assert [x.rows for x in a] == [x.rows for x in b]
    assert [x.rows for x in a] != [x.rows for x in c]
    with pytest.raises(ValueError, match="p_free"):
        random_table_layout(np.random.default_rng(0), p_free=0.0)
    with pytest.raises(ValueError, match="min_distance"):
        random_table_layout(np.random.default_rng(0), min_distance=50)


def test_arm_obstacle_centers_use_the_maze_convention() -> None:
    rows = (".........", "#........", ".........", ".........", "....S...G",
            ".........", ".........", ".........", "........#")
    lay = check_table_layout(Layout(rows, "corners"))
    xy = obstacle_centers(lay)
    # Row 1 (north = +y), column 0 (west = −x); row 8 (south), column 8 (east).
    np.testing.assert_allclose(xy, [[-4 * CELL_SIZE, 3 * CELL_SIZE], [4 * CELL_SIZE, -4 * CELL_SIZE]])


def test_arm_check_table_layout_rejects_oversize_and_invalid() -> None:
    big = Layout(tuple("S" + "." * 9 if i == 0 else ("." * 9 + "G" if i == 9 else "." * 10) for i in range(10)))
    with pytest.raises(ValueError, match="10×10 cells"):
        check_table_layout(big)
    with pytest.raises(MazeError, match="no goal"):
        check_table_layout(Layout(("S..", "...", "...")))


def test_arm_empty_table_layout() -> None:
    lay = empty_table_layout()
    assert lay.shape == (9, 9) and not lay.find("#")
    assert lay.start == (6, 2) and lay.goal == (2, 6)
