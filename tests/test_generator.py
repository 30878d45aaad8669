"""Seeded random layouts (the paper's Maze Random) and the shipped 500-layout set."""

from __future__ import annotations

import numpy as np
import pytest

from hide.agents.generator import random_layout, random_layouts
from hide.agents.layouts import complex_random, suite_file
from hide.agents.maze import parse_maze_text


def test_same_seed_same_layouts_other_seed_differs():
    a = random_layouts(30, seed=7)
    assert a == random_layouts(30, seed=7)
    b = random_layouts(30, seed=8)
    assert [x.rows for x in a] != [x.rows for x in b]
    # one generator drives a sequence: draws depend on the rng state, not on a global seed
    rng1, rng2 = np.random.default_rng(1), np.random.default_rng(1)
    assert random_layout(rng1) == random_layout(rng2)


@pytest.mark.parametrize(("size", "p_free", "min_distance"), [(6, 0.8, 3), (9, 0.7, 6), (4, 1.0, 2)])
def test_constraints_hold(size, p_free, min_distance):
    layouts = random_layouts(200, seed=123, size=size, p_free=p_free, min_distance=min_distance)
    for lay in layouts:
        assert lay.shape == (size, size)
        # wall fence all round
        assert lay.rows[0] == lay.rows[-1] == "#" * size
        assert all(r[0] == r[-1] == "#" for r in lay.rows)
        assert len(lay.find("S")) == len(lay.find("G")) == 1 and lay.start != lay.goal
        assert lay.path_length() + 1 >= min_distance  # the reference's distance: moves + 1
    # the min-distance filter is actually active: some layouts sit right at the bound
    assert min(lay.path_length() + 1 for lay in layouts) == min_distance


def test_wall_fraction_follows_p_free():
    layouts = random_layouts(400, seed=5, size=8, p_free=0.7, min_distance=1)
    interior = np.array([[c == "#" for c in r[1:-1]] for lay in layouts for r in lay.rows[1:-1]])
    # rejection (unreachable goals) removes some wall-heavy draws, so the fraction is at most ~0.3
    assert 0.2 < interior.mean() < 0.31


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"size": 3}, "size must be an integer >= 4"),
    ({"p_free": 0.0}, "p_free must be in (0, 1]"),
    ({"p_free": 1.5}, "p_free must be in (0, 1]"),
    ({"size": 4, "min_distance": 5}, "min_distance must be in [1, 4] for size 4"),
])
def test_bad_arguments(kwargs, needle):
    with pytest.raises(ValueError) as info:
        random_layout(np.random.default_rng(0), **kwargs)
    assert needle in str(info.value)
    with pytest.raises(ValueError, match="count must be >= 1"):
        random_layouts(0, seed=0)


def test_impossible_draws_give_up_with_a_message(monkeypatch):
    import hide.agents.generator as gen

    monkeypatch.setattr(gen, "MAX_TRIES", 50)
    # a 4x4 interior at p_free 0.05 almost never has a path of 16 cells
    with pytest.raises(RuntimeError, match="no layout with size=6, p_free=0.05, min_distance=16 found in 50"):
        random_layout(np.random.default_rng(0), size=6, p_free=0.05, min_distance=16)


def test_shipped_random_set_is_reproducible(tmp_path):
    from typer.testing import CliRunner

    from hide.cli import app

    shipped = suite_file("complex-random")
    header = [ln for ln in shipped.read_text().splitlines() if ln.startswith("; made by: ")]
    assert len(header) == 1
    argv = header[0].removeprefix("; made by: ").split()
    assert argv[:3] == ["hide", "maze", "random"]
    out = tmp_path / argv[argv.index("--out") + 1]
    argv[argv.index("--out") + 1] = str(out)
    result = CliRunner().invoke(app, argv[1:])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == shipped.read_bytes()
    # and the library call with the same arguments gives the same layouts
    seed = int(argv[argv.index("--seed") + 1])
    assert [x.rows for x in random_layouts(500, seed)] == [x.rows for x in complex_random()]
    assert len(parse_maze_text(shipped.read_text())) == 500
