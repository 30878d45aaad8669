"""`hide maze check|random|show` through typer's CliRunner and one real console-script call."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from hide.agents.layouts import suite_file
from hide.agents.maze import load_maze_file
from hide.cli import app

runner = CliRunner()
HIDE = Path(sys.executable).with_name("hide")


def test_check_table_lists_every_layout():
    result = runner.invoke(app, ["maze", "check", str(suite_file("complex"))])
    assert result.exit_code == 0, result.output
    assert "4 layout(s) OK" in result.output
    for name in ("complex-training", "complex-backward", "complex-flipped", "complex-rotated"):
        assert name in result.output
    assert "(-6, +6)" in result.output and "(+2, +6)" in result.output  # training start and goal


def test_check_json():
    result = runner.invoke(app, ["maze", "check", str(suite_file("simple")), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["ok"] is True and data["layouts"] == 4
    first = data["items"][0]
    assert first["name"] == "simple-training"
    assert first["start_xy"] == [-4.0, -4.0] and first["goal_xy"] == [-4.0, 4.0]
    assert first["path_length"] == 6 and (first["rows"], first["cols"]) == (5, 5)
    assert data["path_length"] == {"min": 6, "max": 6, "mean": 6.0}


def test_check_invalid_file_exits_nonzero_naming_the_place(tmp_path):
    bad = tmp_path / "bad.maze"
    bad.write_text("#####\n#S.G#\n#####\n\n#####\n#S..#\n#.#.#\n#..G#\n####\n")
    result = runner.invoke(app, ["maze", "check", str(bad)])
    assert result.exit_code == 1
    assert "layout 1, line 9, column 5: ragged row" in result.output
    result = runner.invoke(app, ["maze", "check", str(bad), "--json"])
    assert result.exit_code == 1
    data = json.loads(result.output)
    assert data["ok"] is False and "layout 1, line 9, column 5" in data["error"]
    missing = runner.invoke(app, ["maze", "check", str(tmp_path / "nope.maze")])
    assert missing.exit_code == 1 and "no such file" in missing.output


def test_check_maze_map_json(tmp_path):
    path = tmp_path / "umaze.json"
    path.write_text(json.dumps([[1, 1, 1, 1, 1], [1, "r", 0, 0, 1], [1, 1, 1, 0, 1], [1, "g", 0, 0, 1],
                                [1, 1, 1, 1, 1]]))
    result = runner.invoke(app, ["maze", "check", str(path), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["layouts"] == 1 and data["items"][0]["path_length"] == 6
    path.write_text(json.dumps([[1, 1, 1], [1, "q", 1]]))
    result = runner.invoke(app, ["maze", "check", str(path)])
    assert result.exit_code == 1 and "line 2, column 2: unknown maze_map entry 'q'" in result.output


def test_random_writes_a_valid_reproducible_file(tmp_path):
    out = tmp_path / "r.maze"
    args = ["maze", "random", "--count", "25", "--seed", "3", "--size", "7", "--p-free", "0.7",
            "--min-distance", "4", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "wrote 25 layouts" in result.output
    layouts = load_maze_file(out)
    assert len(layouts) == 25 and all(x.shape == (7, 7) and x.path_length() + 1 >= 4 for x in layouts)
    first = out.read_bytes()
    assert runner.invoke(app, args).exit_code == 0
    assert out.read_bytes() == first
    assert "--seed 3 --size 7 --p-free 0.7 --min-distance 4 --out r.maze" in first.decode()


def test_random_bad_arguments(tmp_path):
    result = runner.invoke(app, ["maze", "random", "--count", "2", "--seed", "0", "--size", "3",
                                 "--out", str(tmp_path / "x.maze")])
    assert result.exit_code == 1 and "size must be an integer >= 4" in result.output
    result = runner.invoke(app, ["maze", "random", "--count", "2", "--seed", "0",
                                 "--out", str(tmp_path / "no" / "x.maze")])
    assert result.exit_code == 1 and "no such folder" in result.output
    assert not (tmp_path / "x.maze").exists()


def test_show_draws_a_png(tmp_path):
    out = tmp_path / "complex.png"
    complex_file = str(suite_file("complex"))
    result = runner.invoke(app, ["maze", "show", complex_file, "--index", "3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 2000
    bad = runner.invoke(app, ["maze", "show", str(suite_file("complex")), "--index", "4", "--out", str(out)])
    assert bad.exit_code == 1 and "--index 4 out of range" in bad.output


def test_console_script_subprocess(tmp_path):
    assert HIDE.is_file(), f"console script missing: {HIDE} (pip install -e . installs it)"
    ok = subprocess.run([str(HIDE), "maze", "check", str(suite_file("scaling")), "--json"],
                        capture_output=True, text=True, timeout=60, check=False)
    assert ok.returncode == 0, ok.stderr
    data = json.loads(ok.stdout)
    assert data["layouts"] == 4 and [it["rows"] for it in data["items"]] == [7, 8, 9, 10]
    bad = tmp_path / "two_goals.maze"
    bad.write_text("#####\n#SGG#\n#####\n")
    fail = subprocess.run([str(HIDE), "maze", "check", str(bad)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert fail.returncode == 1
    assert "layout 0, line 2, column 4: more than one goal" in fail.stderr
